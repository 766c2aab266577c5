"""Shear-band inclination of the quick biaxial runs (paper §2.2), measured on the grain
rotations by the project's one band detector (dem.plot.band_inclination): the hexagonal
lattice fails along its own contact directions (60°); the polydisperse packing's band lies
between Roscoe's 45° + ψ/2 and Coulomb's 45° + φ/2 of its own mobilised angles at band
onset (Vardoulakis' bounds for a frictional-dilatant material). Minutes: slow."""

import h5py
import numpy as np
import pytest

from calibration.api import locate
from calibration.material import onset_targets
from common.demh5 import shearing_curves
from dem.biaxial import run_biaxial
from dem.config import load_config
from dem.plot import band_inclination

ANGLE_TOL = 3.0   # deg: the detector's spread on grain-scale bands of a 20 mm specimen


def _inclination(angle: float) -> float:
    return min(angle, 180.0 - angle)   # the band and its conjugate: one inclination


@pytest.mark.slow
def test_monodisperse_band_follows_the_lattice_at_60_degrees(tmp_path):
    path = run_biaxial(load_config("biaxial-2d-mono", quick=True), tmp_path, progress=False)
    band = band_inclination(path)
    assert band["reference"] is not None, "no band in the rotations"
    assert abs(_inclination(band["reference"]) - 60.0) < 5.0, band


@pytest.mark.slow
def test_polydisperse_band_between_roscoe_and_coulomb(tmp_path):
    path = run_biaxial(load_config("biaxial-2d-poly", quick=True), tmp_path, progress=False)
    where = locate(path)
    assert where["onset"]["strain"] is not None, "no band onset"
    t = onset_targets(shearing_curves(path), where["onset"]["strain"], where["compared_strain"])
    band = band_inclination(path, frame=where["compared_frame"])
    assert band["current"] is not None, "no band in the rotations"
    theta = _inclination(band["current"])
    roscoe, coulomb = 45.0 + t["psi"] / 2, 45.0 + t["phi"] / 2     # degrees
    assert roscoe - ANGLE_TOL <= theta <= coulomb + ANGLE_TOL, (theta, roscoe, coulomb)
    with h5py.File(path) as f:
        sa = f["history/axial_stress"][()]
    assert np.nanargmax(sa) < len(sa) - 1      # a peak, then softening
