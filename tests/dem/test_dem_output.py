"""The dem.h5 contract (docs/design.md §4): names, shapes, complete force rows, XDMF sidecar."""

import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest
from dem_helpers import small_biaxial_cfg

from dem.biaxial import BiaxialTest, all_rows
from dem.output import CONTACT_FIELDS, HISTORY_FIELDS


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("h5")
    test = BiaxialTest(small_biaxial_cfg(), out, progress=False)
    test.setup()
    test.open_writer()
    test.record()
    test.frame()
    test.sim.step(300)            # mid-consolidation: platens, membrane and pressure all act
    rows = all_rows(test.sim, test.spec)
    snapshot = {"rows": rows, "force": test.sim.force.copy(), "n": test.sim.particles.n,
                "torque": test.sim.torque.copy(), "x": test.sim.particles.x.copy()}
    path = test.run()
    return path, snapshot, test


def test_force_rows_are_complete(run):
    """Every force on every particle is a row: summed per particle they give m a."""
    _, s, _ = run
    rows, n = s["rows"], s["n"]
    total = np.zeros((n, 2))
    pair, f = rows["pair"], rows["force"]
    np.add.at(total, pair[:, 0], f)
    inner = pair[:, 1] >= 0
    np.add.at(total, pair[inner, 1], -f[inner])
    scale = np.abs(s["force"]).max()
    assert np.allclose(total, s["force"], rtol=0, atol=1e-10 * scale)
    assert set(np.unique(rows["kind"])) == {0, 1, 2, 3} or set(np.unique(rows["kind"])) == {
        0, 1, 3}
    # torques: l_c x f_c with l_c from the centre to the contact point
    tq = np.zeros(n)
    br = rows["point"] - s["x"][pair[:, 0]]
    np.add.at(tq, pair[:, 0], br[:, 0] * f[:, 1] - br[:, 1] * f[:, 0])
    brj = rows["point"][inner] - s["x"][pair[inner, 1]]
    np.add.at(tq, pair[inner, 1], -(brj[:, 0] * f[inner, 1] - brj[:, 1] * f[inner, 0]))
    assert np.allclose(tq, s["torque"][:, 0], atol=1e-9 * scale)


def test_dem_h5_names_and_shapes(run):
    path, _, test = run
    n = test.sim.particles.n
    with h5py.File(path) as f:
        for key in ("format_version", "units", "dim", "thickness", "config", "seed",
                    "code_version", "created"):
            assert key in f.attrs, key
        assert f.attrs["units"] == "mm-N-s-t" and f.attrs["dim"] == 2
        assert f.attrs["status"] == "complete"
        for key, shape in (("radius", (n,)), ("mass", (n,)), ("inertia", (n,)),
                           ("group", (n,)), ("x0", (n, 2))):
            assert f["particles"][key].shape == shape
        assert f["particles/group"].dtype == np.uint8
        frames = sorted(f["frames"], key=int)
        assert frames[0] == "000000" and len(frames) >= 3
        for name in frames:
            g = f["frames"][name]
            for key in ("t", "step", "axial_strain"):
                assert key in g.attrs
            for key, shape in (("x", (n, 2)), ("u", (n, 2)), ("phi", (n, 1)), ("v", (n, 2)),
                               ("omega", (n, 1))):
                assert g[key].shape == shape
            c = g["pair"].shape[0]
            for key in CONTACT_FIELDS:
                assert g[key].shape[0] == c
            assert g["force"].shape == (c, 2) and g["point"].shape == (c, 2)
            assert np.allclose(g["u"][()], g["x"][()] - f["particles/x0"][()])
            ids = g["pair"][()][:, 1]
            assert set(ids[ids < 0]) <= set(f["walls/id"][()])
            # the frame's membrane: one pressure row on each of its grains, none elsewhere
            assert g["group"].dtype == np.uint8 and g["group"].shape == (n,)
            k3 = g["kind"][()] == 3
            assert sorted(g["pair"][()][k3, 0]) == np.flatnonzero(g["group"][()] == 1).tolist()
        assert np.array_equal(f["frames"][frames[0]]["group"][()], f["particles/group"][()])
        w = f["walls"]
        assert w["point"].shape == (len(frames), len(w["id"]), 2)
        for key in HISTORY_FIELDS:
            assert f["history"][key].shape == f["history/t"].shape
        assert np.all(np.diff(f["history/t"][()]) > 0)


def test_xdmf_sidecar_points_at_existing_datasets(run):
    path, _, _ = run
    xdmf = path.with_suffix(".xdmf")
    root = ET.parse(xdmf).getroot()
    grids = root.findall(".//Grid[@GridType='Uniform']")
    with h5py.File(path) as f:
        assert len(grids) == len(f["frames"])
        for item in root.iter("DataItem"):
            fname, dset = item.text.split(":")
            assert fname == path.name
            dims = tuple(int(v) for v in item.attrib["Dimensions"].split())
            assert f[dset].shape == dims
        names = {a.attrib["Name"] for a in grids[0].findall("Attribute")}
        assert {"radius", "rotation", "velocity"} <= names


def test_info_and_plot_commands(run, tmp_path, capsys):
    from dem.cli import main

    path, _, _ = run
    assert main(["info", str(path)]) == 0
    assert "status complete" in capsys.readouterr().out
    for field in ("rotation", "dissipation", "curves"):
        png = tmp_path / f"{field}.png"
        assert main(["plot", str(path), "--field", field, "--out", str(png)]) == 0
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size < 300_000
    assert main(["plot", str(path), "--frame", "99", "--out", str(tmp_path / "x.png")]) == 2
    assert main(["plot", str(path), "--field", "colour"]) == 2
    assert not (tmp_path / "x.png").exists()
