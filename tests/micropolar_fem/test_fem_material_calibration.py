"""Material-point paths and the Ehlers fit to stress-strain / volumetric curves."""

import math
from dataclasses import replace

import numpy as np
import pytest

from micropolar_fem.calibration import dilatancy_angle, element_test, fit_ehlers_to_curves
from micropolar_fem.ehlers import (
    beta_of_xi,
    beta_peak,
    default_sand,
    friction_angle_triaxial,
    softening_modulus,
)


def test_biaxial_elastic_branch_closed_form():
    """Before yield: plane-strain modulus E/(1 - nu^2) and lateral ratio nu/(1 - nu)."""
    p = default_sand()
    res = element_test(p, "biaxial", axial_strain_max=0.004, n_steps=4)
    assert np.all(res["status"] == 0)
    E = p.mu * (3 * p.lam + 2 * p.mu) / (p.lam + p.mu)
    nu = p.lam / (2 * (p.lam + p.mu))
    slope = (res["axial_stress"][-1] - res["axial_stress"][0]) / res["axial_strain"][-1]
    assert slope == pytest.approx(E / (1 - nu**2), rel=1e-9)
    ratio = -res["lateral_strain"][-1] / res["axial_strain"][-1]
    assert ratio == pytest.approx(nu / (1 - nu), rel=1e-9)
    np.testing.assert_allclose(res["lateral_stress"], p.p0, rtol=1e-9)


def test_triaxial_dilatancy_angle_of_the_potential():
    """Perfectly plastic cone: at the limit state the elastic rates vanish and the
    volumetric/axial rate ratio is the flow direction dG/dT at triaxial compression:
    dev/de1 = -3 psi2 beta / (sqrt(psi1/3) - psi2 beta) (compression positive)."""
    b, ps1, ps2 = 0.22, 1.3, 0.35
    p = replace(default_sand(), beta=b, beta0=b, beta_res=b, xi_h=0.0, xi_s=0.0, kappa=0.0,
                psi1=ps1, psi2=ps2)
    res = element_test(p, "triaxial", axial_strain_max=0.1, n_steps=100)
    # G = sqrt(psi1 II) + psi2 beta I; triaxial compression (axial deviator -2a, II = 3a^2):
    # dG/ds_ax = psi1 (-2a) / (2 sqrt(3 psi1) a) + psi2 b = -sqrt(psi1/3) + psi2 b
    n_ax = -math.sqrt(ps1 / 3.0) + ps2 * b
    n_v = 3.0 * ps2 * b  # tr dG/dT (tension positive: dilation)
    # compression-positive rates de1 = -n_ax, dev = -n_v: sin psi = -dev / (2 de1 - dev)
    sin_psi = n_v / (-2.0 * n_ax + n_v)
    assert sin_psi > 0.1
    assert res["psi_deg"] == pytest.approx(math.degrees(math.asin(sin_psi)), abs=1e-6)


def test_dilatancy_angle_of_a_known_curve():
    e1 = np.linspace(0, 0.1, 101)
    sin_psi = 0.2
    # after the maximum contraction at e1 = 0.02 the rate dev/de1 = -2 s/(1 - s)
    ev = np.where(e1 < 0.02, 0.3 * e1, 0.006 - 2 * sin_psi / (1 - sin_psi) * (e1 - 0.02))
    assert dilatancy_angle(e1, ev) == pytest.approx(math.degrees(math.asin(sin_psi)), abs=1e-9)


def test_hardening_law_limits_and_derivative():
    p = default_sand()
    pp = p.pack()
    assert beta_of_xi(pp, 0.0)[0] == pytest.approx(p.beta0, rel=1e-15)
    assert beta_of_xi(pp, 1e4)[0] == pytest.approx(p.beta_res, rel=1e-12)
    for xi in (1e-4, 3e-3, 0.02, 0.3):
        h = 1e-7
        fd = (beta_of_xi(pp, xi + h)[0] - beta_of_xi(pp, xi - h)[0]) / (2 * h)
        assert beta_of_xi(pp, xi)[1] == pytest.approx(fd, rel=1e-6)
    bmax, xm = beta_peak(p)
    assert p.beta_res < bmax <= p.beta and xm > 0
    assert abs(beta_of_xi(pp, xm)[1]) < 1e-8
    assert softening_modulus(p) < 0
    assert softening_modulus(replace(p, xi_s=0.0)) == 0.0


def test_peak_of_integrated_triaxial_path_is_the_cone_at_peak_beta():
    """With hardening/softening, the triaxial peak friction is the open-cone angle at the
    maximum of beta(xi) (kappa = 0 and the pressure dependence of the path removed)."""
    p = replace(default_sand(), kappa=0.0)
    res = element_test(p, "triaxial", axial_strain_max=0.12, n_steps=600)
    bmax, _ = beta_peak(p)
    expect = friction_angle_triaxial(p.alpha, bmax, p.gamma, p.m)
    # the discrete path samples beta(xi) near its maximum: error ~ (dxi)^2 beta''
    assert res["phi_peak_deg"] == pytest.approx(expect, abs=0.02)


def test_fit_recovers_parameters_of_a_model_generated_curve():
    true = replace(default_sand(), lam=600.0, mu=900.0, beta=0.19, beta0=0.19, beta_res=0.19,
                   xi_h=0.0, xi_s=0.0, psi2=0.4)
    r = element_test(true, "biaxial", 0.1, 200)
    prm, rep = fit_ehlers_to_curves(r["axial_strain"], r["stress_ratio"],
                                    r["volumetric_strain"], 20.0,
                                    lateral_strain=r["lateral_strain"],
                                    base=replace(true, beta=0.25, beta0=0.25, beta_res=0.25,
                                                 psi2=0.2, lam=100.0, mu=100.0))
    assert prm.lam == pytest.approx(600.0, rel=1e-6) and prm.mu == pytest.approx(900.0, rel=1e-6)
    assert rep["phi_fit_deg"] == pytest.approx(rep["phi_target_deg"], abs=0.05)
    assert rep["psi_fit_deg"] == pytest.approx(rep["psi_target_deg"], abs=0.1)
    assert prm.beta == pytest.approx(0.19, rel=0.01)
    assert prm.psi2 == pytest.approx(0.4, rel=0.02)
    prm.validate()


def test_fit_with_hardening_law_matches_peak_and_dilatancy():
    """A DEM-like curve (model-generated with softening); the fit keeps base's hardening
    shape and must reproduce the peak friction and the dilatancy angles of the curve."""
    true = replace(default_sand(), beta=0.2, beta0=0.15, beta_res=0.17, psi2=0.3)
    r = element_test(true, "biaxial", 0.12, 240)
    prm, rep = fit_ehlers_to_curves(r["axial_strain"], r["stress_ratio"],
                                    r["volumetric_strain"], 20.0,
                                    lateral_strain=r["lateral_strain"])
    assert rep["phi_fit_deg"] == pytest.approx(r["phi_peak_deg"], abs=0.05)
    assert rep["psi_fit_deg"] == pytest.approx(r["psi_deg"], abs=0.1)
    check = element_test(prm, "biaxial", 0.12, 240)
    assert check["phi_peak_deg"] == pytest.approx(r["phi_peak_deg"], abs=0.1)
    assert prm.beta0 / prm.beta == pytest.approx(default_sand().beta0 / default_sand().beta)


def test_calibration_cli(tmp_path, capsys):
    from micropolar_fem.calibration import main

    out = tmp_path / "c.csv"
    assert main(["--kind", "triaxial", "--steps", "60", "--set", "kappa=0", "--set", "xi_h=0",
                 "--set", "xi_s=0", "--set", "beta0=0.2154", "--set", "beta_res=0.2154",
                 "--csv", str(out)]) == 0
    text = capsys.readouterr().out
    assert "peak friction 35.00 deg" in text  # perfectly plastic cone: the closed form
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (61, 4) and data[-1, 0] == pytest.approx(0.2)
    assert main(["--set", "gamma=3"]) == 2
    assert "gamma" in capsys.readouterr().err
    assert main(["--set", "bta=0.1"]) == 2


def test_fit_softening_shape_of_a_noisy_curve():
    """A softening curve with 0.3 % noise on the stress ratio and a different hardening
    shape than the base: peak angle, dilatancy, end angle and peak strain are matched."""
    true = replace(default_sand(), lam=500.0, mu=1000.0, beta=0.24, beta0=0.15, beta_res=0.16,
                   xi_h=0.01, xi_s=0.05, psi2=0.35)
    r = element_test(true, "biaxial", 0.15, 300)
    R = r["stress_ratio"] * (1 + 0.003 * np.random.default_rng(0).normal(size=len(r["stress_ratio"])))
    prm, rep = fit_ehlers_to_curves(r["axial_strain"], R, r["volumetric_strain"], 20.0,
                                    lateral_strain=r["lateral_strain"])
    assert rep["fitted_softening"] and rep["fitted_peak_strain"]
    assert rep["phi_fit_deg"] == pytest.approx(rep["phi_target_deg"], abs=0.1)
    assert rep["psi_fit_deg"] == pytest.approx(rep["psi_target_deg"], abs=0.1)
    assert rep["phi_end_fit_deg"] == pytest.approx(rep["phi_end_target_deg"], abs=0.2)
    assert rep["peak_strain_fit"] == pytest.approx(rep["peak_strain_target"], rel=0.05)
    assert prm.mu == pytest.approx(1000.0, rel=0.02)


def test_point_driver_and_plane_strain_kernel_agree():
    """The biaxial element test (reduced driver, e33 = 0) replayed through the FEM kernel
    constitutive_update step by step gives the same stresses: calibration and FEM use one law."""
    from micropolar_fem.return_map import HISTORY_SIZE, constitutive_update, initial_history

    p = default_sand()
    r = element_test(p, "biaxial", 0.08, 80)
    hist = initial_history(1)
    pp = p.pack()
    for k in range(1, len(r["axial_strain"])):
        e = np.array([[-r["lateral_strain"][k], -r["axial_strain"][k], 0, 0, 0, 0]])
        s, C = np.zeros((1, 6)), np.zeros((1, 6, 6))
        hn, st = np.zeros((1, HISTORY_SIZE)), np.zeros(1, np.int32)
        constitutive_update(e, hist, pp, s, C, hn, st)
        assert st[0] >= 0
        hist = hn
        assert -s[0, 1] == pytest.approx(r["axial_stress"][k], rel=1e-8)
        assert -s[0, 0] == pytest.approx(p.p0, rel=1e-8)
    assert r["status"].max() == 1 and hist[0, 10] > 0.01  # well into softening


def dem_like_curve(n=140, e_max=0.1, phi_peak=34.0, phi_res=30.0, e_peak=0.03, psi=12.0,
                   noise=0.01, seed=3):
    """Not model-generated: the shape of the quick DEM curves (results/paper-quick): a fast
    rise, an early peak of friction phi_peak at e_peak, softening towards phi_res, 1 % noise
    on R; contraction, then dilatancy at sin psi = -dev/(2 de1 - dev)."""
    rng = np.random.default_rng(seed)
    e = np.linspace(0.0, e_max, n)
    Rf = lambda a: (1 + math.sin(math.radians(a))) / (1 - math.sin(math.radians(a)))  # noqa: E731
    Rp, Rr = Rf(phi_peak), Rf(phi_res)
    rise = np.tanh(e / (0.3 * e_peak)) / math.tanh(1 / 0.3)
    soft = 1 - np.exp(-np.maximum(e - e_peak, 0) / (e_max - e_peak))
    R = 1 + (Rp - 1) * np.minimum(rise, 1.0) - (Rp - Rr) * soft / (1 - math.exp(-1))
    s = math.sin(math.radians(psi))
    ev = np.where(e < 0.6 * e_peak, 0.4 * e, 0.4 * 0.6 * e_peak - 2 * s / (1 - s) * (e - 0.6 * e_peak))
    R = R * (1 + noise * rng.normal(size=n))
    ev = ev + 2e-4 * rng.normal(size=n)
    return e, R, ev, ev - e   # plane strain: lateral strain = ev - e1


def test_fit_of_a_noisy_dem_like_curve_with_early_peak_and_softening():
    """The fit converges on a curve the model did not generate, stays in its bounds and the
    fitted set, integrated again independently, has the curve's peak friction and dilatancy
    angles (tolerances: the fit's own 0.05/0.1 deg plus the path discretisation)."""
    from micropolar_fem.calibration import FIT_BOUNDS, curve_targets

    e, R, ev, el = dem_like_curve()
    prm, rep = fit_ehlers_to_curves(e, R, ev, 20.0, lateral_strain=el, internal_length=1.0)
    assert rep["converged"], rep["attempts"]
    assert rep["level"] in ("softening", "peak_dilatancy", "perfectly_plastic")
    assert {"beta", "psi2", "lam", "mu"} <= set(rep["fitted"])
    # the targets of the noisy curve: the running median keeps phi_peak within ~2 sigma of
    # the noise-free 34 deg (1 % on R is 0.24 deg of friction at R = 3.5)
    tg = curve_targets(e, R, ev, "biaxial", el)
    assert tg["phi"] == pytest.approx(34.0, abs=0.5)
    assert tg["peak_strain"] == pytest.approx(0.03, abs=0.01)
    check = element_test(prm, "biaxial", 0.1, 150)
    assert check["phi_peak_deg"] == pytest.approx(rep["phi_target_deg"], abs=0.1)
    assert check["psi_deg"] == pytest.approx(rep["psi_target_deg"], abs=0.15)
    lo, hi = FIT_BOUNDS["psi2"]
    assert lo <= prm.psi2 <= hi and prm.beta_res <= prm.beta and prm.beta0 <= prm.beta


def test_fit_falls_back_within_itself_on_a_collapsed_curve():
    """A curve whose last samples collapse (R < 1, as the quick mono DEM run at 9 % strain):
    the end-friction target is unreachable (beta_res would go to 0 and the return mapping
    fail, the old 'return mapping failed at axial strain -0.048'); the fit reports that level
    and still returns a set matching phi_peak and psi, within FIT_BOUNDS."""
    from micropolar_fem.calibration import FIT_BOUNDS

    e, R, ev, _ = dem_like_curve(noise=0.0, phi_res=33.0)
    R = R.copy()
    R[-15:] = 0.7   # collapse
    prm, rep = fit_ehlers_to_curves(e, R, ev, 20.0, lateral_strain=ev - e)
    assert rep["phi_end_target_deg"] < 0
    assert rep["converged"] and rep["attempts"][-1]["outcome"] == "converged"
    check = element_test(prm, "biaxial", 0.1, 150)
    assert check["phi_peak_deg"] == pytest.approx(rep["phi_target_deg"], abs=0.1)
    assert check["psi_deg"] == pytest.approx(rep["psi_target_deg"], abs=0.15)
    assert prm.beta_res / prm.beta >= FIT_BOUNDS["beta_res/beta"][0] - 1e-12
