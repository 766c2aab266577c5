"""The band detector recovers known straight bands (angle, width, position).

Synthetic indicator: g(d) = exp(−d²/2σ²) across a straight line (FWHM w = 2.355σ), sampled
on a grid of spacing h = 0.5 mm over a 40 × 80 mm specimen (the quick FEM sampling grid).

Tolerances, noise-free, from the method's resolution:
- centre: the three-point parabola locates a Gaussian peak sampled at h to better than
  0.05 h per scan line when σ ≥ 1.2 h (its error is the cubic term of the Gaussian's Taylor
  series over ±h); the line fit averages it, so |Δc| ≤ 0.05 h;
- angle: two ends of a scan extent L off by ±0.05 h tilt the line by at most 2·0.05h/L rad;
- width: the binned profile (bins h/4) underestimates the peak by ≤ (h/8)²/(2σ²) relative,
  which moves each half-level crossing by ≤ 0.01 h; with the linear crossing interpolation
  (error 0.04 h²/σ per side) |Δw| ≤ 0.05 h.
With noise (5 % of the amplitude, i.i.d.): the truth lies within 4 bootstrap standard
deviations plus the noise-free tolerance.
"""

import math

import numpy as np
import pytest

from comparison.band import NoBandError, detect_band, fwhm

H_GRID = 0.5
XS = np.arange(0.0, 40.0 + 1e-9, H_GRID)
YS = np.arange(0.0, 80.0 + 1e-9, H_GRID)


def gaussian_band(angle_deg, width, centre=(20.3, 40.1), amp=1.0, noise=0.0, seed=0):
    X, Y = np.meshgrid(XS, YS)
    th = math.radians(angle_deg)
    n = np.array([math.sin(th), -math.cos(th)])
    d = (X - centre[0]) * n[0] + (Y - centre[1]) * n[1]
    sig = width / 2.3548200450309493
    f = amp * np.exp(-0.5 * d**2 / sig**2)
    if noise:
        f = f + noise * amp * np.random.default_rng(seed).standard_normal(f.shape)
    return f, n


def _errors(b, angle, width, centre, n):
    d_inc = ((b.inclination_deg - angle + 90.0) % 180.0) - 90.0
    d_c = float((np.asarray(b.centre) - np.asarray(centre)) @ n)
    return d_inc, b.width - width, d_c


@pytest.mark.parametrize("angle", [30.0, 45.0, 60.0, 75.0, 120.0, 150.0])
@pytest.mark.parametrize("width", [3.0, 6.0])
def test_noise_free_band_recovered_within_resolution(angle, width):
    centre = (20.3, 40.1)
    f, n = gaussian_band(angle, width, centre)
    b = detect_band(XS, YS, f, n_boot=20)
    d_inc, d_w, d_c = _errors(b, angle, width, centre, n)
    # the scan coordinate is y for steep bands, x for shallow ones
    L = b.extent[1] - b.extent[0]
    tol_angle = math.degrees(2 * 0.05 * H_GRID / L)
    assert abs(d_inc) <= tol_angle, (d_inc, tol_angle)
    assert abs(d_w) <= 0.05 * H_GRID
    assert abs(d_c) <= 0.05 * H_GRID
    assert b.angle_deg == pytest.approx(min(angle, 180 - angle), abs=tol_angle)


@pytest.mark.parametrize("angle,width", [(60.0, 4.0), (45.0, 6.0), (120.0, 3.0)])
def test_noisy_band_within_bootstrap_uncertainty(angle, width):
    centre = (19.7, 38.0)
    f, n = gaussian_band(angle, width, centre, noise=0.05, seed=int(angle))
    b = detect_band(XS, YS, f, n_boot=200, seed=1)
    d_inc, d_w, d_c = _errors(b, angle, width, centre, n)
    L = b.extent[1] - b.extent[0]
    assert abs(d_inc) <= 4 * b.sigma_inclination_deg + math.degrees(0.1 * H_GRID / L)
    assert abs(d_w) <= 4 * b.sigma_width + 0.05 * H_GRID
    assert abs(d_c) <= 4 * b.sigma_centre + 0.05 * H_GRID
    # the uncertainties are informative: small against the quantities themselves
    assert 0 < b.sigma_inclination_deg < 1.0
    assert 0 < b.sigma_width < 0.1 * width


def test_uncertainty_grows_with_noise():
    f1, _ = gaussian_band(60.0, 4.0, noise=0.02, seed=3)
    f2, _ = gaussian_band(60.0, 4.0, noise=0.10, seed=3)
    b1 = detect_band(XS, YS, f1, n_boot=100)
    b2 = detect_band(XS, YS, f2, n_boot=100)
    assert b2.sigma_inclination_deg > 2 * b1.sigma_inclination_deg
    assert b2.sigma_width > 2 * b1.sigma_width


def test_weaker_secondary_band_does_not_capture_the_primary():
    f1, n = gaussian_band(60.0, 4.0, centre=(20.0, 40.0))
    f2, _ = gaussian_band(120.0, 4.0, centre=(30.0, 20.0), amp=0.6)
    b = detect_band(XS, YS, np.maximum(f1, f2), n_boot=20)
    assert b.inclination_deg == pytest.approx(60.0, abs=0.5)
    assert abs((np.asarray(b.centre) - [20.0, 40.0]) @ n) < 0.25 * H_GRID


def test_background_level_and_scale_do_not_matter():
    f, _ = gaussian_band(60.0, 4.0)
    b0 = detect_band(XS, YS, f, n_boot=10)
    b1 = detect_band(XS, YS, 3.0 + 250.0 * f, n_boot=10)
    assert b1.inclination_deg == pytest.approx(b0.inclination_deg, abs=1e-9)
    assert b1.width == pytest.approx(b0.width, rel=1e-9)
    assert b1.amplitude == pytest.approx(250.0 * b0.amplitude, rel=1e-9)


def test_flat_indicator_has_no_band():
    with pytest.raises(NoBandError):
        detect_band(XS, YS, np.full((YS.size, XS.size), 0.3))


def test_fwhm_of_sampled_gaussian():
    sig = 1.3
    s = np.arange(-10, 10 + 1e-9, 0.1)
    f = np.exp(-0.5 * s**2 / sig**2)
    # linear interpolation of the crossings: error <= h²/8 |f''/f'| per side (0.328/σ)
    assert fwhm(s, f, 0.0) == pytest.approx(2.3548200450309493 * sig, abs=2 * 0.1**2 / 8 * 0.33 / sig)
    assert math.isnan(fwhm(s[:80], f[:80], 0.0))  # the right crossing is missing


def test_conjugate_crossing_bands_pick_the_stronger():
    """An X of two bands through one point (the DEM's conjugate bands): the detector follows
    one of them (the stronger) instead of averaging the two into a vertical line."""
    f1, n = gaussian_band(60.0, 3.0, centre=(20.0, 40.0))
    f2, _ = gaussian_band(120.0, 3.0, centre=(20.0, 40.0), amp=0.9)
    b = detect_band(XS, YS, np.maximum(f1, f2), n_boot=20)
    assert b.inclination_deg == pytest.approx(60.0, abs=0.5)
    assert b.width == pytest.approx(3.0, rel=0.1)
