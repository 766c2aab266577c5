"""Shear-band inclination of the quick biaxial runs (paper §2.2): 60° for the hexagonal
packing (its contact directions), tending to 45° for the polydisperse one. Minutes: slow."""

import h5py
import numpy as np
import pytest

from dem.biaxial import run_biaxial
from dem.config import load_config
from dem.plot import particle_field, shear_band_angle


def _angle(path, reference: bool):
    """Band inclination at the last frame, located on the grains' positions at the end of
    consolidation (reference = True: the lattice's own directions) or the current ones."""
    with h5py.File(path) as f:
        names = sorted(f["frames"], key=int)
        k = len(names) - 1
        rot, _ = particle_field(f, k, "rotation")
        ref = next(q for q, nm in enumerate(names) if f["frames"][nm].attrs["stage"] == "shearing")
        x = f["frames"][names[ref if reference else k]]["x"][()]
        d = 2 * f["particles/radius"][()].mean()
    theta, conc = shear_band_angle(x, rot, d)
    return min(theta, 180.0 - theta), conc   # the band and its conjugate: one inclination


@pytest.mark.slow
def test_monodisperse_band_at_60_degrees(tmp_path):
    path = run_biaxial(load_config("biaxial-2d-mono", quick=True), tmp_path, progress=False)
    theta, conc = _angle(path, reference=True)
    assert abs(theta - 60.0) < 5.0, theta
    assert conc > 0.3          # rotations concentrate in the band


@pytest.mark.slow
def test_polydisperse_band_tends_to_45_degrees(tmp_path):
    path = run_biaxial(load_config("biaxial-2d-poly", quick=True), tmp_path, progress=False)
    theta, _ = _angle(path, reference=False)
    assert abs(theta - 45.0) < 8.0, theta
    with h5py.File(path) as f:
        sa = f["history/axial_stress"][()]
    assert np.argmax(sa) < len(sa) - 1      # a peak, then softening
