"""homog.h5 contract, XDMF sidecar, CLI and bad-input messages, grid interpolation."""

import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from homog_helpers import equilibrated_frame, frame_dict, write_dem_h5

from homogenisation import homogenise_frame, interpolate_to_grid, read_homog
from homogenisation.cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module", params=[2, 3])
def dem_file(request, tmp_path_factory):
    dim = request.param
    x, r, pair, point, kind, f = equilibrated_frame(150 if dim == 2 else 120, dim, seed=9,
                                                    membrane=dim == 2)
    P = 1 if dim == 2 else 3
    H = 0.01 * np.eye(dim)
    frames = [frame_dict(x, np.zeros((len(x), P)), pair, f, point, kind),
              frame_dict(x + x @ H.T, np.full((len(x), P), 1e-3), pair, f, point, kind, t=1.0,
                         axial_strain=0.01)]
    path = tmp_path_factory.mktemp(f"d{dim}") / "dem.h5"
    write_dem_h5(path, r, frames, dim, group=np.isin(np.arange(len(x)),
                                                       pair[kind == 3, 0]).astype(np.uint8))
    return dim, path, len(x)


def test_run_writes_the_contract(dem_file, tmp_path):
    dim, path, N = dem_file
    out = tmp_path / "homog.h5"
    assert main(["run", str(path), "--out", str(out), "--grid", "1.0", "--quiet"]) == 0
    P = 1 if dim == 2 else 3
    shapes = {"centre": (N,), "x": (N, dim), "volume": (N,), "n_particles": (N,),
              "n_boundary": (N,), "T": (N, dim, dim), "M": (N, dim) if dim == 2 else (N, 3, 3),
              "eps": (N, dim, dim), "phi": (N, P), "residual_force": (N,),
              "residual_moment": (N,), "valid": (N,)}
    shapes["Mbar"] = shapes["kappa"] = shapes["M"]
    with h5py.File(out, "r") as f:
        for key in ("format_version", "units", "created", "code_version", "config",
                    "source", "rev_size"):
            assert key in f.attrs
        assert sorted(f["frames"]) == ["000000", "000001"]
        g = f["frames/000001"]
        for key, shp in shapes.items():
            assert g[key].shape == shp, key
        assert g["valid"][...].dtype == bool and g["valid"][...].sum() > 0.8 * N
        assert "grid" in g and g["grid/x"].shape[1] == dim
    assert not list(tmp_path.glob("*.partial*"))
    # every HDF path named in the XDMF exists with the declared dimensions (ParaView
    # refuses a DataItem whose Dimensions differ from the dataset's shape)
    xdmf = out.with_suffix(".xdmf").read_text()
    refs = re.findall(r'Dimensions="([\d ]+)"[^>]*>homog\.h5:(/[\w/]+)<', xdmf)
    assert refs
    with h5py.File(out, "r") as f:
        for dims, ref in refs:
            assert ref in f, ref
            assert tuple(int(n) for n in dims.split()) == f[ref].shape, ref
    h = read_homog(out, 1)
    p = 1e-3   # eps = H (I + H)^-1 + E.phi, phi = 1e-3 about every axis
    E = np.array([[0, p], [-p, 0]]) if dim == 2 else np.array([[0, p, -p], [-p, 0, p],
                                                               [p, -p, 0]])
    assert np.allclose(h["eps"][h["valid"]], 0.01 * np.eye(dim) / 1.01 + E, atol=1e-12)


def test_cli_subprocess_and_plot(dem_file, tmp_path):
    dim, path, N = dem_file
    out = tmp_path / "h.h5"
    if dim == 3:   # maps are 2-d: a 3-d file is refused with a message
        assert main(["run", str(path), "--frames", "last", "--out", str(out), "--quiet"]) == 0
        assert main(["plot", str(out)]) == 2
        return
    env = {"PYTHONPATH": str(ROOT), "NUMBA_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    res = subprocess.run([sys.executable, "-m", "homogenisation", "run", str(path),
                          "--frames", "last", "--centres", "every:2", "--rev-size", "1.5",
                          "--reference", "previous", "--out", str(out), "--quiet"],
                         capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    h = read_homog(out)
    assert h["centre"].size == (N + 1) // 2 and float(h["attrs"]["rev_size"]) == 1.5
    png = tmp_path / "m.png"
    assert main(["plot", str(out), "--field", "skew_stress,couple_stress,eps_dev,T[0,1]",
                 "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("args,field", [
    (["--rev-size", "0.4"], "rev_size"),
    (["--frames", "5"], "--frames"),
    (["--volume", "voronoi"], "--volume"),
    (["--reference", "later"], "--reference"),
    (["--grid", "-1"], "--grid"),
    (["--centres", "every:0"], "--centres"),
    (["--grid-width", "2"], "--grid-width"),     # without --grid it would be ignored
])
def test_bad_arguments_exit_2_naming_the_field(dem_file, tmp_path, capsys, args, field):
    _, path, _ = dem_file
    out = tmp_path / "never.h5"
    assert main(["run", str(path), "--out", str(out)] + args) == 2
    err = capsys.readouterr().err
    assert f"invalid config: {field}" in err and "allowed" in err
    assert not out.exists()


def test_bad_files(tmp_path, capsys):
    x, r, pair, point, kind, f = equilibrated_frame(60, 2, seed=1)
    fr = frame_dict(x, np.zeros(len(x)), pair, f, point, kind)
    p = write_dem_h5(tmp_path / "v9.h5", r, [fr], 2, format_version="dem-9.0")
    assert main(["run", str(p)]) == 2
    assert "format_version" in capsys.readouterr().err
    txt = tmp_path / "x.h5"
    txt.write_text("not hdf5")
    assert main(["run", str(txt)]) == 2
    assert "dem_h5" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "missing.h5")]) == 2


def test_degenerate_revs_are_flagged_not_dropped(tmp_path):
    """A sparse chain has REVs with < 3 boundary particles: rows kept, valid False, NaN."""
    x = np.stack([np.arange(8.0), np.zeros(8)], 1)
    r = np.full(8, 0.5)
    pair = np.stack([np.arange(7), np.arange(1, 8)], 1)
    point = 0.5 * (x[:-1] + x[1:])
    p = write_dem_h5(tmp_path / "chain.h5", r, [frame_dict(x, np.zeros(8), pair,
                     np.zeros((7, 2)), point, np.zeros(7, np.uint8))], 2)
    out = homogenise_frame(p, 0)
    assert out["valid"].size == 8 and not out["valid"].any()
    assert np.all(np.isnan(out["T"])) and np.all(out["n_boundary"] <= 2)


def test_grid_kernel_reproduces_constant_fields_and_leaves_gaps_nan():
    R = 200
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 10, (R, 2))
    out = {"x": xy, "valid": np.ones(R, bool), "T": np.tile([[1.0, 2.0], [3.0, 4.0]], (R, 1, 1)),
           "pressure": np.full(R, -2.5)}
    g = interpolate_to_grid(out, 0.5)
    inside = np.isfinite(g["pressure"])
    assert inside.mean() > 0.9
    assert np.allclose(g["pressure"][inside], -2.5) and np.allclose(g["T"][inside][:, 1, 0], 3)
    out["valid"][xy[:, 0] > 5] = False   # no REVs on the right half
    g = interpolate_to_grid(out, 0.5)
    far = g["x"][:, 0] > 5 + 3.7 * 0.5
    assert np.all(np.isnan(g["pressure"][far]))


def test_study_and_grid_centres(dem_file, tmp_path):
    dim, path, N = dem_file
    if dim == 3:
        assert main(["run", str(path), "--centres", "grid:x", "--out",
                     str(tmp_path / "n.h5")]) == 2
        return
    from homogenisation import open_dem, select_centres
    dem = open_dem(path)
    x = dem.read_frame(0).x
    ids = select_centres(dem, "grid:2.0", x)
    assert ids.size == np.unique(ids).size and 0 < ids.size < N
    prefix = tmp_path / "study"
    assert main(["study", str(path), "--frame", "1", "--sizes", "1,2,3", "--out",
                 str(prefix)]) == 0
    import json
    rows = json.loads(prefix.with_suffix(".json").read_text())
    assert [r["rev_size"] for r in rows] == [1.0, 2.0, 3.0]
    # random admissible forces: the couple stress averages out as the REV grows
    assert rows[2]["couple_stress"] < rows[0]["couple_stress"]
    assert prefix.with_suffix(".png").stat().st_size > 5000


def test_derived_field_definitions():
    from homogenisation import derived_fields
    T = np.array([[[-3.0, 1.0], [0.4, -1.0]]])
    eps = np.array([[[0.01, 0.005], [-0.001, -0.02]]])
    out = {"T": T, "eps": eps, "Mbar": np.array([[3.0, 4.0]]), "kappa": np.array([[0.0, 2.0]])}
    d = derived_fields(out)
    assert np.isclose(d["pressure"][0], 2.0)                 # -(tr T)/2, tension positive
    assert np.isclose(d["q"][0], np.sqrt(1.5 * (2 * 1.0 ** 2 + 2 * 0.7 ** 2)))
    assert np.isclose(d["skew_stress"][0], 0.3)              # (T12 - T21)/2
    assert np.isclose(d["skew_strain"][0], 0.003)
    assert np.isclose(d["couple_stress"][0], 5.0) and np.isclose(d["curvature"][0], 2.0)
    assert np.isclose(d["eps_vol"][0], -0.01)
    assert np.allclose(d["T_sym"][0] + d["T_skew"][0], T[0])


def test_non_finite_frame_is_refused(tmp_path, capsys):
    x, r, pair, point, kind, f = equilibrated_frame(60, 2, seed=1)
    x = x.copy()
    x[3, 0] = np.nan
    p = write_dem_h5(tmp_path / "nan.h5", r, [frame_dict(x, np.zeros(len(x)), pair, f, point,
                                                           kind)], 2)
    assert main(["run", str(p), "--out", str(tmp_path / "h.h5")]) == 2
    assert "non-finite" in capsys.readouterr().err


def test_reference_modes_agree(dem_file):
    """x0 equals frame 0 in these files and frame 0 has phi = 0: `x0`, `first` and `0` give
    the same kinematics; `previous` of frame 1 is the same increment."""
    dim, path, N = dem_file
    outs = [homogenise_frame(path, 1, reference=ref)["eps"] for ref in ("x0", "first", 0,
                                                                         "previous")]
    for o in outs[1:]:
        assert np.allclose(o, outs[0], equal_nan=True, atol=1e-15)
