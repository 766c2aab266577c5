"""CLI: bad input rejected before any work (exit 2, message naming field, value, range);
a small run writes fem.h5 per the contract, and plot writes the PNGs."""

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _cli(*args, cwd=ROOT):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "micropolar_fem", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, env=env, timeout=300)


@pytest.mark.parametrize("toml,field", [
    ("[material]\ngamma = 2.6\n", "material.gamma"),          # >= 3 sqrt(3)/2
    ("[material]\nmu = -5.0\n", "material.mu"),
    ("[material]\npsi2 = 1.5\n", "material.psi2"),
    ("[geometry]\nwidht = 40.0\n", "geometry.widht"),          # typo: unknown key
    ("[loading]\ncutback = 1.0\n", "loading.cutback"),
    ("[trigger]\nfactor = 0.0\n", "trigger.factor"),
    ('[output]\nformat = "vtk"\n', "output.format"),             # xdmf, vtx or both
    ("[output]\ncheckpoint_every = -1\n", "output.checkpoint_every"),
])
def test_invalid_config_rejected_before_any_work(tmp_path, toml, field):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    out = tmp_path / "out"
    r = _cli("run", cfg, "--out", out)
    assert r.returncode == 2, r.stderr
    assert field in r.stderr and "allowed" in r.stderr
    assert not out.exists()


def test_mesh_without_named_groups_rejected(tmp_path):
    import gmsh

    path = tmp_path / "nogroups.msh"
    gmsh.initialize(["-noenv"])
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("m")
    gmsh.model.occ.addRectangle(0, 0, 0, 1, 1)
    gmsh.model.occ.synchronize()
    gmsh.model.addPhysicalGroup(2, [1], 1, name="domain")
    gmsh.model.addPhysicalGroup(1, [1], 2, name="bottom_edge")  # not a convention name
    gmsh.model.mesh.generate(2)
    gmsh.write(str(path))
    gmsh.finalize()
    out = tmp_path / "out"
    r = _cli("run", "--mesh", path, "--out", out)
    assert r.returncode == 2
    assert "mesh" in r.stderr and "symmetry_x" in r.stderr and "bottom_edge" in r.stderr
    assert not out.exists()
    r = _cli("run", "--mesh", tmp_path / "missing.msh")
    assert r.returncode == 2 and "mesh.file" in r.stderr


def test_small_run_writes_contract_fem_h5_and_plots(tmp_path):
    cfg = tmp_path / "el.toml"
    cfg.write_text('[material]\nmodel = "elastic"\n[geometry]\nh = 4.0\n'
                   '[loading]\naxial_strain = 0.004\nn_steps = 2\n[output]\ngrid_spacing = 2.0\n')
    out = tmp_path / "run"
    r = _cli("run", cfg, "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    with h5py.File(out / "fem.h5") as f:
        for a in ("format_version", "units", "created", "code_version", "config", "dim",
                  "width", "height", "pressure", "internal_length"):
            assert a in f.attrs
        assert f.attrs["units"] == "mm-N-s-t" and f.attrs["dim"] == 2
        lc = f["load_curve"]
        for k in ("step", "axial_strain", "axial_stress", "lateral_strain",
                  "volumetric_strain", "newton_iterations"):
            assert lc[k].shape == (3,)
        p = f.attrs["pressure"]
        # the initial state -p I is in equilibrium with the lateral pressure: platen stress p
        assert lc["axial_stress"][0] == pytest.approx(p, rel=1e-9)
        assert lc["axial_strain"][-1] == pytest.approx(0.004)
        assert lc["volumetric_strain"][-1] < 0 < lc["lateral_strain"][-1]  # compression
        P = f["points"].shape[0]
        assert f["points"].attrs["spacing"] == 2.0 and P == 20 * 40
        g = f["steps/000000"]
        assert g["T"].shape == (P, 2, 2) and g["M"].shape == (P, 2) and g["u"].shape == (P, 2)
        assert np.allclose(g["T"][:], [[-p, 0], [0, -p]], atol=1e-8 * p)
        last = f["steps"][sorted(f["steps"])[-1]]
        T = last["T"][:]
        assert np.all(T[:, 1, 1] < -p)  # axial compression beyond the confinement
        assert last["yield_state"].dtype == np.int8 and not last["yield_state"][:].any()
    r = _cli("plot", out)
    assert r.returncode == 0, r.stderr
    for name in ("fem_maps.png", "fem_load_curve.png"):
        assert (out / name).stat().st_size > 10_000


def test_run_user_mesh_through_cli(tmp_path):
    """`run --mesh FILE --config CFG`: block with fixed bottom, loaded top, side pressure.
    Elastic, so every load-curve row is the last one scaled by the load factor."""
    import gmsh

    path = tmp_path / "block.msh"
    gmsh.initialize(["-noenv"])
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("b")
    gmsh.model.occ.addRectangle(0, 0, 0, 10, 20)
    gmsh.model.occ.synchronize()
    groups = {}
    for _, c in gmsh.model.getEntities(1):
        y = gmsh.model.occ.getCenterOfMass(1, c)[1]
        name = "fixed" if abs(y) < 1e-9 else "load" if abs(y - 20) < 1e-9 else "traction"
        groups.setdefault(name, []).append(c)
    for k, (name, ids) in enumerate(groups.items(), start=1):
        gmsh.model.addPhysicalGroup(1, ids, k, name=name)
    gmsh.model.addPhysicalGroup(2, [1], 9, name="domain")
    gmsh.option.setNumber("Mesh.MeshSizeMax", 2.0)
    gmsh.model.mesh.generate(2)
    gmsh.write(str(path))
    gmsh.finalize()
    cfg = tmp_path / "c.toml"
    cfg.write_text('[material]\nmodel = "elastic"\np0 = 0.0\n[bc]\nload_u = [0.0, -0.1]\n'
                   'pressure = 1.0\n[loading]\nn_steps = 3\n[output]\nfields = false\n')
    r = _cli("run", "--mesh", path, "--config", cfg, "--out", tmp_path / "o", "--quiet")
    assert r.returncode == 0, r.stderr
    with h5py.File(tmp_path / "o/fem.h5") as f:
        t = f["load_curve/load_factor"][:]
        ry = f["load_curve/reaction_y"][:]
        assert f.attrs["problem"] == "mesh" and t[-1] == pytest.approx(1.0)
    assert ry[-1] < 0  # compressing the block: internal force at the top dofs points down
    assert np.allclose(ry, t * ry[-1], rtol=1e-9, atol=1e-12)


def test_newton_failure_stops_with_diagnosis_and_keeps_steps(tmp_path):
    """Two Newton iterations allowed: the elastic steps pass, the first plastic one cannot;
    the run stops (exit 3) with the diagnosis and a fem.h5 holding the converged steps."""
    import json

    cfg = tmp_path / "f.toml"
    cfg.write_text("[geometry]\nh = 4.0\n[loading]\naxial_strain = 0.04\nn_steps = 8\n"
                   "max_cutbacks = 2\n[newton]\nmax_iter = 2\n[output]\nfields = false\n")
    out = tmp_path / "o"
    r = _cli("run", cfg, "--out", out, "--quiet")
    assert r.returncode == 3
    assert "Newton failed" in r.stderr and "residuals" in r.stderr
    d = json.loads((out / "diagnosis.json").read_text())
    # cut back to the smallest step (1/8 * 0.5^2) before giving up
    assert d["last_step_size"] * 0.5 < 0.125 * 0.5**2
    assert d["attempts"] and all(len(a["residuals"]) == 3 for a in d["attempts"])
    with h5py.File(out / "fem.h5") as f:
        assert not f.attrs["complete"] and "diagnosis" in f.attrs
        n = len(f["load_curve/step"])
        assert n >= 2 and f["load_curve/axial_strain"][-1] == pytest.approx(
            d["last_converged_load_factor"] * 0.04)
        assert len(f["steps"]) >= 2
