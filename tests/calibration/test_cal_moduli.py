"""Cosserat moduli fitted on synthetic homogenised fields of known μc and B (moduli.py)."""

import math

import numpy as np
import pytest

from calibration.moduli import band_mask, fit_cosserat_moduli, linear_fit
from common.band import Band

MU = 560.0


def synthetic_rev(n=600, mu_c=140.0, B=20.0, noise=0.0, seed=1):
    """REV fields obeying ½(T12 − T21) = 2 μc (φ − ω) and M̄ = B κ, plus relative noise."""
    rng = np.random.default_rng(seed)
    eps = rng.normal(0, 0.01, (n, 2, 2))
    rel = 0.5 * (eps[:, 0, 1] - eps[:, 1, 0])
    T = rng.normal(-20, 2, (n, 2, 2))
    T[:, 0, 1] = T[:, 1, 0] + 4 * mu_c * rel           # ½(T12 − T21) = 2 μc rel
    kappa = rng.normal(0, 0.05, (n, 2))
    M = B * kappa
    if noise:
        T[:, 0, 1] += noise * np.std(4 * mu_c * rel) * rng.standard_normal(n)
        M += noise * np.std(M) * rng.standard_normal((n, 2))
    x = rng.uniform(0, 20, (n, 2))
    return {"x": x, "T": T, "eps": eps, "Mbar": M, "kappa": kappa, "valid": np.ones(n, bool)}


def test_exact_fields_give_the_moduli():
    out = fit_cosserat_moduli(synthetic_rev(), MU)
    assert out["mu_c"]["value"] == pytest.approx(140.0, rel=1e-10)
    assert out["couple_modulus"]["value"] == pytest.approx(20.0, rel=1e-10)
    assert out["mu_c"]["source"] == out["couple_modulus"]["source"] == "fit"
    assert out["l_from_B"] == pytest.approx(math.sqrt(20.0 / (4 * MU)))


def test_noisy_fields_recover_the_moduli_within_the_standard_error():
    out = fit_cosserat_moduli(synthetic_rev(noise=1.0, n=2000), MU)
    # unit signal-to-noise with n = 2000: r ≈ 0.71, slope standard error ≈ 2.2 %
    for name, true in (("mu_c", 140.0), ("couple_modulus", 20.0)):
        f = out[name]
        assert f["significant"] and f["source"] == "fit"
        assert 0.6 < f["r"] < 0.8
        assert f["value"] == pytest.approx(true, rel=0.1)


def test_noise_only_falls_back_to_the_default_and_says_why():
    rev = synthetic_rev(mu_c=0.0, B=0.0, noise=1.0)
    rev["T"][:, 0, 1] = rev["T"][:, 1, 0] + np.random.default_rng(5).normal(0, 1, 600)
    rev["Mbar"] = np.random.default_rng(6).normal(0, 1, (600, 2))
    out = fit_cosserat_moduli(rev, MU)
    assert out["mu_c"]["source"] == "default" and out["mu_c"]["value"] == MU / 4
    assert "not significant" in out["mu_c"]["why"] and "mu/4" in out["mu_c"]["why"]
    assert out["couple_modulus"]["source"] == "default" and out["l_from_B"] is None


def test_negative_slope_is_not_a_modulus():
    out = fit_cosserat_moduli(synthetic_rev(mu_c=-50.0, B=-5.0), MU, mu_c_default=100.0)
    assert out["mu_c"]["sign"] == "-" and out["mu_c"]["significant"]
    assert out["mu_c"]["source"] == "default" and out["mu_c"]["value"] == 100.0
    assert "negative" in out["mu_c"]["why"]
    assert out["couple_modulus"]["source"] == "default"


def test_couple_fit_uses_the_band_only():
    rev = synthetic_rev(B=20.0)
    band = Band((10.0, 10.0), (0.0, 1.0), 90.0, 90.0, 2.0, 0, 0, 0, (0, 20), 10, 1, 0, [], [])
    m = band_mask(rev["x"], [band])
    assert np.array_equal(m, np.abs(rev["x"][:, 0] - 10.0) <= 2.0)
    rev["Mbar"][~m] = -rev["Mbar"][~m]          # outside the band: the opposite law
    out = fit_cosserat_moduli(rev, MU, in_band=m)
    assert out["couple_modulus"]["value"] == pytest.approx(20.0, rel=1e-10)
    assert out["couple_modulus"]["n_band"] == m.sum()


def test_linear_fit_p_value():
    x = np.arange(10.0)
    assert linear_fit(x, 2 * x + 1)["p"] < 1e-10
    assert linear_fit(x, np.ones(10))["p"] == 1.0       # no variation: nothing to fit
