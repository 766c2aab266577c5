"""Ehlers parameters: validation messages, invariants, the open-cone friction angle."""

import math
from dataclasses import replace

import numpy as np
import pytest

from common.config import ConfigError
from micropolar_fem.calibration import element_test
from micropolar_fem.ehlers import (
    THETA_MAX,
    EhlersParams,
    beta_for_friction_angle,
    default_sand,
    friction_angle_triaxial,
    lode_term,
    yield_function,
)


@pytest.mark.parametrize("field, value, fragment", [
    ("gamma", 2.6, "3 sqrt(3)/2"),
    ("gamma", -0.1, "gamma"),
    ("mu", -5.0, "> 0"),
    ("lam", -700.0, "bulk"),
    ("mu_c", -1.0, ">= 0"),
    ("psi2", 1.5, "0 <= psi2 <= 1"),
    ("psi1", 0.0, "> 0"),
    ("kappa", -0.1, ">= 0"),
    ("beta", 0.05, "open cone"),
    ("beta0", 0.3, "<= beta"),
    ("l", -1.0, ">= 0"),
    ("max_iter", 2.5, "integer"),
    ("eta", -0.1, ">= 0"),
])
def test_invalid_parameters_rejected_with_name_and_range(field, value, fragment):
    p = replace(default_sand(), alpha=0.01 if field == "beta" else 0.0, **{field: value})
    with pytest.raises(ConfigError) as err:
        p.validate()
    assert err.value.field == field and err.value.value == value
    assert fragment in err.value.allowed
    assert field in str(err.value)


def test_couple_term_needs_internal_length():
    with pytest.raises(ConfigError) as err:
        replace(default_sand(), c_m=0.5, l=0.0).validate()
    assert err.value.field == "l"


def test_initial_state_must_be_inside_yield_surface():
    with pytest.raises(ConfigError) as err:  # huge cap curvature closes the surface below p0
        replace(default_sand(), epsilon=0.1).validate()
    assert err.value.field == "p0"


def test_unknown_key_rejected():
    with pytest.raises(ConfigError) as err:
        EhlersParams.from_dict({"beta": 0.2, "bta": 0.1})
    assert err.value.field == "bta"


def test_default_parameters_valid():
    default_sand().validate()


def test_lode_term_bounds_and_extremes():
    p = replace(default_sand(), c_m=0.7)
    rng = np.random.default_rng(0)
    th = np.array([lode_term(rng.normal(size=6) * 10, rng.normal() * 10, p)
                   for _ in range(2000)])
    assert np.all(np.abs(th) <= THETA_MAX * (1 + 1e-12))
    assert th.max() > 0.9 * THETA_MAX and th.min() < -0.9 * THETA_MAX
    # triaxial compression (axial most compressive, tension positive): theta = -2/(3 sqrt 3)
    assert lode_term([-20, -60, 0, 0, 0, 0], -20, p) == pytest.approx(-THETA_MAX, rel=1e-12)
    assert lode_term([-60, -20, 0, 0, 0, 0], -60, p) == pytest.approx(THETA_MAX, rel=1e-12)
    # pure shear in the plane with sigma33 the mean: theta = 0
    assert lode_term([-20, -20, 5, 5, 0, 0], -20, p) == pytest.approx(0.0, abs=1e-14)


def test_yield_function_closed_form_triaxial():
    """F on a triaxial-compression state equals the hand-evaluated Ehlers formula."""
    p = replace(default_sand(), alpha=0.01, delta=1e-3, epsilon=2e-4)
    sa, sl = -70.0, -20.0
    i1 = sa + 2 * sl
    ii = (sa - sl) ** 2 / 3
    phi = ii * (1 - p.gamma * THETA_MAX) ** p.m + 0.5 * p.alpha * i1**2 + p.delta**2 * i1**4
    f = math.sqrt(phi) + p.beta0 * i1 + p.epsilon * i1**2 - p.kappa
    assert yield_function([sl, sa, 0, 0, 0, 0], sl, p) == pytest.approx(f, rel=1e-13)
    # the hardening law: beta(xi) -> beta_res for xi >> xi_s
    f_res = math.sqrt(phi) + p.beta_res * i1 + p.epsilon * i1**2 - p.kappa
    assert yield_function([sl, sa, 0, 0, 0, 0], sl, p, xi=1e3) == pytest.approx(f_res, rel=1e-12)
    # the skew stress does not enter F (beta at xi = 0 is beta0)
    assert yield_function([sl, sa, 3.0, -3.0, 0, 0], sl, p) == pytest.approx(f, rel=1e-13)


def test_cone_friction_angle_formula_closed_form():
    assert friction_angle_triaxial(0.0, 0.26, 0.0, 1.0) == pytest.approx(33.46, abs=0.01)
    for phi in (20.0, 33.5, 45.0):
        b = beta_for_friction_angle(phi, 0.01, 1.2, 0.6)
        assert friction_angle_triaxial(0.01, b, 1.2, 0.6) == pytest.approx(phi, abs=1e-10)


@pytest.mark.parametrize("gamma, m", [(0.0, 1.0), (1.5, 0.55)])
def test_cone_friction_angle_against_integrated_triaxial_path(gamma, m):
    """The open cone's M_c formula (docs/design.md §6) against the stress ratio reached by the
    return mapping on a strain-driven triaxial compression path (lateral stress held)."""
    p = EhlersParams(beta=0.26, beta0=0.26, beta_res=0.26, gamma=gamma, m=m, kappa=0.0,
                     alpha=0.0, delta=0.0, epsilon=0.0, psi2=0.3)
    res = element_test(p, "triaxial", axial_strain_max=0.05, n_steps=100)
    expect = friction_angle_triaxial(0.0, 0.26, gamma, m)
    if gamma == 0.0:
        assert expect == pytest.approx(33.46, abs=0.01)
    # the limit state is reached exactly (perfect plasticity): round-off only
    assert res["phi_peak_deg"] == pytest.approx(expect, abs=1e-6)
    assert res["mobilised_friction_deg"][-1] == pytest.approx(expect, abs=1e-6)
