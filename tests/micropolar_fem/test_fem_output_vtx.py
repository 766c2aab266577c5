"""Field files: `output.format` selects XDMF and/or VTX (ADIOS2 BP4 folders for ParaView).

The written cell stresses are checked against an exact discrete identity: with the test
function v = (0, y), which lies in the P2 space, the weak equilibrium gives
int T22 dA = H * (top reaction) = -W H * axial_stress (the lateral traction -p n has no y
component), so the area-weighted mean of the written T22 equals -axial_stress at every step.
For the elastic P2/P1 solution T is linear in each cell and the degree-2 rule averages it
exactly, so the identity holds to the Newton tolerance.
"""

import importlib.util
import re
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from micropolar_fem.config import build_config
from micropolar_fem.run import run

CELL_FIELDS = {"T", "M", "eps", "kappa", "eps_p_eq", "dissipation", "yield_state"}
H = 79.7  # default specimen height (mm)


def _elastic_run(out, fmt):
    cfg = build_config({"material": {"model": "elastic"}, "geometry": {"h": 8.0},
                        "loading": {"axial_strain": 0.004, "n_steps": 3},
                        "output": {"grid_spacing": 4.0, "format": fmt}})
    res = run(cfg, out, verbose=False)
    assert res.completed
    with h5py.File(out / "fem.h5") as f:
        lc = {k: f["load_curve"][k][:] for k in f["load_curve"]}
    return res, lc


def bp4_steps(folder) -> int:
    """Steps in a BP4 folder: md.idx is a 64-byte header plus one 64-byte record per step."""
    n = (folder / "md.idx").stat().st_size
    assert n % 64 == 0
    return n // 64 - 1


def vtx_schema(folder) -> tuple[set, set]:
    """(point-data names, cell-data names) of the VTK schema dolfinx stores in the metadata."""
    md = (folder / "md.0").read_bytes().decode("latin-1")
    xml = re.search(r"<\?xml.*?</VTKFile>", md, re.S).group(0)
    piece = ET.fromstring(xml).find("UnstructuredGrid/Piece")
    found = [piece.find(tag) for tag in ("PointData", "CellData")]
    names = [set() if el is None else {d.get("Name") for d in el} for el in found]
    return names[0] - {"TIME", "vtkOriginalPointIds", "vtkGhostType"}, names[1]


def mean_T22(x, tri, T) -> float:
    """Area-weighted mean of T22 over triangles (x: nodes, tri: 3 node ids per cell)."""
    a, b, c = x[tri[:, 0], :2], x[tri[:, 1], :2], x[tri[:, 2], :2]
    (p, q), (r, s) = (b - a).T, (c - a).T
    area = 0.5 * np.abs(p * s - q * r)
    return float(np.sum(area * T.reshape(len(T), 3, 3)[:, 1, 1]) / area.sum())


def test_vtx_folders_hold_the_fields_and_one_step_per_snapshot(tmp_path):
    _, lc = _elastic_run(tmp_path, "vtx")
    assert not (tmp_path / "fields.xdmf").exists()
    n = len(lc["step"])
    assert bp4_steps(tmp_path / "fields.bp") == n == 4
    assert bp4_steps(tmp_path / "fields_p2.bp") == n
    assert vtx_schema(tmp_path / "fields.bp") == ({"u", "phi"}, CELL_FIELDS)
    assert vtx_schema(tmp_path / "fields_p2.bp") == ({"u"}, set())


def test_xdmf_cell_stress_integrates_to_the_platen_reaction(tmp_path):
    _, lc = _elastic_run(tmp_path, "xdmf")
    assert not (tmp_path / "fields.bp").exists()
    with h5py.File(tmp_path / "fields.h5") as f:
        x, tri = f["Mesh/mesh/geometry"][:], f["Mesh/mesh/topology"][:]
        times = sorted(f["Function/T"], key=lambda s: float(s.replace("_", ".")))
        assert len(times) == len(lc["step"])
        for name, s in zip(times, lc["axial_stress"], strict=True):
            T = f["Function/T"][name][:]
            assert np.all(T.reshape(-1, 3, 3)[:, 2, :] == 0)  # in-plane tensor, zz slot 0
            assert mean_T22(x, tri, T) == pytest.approx(-s, rel=1e-9)
    assert lc["axial_stress"][-1] > 1.2 * lc["axial_stress"][0]  # the load did grow


@pytest.mark.skipif(importlib.util.find_spec("adios2") is None,
                    reason="adios2 Python bindings not installed (pip install adios2)")
def test_vtx_read_back_with_adios2(tmp_path):
    """The .bp data themselves: times, the stress identity and the platen displacement."""
    import adios2  # after dolfinx: the other order loads the wheel's ADIOS2 libraries first
    # and dolfinx's then fail with an undefined symbol

    _, lc = _elastic_run(tmp_path, "both")
    with adios2.FileReader(str(tmp_path / "fields.bp")) as f:
        assert f.num_steps() == len(lc["step"])
        x, conn = f.read("geometry"), f.read("connectivity")
        assert np.all(conn[:, 0] == 3)  # VTK cell layout: node count, then the nodes
        for k in range(f.num_steps()):
            t = f.read("step", step_selection=[k, 1])[0]
            assert t == pytest.approx(lc["load_factor"][k], abs=1e-14)
            T = f.read("T", step_selection=[k, 1])
            assert mean_T22(x, conn[:, 1:], T) == pytest.approx(-lc["axial_stress"][k],
                                                                 rel=1e-9)
    with adios2.FileReader(str(tmp_path / "fields_p2.bp")) as f:
        x, k = f.read("geometry"), f.num_steps() - 1
        u = f.read("u", step_selection=[k, 1])
        top, bottom = np.isclose(x[:, 1], H), np.isclose(x[:, 1], 0.0)
        assert top.sum() > 3 and bottom.sum() > 3
        assert np.allclose(u[top, 1], -lc["axial_strain"][k] * H, rtol=1e-12)
        assert np.allclose(u[bottom, 0], 0.0, atol=1e-14)  # rough bottom platen
        assert np.allclose(u[bottom, 1], 0.0, atol=1e-14)
