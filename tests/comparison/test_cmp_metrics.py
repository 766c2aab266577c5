"""Profile agreement metrics on profiles with known offsets, widths and signs."""

import numpy as np
import pytest

from comparison.metrics import agreement, normalise

S = np.linspace(-20.0, 20.0, 401)   # h = 0.1 mm


def gauss(s0=0.0, w=4.0, amp=1.0, base=0.0):
    sig = w / 2.3548200450309493
    return base + amp * np.exp(-0.5 * (S - s0) ** 2 / sig**2)


def test_identical_profiles_agree_perfectly():
    m = agreement(S, gauss(), gauss())
    assert m["correlation"] == pytest.approx(1.0)
    assert m["l2"] == pytest.approx(0.0, abs=1e-12)
    assert m["peak_offset"] == pytest.approx(0.0, abs=1e-12)
    assert m["width_ratio"] == pytest.approx(1.0)
    assert m["peak_sign_agrees"]


def test_metrics_invariant_to_background_and_scale():
    """Normalisation removes units: the metrics compare shapes, not magnitudes."""
    a = agreement(S, gauss(1.3, 3.0), gauss(0.0, 5.0))
    b = agreement(S, 20.0 + 1e3 * gauss(1.3, 3.0), -4.0 + 1e-3 * gauss(0.0, 5.0))
    for k in ("peak_offset", "width_ratio", "correlation", "l2", "lag"):
        assert b[k] == pytest.approx(a[k], rel=1e-9, abs=1e-12)


def test_known_offset_and_width_ratio():
    # parabola refinement on h = 0.1 of a Gaussian with σ ≥ 1.2 mm: |error| < 0.01 h
    m = agreement(S, gauss(1.234, 3.0), gauss(0.0, 6.0))
    assert m["peak_offset"] == pytest.approx(1.234, abs=1e-3)
    assert m["lag"] == pytest.approx(1.234, abs=0.02)
    # linear crossing interpolation: |Δw| <= 2 · h²/8 · 0.33/σ per profile
    assert m["width_ratio"] == pytest.approx(0.5, abs=2e-3)
    assert 0 < m["correlation"] < 1


def test_sign_flip_is_reported():
    m = agreement(S, gauss(), -gauss())
    assert m["correlation"] == pytest.approx(-1.0)
    assert not m["peak_sign_agrees"]
    assert m["l2"] == pytest.approx(np.sqrt(np.mean((2 * normalise(gauss())[0]) ** 2)))


def test_two_lobed_profile_lag():
    """Derivative-like (curvature) profiles: the cross-correlation lag finds the shift."""
    sig = 2.0
    f = lambda s0: -(S - s0) * np.exp(-0.5 * (S - s0) ** 2 / sig**2)  # noqa: E731
    m = agreement(S, f(0.7), f(0.0))
    assert m["lag"] == pytest.approx(0.7, abs=0.02)


def test_too_few_finite_points():
    d = np.full(S.size, np.nan)
    d[:2] = 1.0
    m = agreement(S, d, gauss())
    assert m["correlation"] is None and m["n_points"] == 2


def test_smoothed_correlation_removes_grain_scale_noise_and_nothing_else():
    """DEM = Gaussian band (σ_g) + a grain-period ripple (λ = 1 mm): a Gaussian filter of
    L = 1 mm damps the ripple by exp(−2π²L²/λ²) ≈ 3e-9 and turns the band into the Gaussian of
    σ' = √(σ_g² + L²), so the smoothed correlation is that of two Gaussians (σ', σ_g), computed
    here in closed form; the raw correlation stays low."""
    s = np.linspace(-12.0, 12.0, 2401)
    sg, L = 1.5, 1.0
    fem = np.exp(-0.5 * s**2 / sg**2)
    dem = fem + 0.8 * np.cos(2 * np.pi * s / 1.0)
    m = agreement(s, dem, fem, smooth=L)
    sp = np.hypot(sg, L)
    expect = np.corrcoef(np.exp(-0.5 * s**2 / sp**2), fem)[0, 1]
    # scipy truncates the filter at 4 σ: 6e-5 of its mass, far below the tolerance
    assert m["correlation_dem_smoothed"] == pytest.approx(expect, abs=5e-4)
    assert m["correlation"] < 0.6 < expect
    assert m["smoothing_length"] == L
    assert "correlation_dem_smoothed" not in agreement(s, dem, fem)
