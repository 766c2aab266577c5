"""Serial and 2 MPI ranks give the same biaxial run (elasto-plastic steps): load curve, the
fem.h5 grid (gathered on rank 0), probes (points on rank boundaries are averaged over the
cells of both ranks), dissipation, and the field files, with checkpoints written on the way;
the command is the workflow's: mpirun -n N python -m micropolar_fem run biaxial --config C."""

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
MPIRUN = Path(sys.executable).parent / "mpirun"

CFG = """
[geometry]
h = 4.0
[loading]
axial_strain = 0.022
n_steps = 4
[output]
grid_spacing = 4.0
checkpoint_every = 2
[probes.corner]
point = [0.0, 79.7]
[probes.middle]
point = [20.25, 39.85]
[probes.cut]
line = [[0.0, 60.0], [40.5, 60.0]]
n = 28
"""


@pytest.mark.mpi
@pytest.mark.skipif(not MPIRUN.exists(), reason="the venv's mpirun is missing")
def test_two_ranks_reproduce_serial_run(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CFG)
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    base = [sys.executable, "-m", "micropolar_fem", "run", "biaxial", "--config", str(cfg),
            "--quiet", "--out"]
    r1 = subprocess.run(base + [str(tmp_path / "s")], cwd=ROOT, env=env, capture_output=True,
                        text=True, timeout=300)
    r2 = subprocess.run([str(MPIRUN), "-n", "2"] + base + [str(tmp_path / "p")], cwd=ROOT,
                        env=env, capture_output=True, text=True, timeout=300)
    assert r1.returncode == 0, r1.stderr
    assert r2.returncode == 0, r2.stderr
    with h5py.File(tmp_path / "s/fem.h5") as a, h5py.File(tmp_path / "p/fem.h5") as b:
        assert b.attrs["mpi_ranks"] == 2 and b.attrs["complete"]
        sa, sb = a["load_curve/axial_stress"][:], b["load_curve/axial_stress"][:]
        assert len(sa) == len(sb) >= 3
        assert sa[-1] > 1.5 * sa[0]
        assert np.allclose(sa, sb, rtol=1e-8)
        assert np.allclose(a["load_curve/volumetric_strain"][:],
                           b["load_curve/volumetric_strain"][:], rtol=1e-7, atol=1e-12)
        assert sorted(a["steps"]) == sorted(b["steps"])
        last = sorted(a["steps"])[-1]
        for k in ("eps_p_eq", "dissipation", "T", "u"):
            ya, yb = a["steps"][last][k][:], b["steps"][last][k][:]
            assert np.abs(ya).max() > 0  # the steps were plastic
            assert np.allclose(ya, yb, rtol=1e-6, atol=1e-9 * np.abs(ya).max()), k
        for name in ("corner", "middle", "cut"):
            for k in ("T", "u", "dissipation", "kappa"):
                pa, pb = a["probes"][name][k][:], b["probes"][name][k][:]
                assert pa.shape == pb.shape and np.isfinite(pa).all()
                assert np.allclose(pa, pb, rtol=1e-6, atol=1e-9 * max(np.abs(pa).max(), 1)), (
                    name, k)
    for d in ("s", "p"):  # a completed run removes its checkpoint; the field files stay
        assert not (tmp_path / d / "checkpoint").exists()
        with h5py.File(tmp_path / d / "fields.h5") as f:
            assert len(f["Function/dissipation"]) == len(sa)


@pytest.mark.mpi
@pytest.mark.skipif(not MPIRUN.exists(), reason="the venv's mpirun is missing")
def test_two_ranks_user_mesh_of_second_order(tmp_path):
    """`run --mesh` on a second-order mesh with probes and both field formats: 2 ranks =
    serial (the mesh problem's bounding box and the probe checks reduce over the ranks)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_fem_probes import block_msh

    msh = block_msh(tmp_path / "b2.msh", size=2.5, order=2)
    cfg = tmp_path / "c.toml"
    cfg.write_text('[material]\nmodel = "elastic"\np0 = 0.0\n[bc]\nload_u = [0.01, -0.1]\n'
                   '[loading]\nn_steps = 2\n[output]\nformat = "both"\n'
                   '[probes.cut]\nline = [[0.0, 7.0], [10.0, 7.0]]\nn = 21\n')
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    base = [sys.executable, "-m", "micropolar_fem", "run", "--mesh", str(msh), "--config",
            str(cfg), "--quiet", "--out"]
    for pre, out in (([], "s"), ([str(MPIRUN), "-n", "2"], "p")):
        r = subprocess.run(pre + base + [str(tmp_path / out)], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
    with h5py.File(tmp_path / "s/fem.h5") as a, h5py.File(tmp_path / "p/fem.h5") as b:
        for k in ("T", "u", "eps"):
            pa, pb = a["probes/cut"][k][:], b["probes/cut"][k][:]
            assert np.isfinite(pa).all() and np.abs(pa).max() > 0
            assert np.allclose(pa, pb, rtol=1e-8, atol=1e-10 * np.abs(pa).max()), k
        assert np.allclose(a["steps/000002/T"][:], b["steps/000002/T"][:], rtol=1e-8,
                           atol=1e-10, equal_nan=True)
    assert (tmp_path / "p/fields.bp").is_dir() and (tmp_path / "p/fields.h5").is_file()
