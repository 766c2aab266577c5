"""On real DEM output (`python -m dem run ... --quick`, generated here; slow): the
consolidated specimen's mean <T> over interior REVs against the applied pressure p, and
the shear-band concentration of couple stress, skew stress, strain and curvature (Fig. 5).
Skipped, with the reason, only when `python -m dem` cannot produce a file."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from homogenisation import homogenise_frame, open_dem

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def _dem_run(scene, out):
    if importlib.util.find_spec("dem") is None:
        pytest.skip("the dem package is not importable: no real dem.h5 can be produced")
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_NUM_THREADS="1")
    res = subprocess.run([sys.executable, "-m", "dem", "run", scene, "--quick", "--out",
                          str(out), "--no-progress"], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=1800)
    path = out / "dem.h5"
    assert res.returncode == 0 and path.is_file(), (
        f"python -m dem run {scene} --quick failed (rc {res.returncode}): "
        f"{res.stderr.strip()[-300:]}")
    return path


@pytest.fixture(scope="module")
def mono(tmp_path_factory):
    return _dem_run("biaxial-2d-mono", tmp_path_factory.mktemp("mono"))


@pytest.fixture(scope="module")
def poly(tmp_path_factory):
    return _dem_run("biaxial-2d-poly", tmp_path_factory.mktemp("poly"))


def _consolidated(path):
    """The first frame of the shearing stage (the end of isotropic consolidation)."""
    dem = open_dem(path)
    with h5py.File(path, "r") as f:
        p = float(f.attrs["pressure"])
        stages = [f["frames"][f"{k:06d}"].attrs.get("stage", "") for k in dem.frame_numbers]
    num = next(k for k, s in zip(dem.frame_numbers, stages, strict=True) if s == "shearing")
    return dem, num, p


def _interior_mean_T(dem, num, rev_size, volume):
    o = homogenise_frame(dem, num, rev_size=rev_size, centres="interior", volume=volume)
    x = o["x_centre"]
    lo, hi = x.min(0), x.max(0)
    margin = 2 * rev_size * 2 * dem.radius.mean() + 1.0
    inner = o["valid"] & np.all((x > lo + margin) & (x < hi - margin), axis=1)
    assert inner.sum() > 50
    return o["T"][inner].mean(0)


@pytest.mark.parametrize("which", ["mono", "poly"])
def test_consolidated_mean_stress_approaches_pressure(which, request):
    dem, num, p = _consolidated(request.getfixturevalue(which))
    tess = {s: _interior_mean_T(dem, num, s, "tessellation") for s in (1.0, 2.0, 3.0)}
    poly = {s: _interior_mean_T(dem, num, s, "polygon") for s in (1.0, 2.0, 3.0)}
    dev = {s: np.abs(np.diag(tess[s]) / -p - 1.0).max() for s in tess}
    for s in tess:
        # unbiased volume: the isotropic pressure within 6 % (the DEM's own boundary
        # stresses differ from p by up to ~3 %; the interior mean by the residual imbalance)
        # wherever an REV holds enough grains: not the one-diameter REVs of the polydisperse
        # packing (~6 grains, ~5 of them on the boundary), whose stress follows the size of
        # the centre grain (1.01 / 1.04 / 1.08 p from the smallest to the largest third of
        # the centres, measured), so that the mean over particle-centred REVs is biased
        if which == "mono" or s >= 2.0:
            assert dev[s] < 0.06, (s, tess[s])
        assert np.abs(tess[s] - tess[s].T).max() < 0.02 * p
    if which == "poly":  # that bias vanishes as the REV grows
        assert dev[2.0] < dev[1.0] and dev[3.0] < dev[1.0], dev
    bias = {s: np.trace(poly[s]) / np.trace(tess[s]) - 1 for s in poly}
    if which == "mono":   # a hexagonal packing: the lattice law 1/(3k) at d = k diameters
        for k, b in bias.items():
            assert abs(b - 1 / (3 * k)) < 0.01, (k, b)
    assert bias[1.0] > 0.15 and abs(bias[3.0]) < 0.5 * bias[1.0]


def test_shear_band_concentrates_micropolar_fields(mono):
    dem = open_dem(mono)
    _, num0, _ = _consolidated(mono)
    o = homogenise_frame(dem, dem.frame_numbers[-1], rev_size=1.0, reference=num0)
    v = o["valid"]
    band = v & (o["eps_dev"] > np.nanpercentile(o["eps_dev"][v], 85))
    rest = v & (o["eps_dev"] < np.nanpercentile(o["eps_dev"][v], 50))
    ratio = {k: np.abs(o[k][band]).mean() / np.abs(o[k][rest]).mean()
             for k in ("couple_stress", "skew_stress", "curvature", "skew_strain")}
    # measured on this scene: 1.9, 1.4, 4.6, 9.6 (docs/homogenisation.md); the thresholds are well below
    assert ratio["couple_stress"] > 1.3 and ratio["skew_stress"] > 1.15, ratio
    assert ratio["curvature"] > 2.0 and ratio["skew_strain"] > 3.0, ratio


def test_3d_dem_frame_homogenises_in_equilibrium(tmp_path_factory):
    """3-d quick scene (a plane-strain slab 2-3 layers thick: nearly every REV touches the
    e3 walls): every REV builds, the consolidated frame is in equilibrium to the DEM's
    unbalanced-force level, and the tessellation stress is compressive and symmetric."""
    path = _dem_run("biaxial-3d-mono", tmp_path_factory.mktemp("mono3d"))
    dem, num, p = _consolidated(path)
    o = homogenise_frame(dem, num, rev_size=1.0, volume="tessellation")
    v = o["valid"]
    assert v.mean() > 0.95
    assert np.median(o["residual_force"][v]) < 0.01
    assert np.median(o["residual_moment"][v]) < 0.01
    T = o["T"][v].mean(0)
    assert np.all(np.diag(T) < 0) and np.abs(T - T.T).max() < 0.05 * np.abs(T).max()
