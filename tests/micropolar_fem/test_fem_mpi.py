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
