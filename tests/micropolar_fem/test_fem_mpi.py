"""Serial and 2 MPI ranks give the same biaxial load curve (elasto-plastic steps)."""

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
fields = false
"""


@pytest.mark.mpi
@pytest.mark.skipif(not MPIRUN.exists(), reason="the venv's mpirun is missing")
def test_two_ranks_reproduce_serial_load_curve(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CFG)
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    base = [sys.executable, "-m", "micropolar_fem", "run", str(cfg), "--quiet", "--out"]
    r1 = subprocess.run(base + [str(tmp_path / "s")], cwd=ROOT, env=env, capture_output=True,
                        text=True, timeout=300)
    r2 = subprocess.run([str(MPIRUN), "-n", "2"] + base + [str(tmp_path / "p")], cwd=ROOT,
                        env=env, capture_output=True, text=True, timeout=300)
    assert r1.returncode == 0, r1.stderr
    assert r2.returncode == 0, r2.stderr
    with h5py.File(tmp_path / "s/fem.h5") as a, h5py.File(tmp_path / "p/fem.h5") as b:
        assert b.attrs["mpi_ranks"] == 2
        sa, sb = a["load_curve/axial_stress"][:], b["load_curve/axial_stress"][:]
        assert len(sa) == len(sb) >= 3
        assert sa[-1] > 1.5 * sa[0]
        assert np.allclose(sa, sb, rtol=1e-8)
        assert np.allclose(a["load_curve/volumetric_strain"][:],
                           b["load_curve/volumetric_strain"][:], rtol=1e-7, atol=1e-12)
        last = sorted(a["steps"])[-1]
        ya, yb = a["steps"][last]["eps_p_eq"][:], b["steps"][last]["eps_p_eq"][:]
        assert ya.max() > 0  # the steps were plastic
        assert np.allclose(ya, yb, rtol=1e-6, atol=1e-12)
