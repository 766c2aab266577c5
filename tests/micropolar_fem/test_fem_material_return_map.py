"""Return mapping of the micropolar Ehlers model: consistency, flow rule, tangent, apex."""

import math
from dataclasses import replace

import numpy as np
import pytest

from micropolar_fem.ehlers import (
    EhlersParams,
    default_sand,
    plastic_potential_gradient,
    yield_function,
)
from micropolar_fem.return_map import (
    HISTORY_SIZE,
    constitutive_update,
    elastic_tangent,
    initial_history,
)

# parameter sets: the default sand, a Lode-free cone with hardening, couple stress in F/G
# with softening, and a capped surface (alpha, delta, epsilon > 0)
PARAMS = {
    "default": EhlersParams(),
    "cone_hardening": EhlersParams(gamma=0.0, beta0=0.18, xi_h=0.01, kappa=0.0),
    "couple_softening": EhlersParams(c_m=0.5, beta0=0.16, xi_h=0.005, beta_res=0.17,
                                     xi_s=0.05),
    "cap": EhlersParams(alpha=0.01, delta=2e-4, epsilon=1e-4, kappa=0.1, gamma=1.0, m=0.6),
}


def update(params, e, hist=None):
    e = np.atleast_2d(np.asarray(e, float))
    n = len(e)
    h0 = initial_history(n) if hist is None else hist
    s, C = np.zeros((n, 6)), np.zeros((n, 6, 6))
    h1, st = np.zeros((n, HISTORY_SIZE)), np.zeros(n, np.int32)
    constitutive_update(e, h0, params.pack(), s, C, h1, st)
    return s, C, h1, st


def plastic_strains(seed, n, scale=0.01):
    """Random generalised strains with a dominant compression so most points yield."""
    rng = np.random.default_rng(seed)
    e = rng.normal(size=(n, 6)) * scale
    e[:, 1] -= 3.0 * scale  # axial compression with lateral expansion: deviatoric
    e[:, 0] += 1.5 * scale
    # curvature [1/mm] of the order of strain / l (l = 1 mm)
    return e


def stress_scale(s):
    return np.maximum(np.abs(s[:, :2]).max(axis=1), 1.0)


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_yield_function_zero_after_return(name):
    p = PARAMS[name]
    s, _, h, st = update(p, plastic_strains(1, 40))
    plastic = st == 1
    assert plastic.sum() >= 15
    for q in np.flatnonzero(plastic):
        f = yield_function(s[q], h[q, 9], p, h[q, 10])
        assert abs(f) <= 1e-8 * stress_scale(s[q : q + 1])[0], (name, q, f)
    assert np.all(np.isfinite(s)) and np.all(st >= 0)


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_plastic_flow_along_potential_gradient(name):
    """de_p = dlam dG/dT at the returned stress (backward Euler); dlam = dxi."""
    p = PARAMS[name]
    s, _, h, st = update(p, plastic_strains(2, 30))
    for q in np.flatnonzero(st == 1):
        ng, n33 = plastic_potential_gradient(s[q], h[q, 9], p, h[q, 10])
        # history order: eps11, eps22, eps12, eps21, eps33, kappa1, kappa2
        dep = h[q, [0, 1, 2, 3, 4, 5, 6]]
        grad = np.array([ng[0], ng[1], ng[2], ng[3], n33, ng[4], ng[5]])
        dlam = h[q, 10]
        assert dlam > 0
        np.testing.assert_allclose(dep, dlam * grad, rtol=1e-7,
                                   atol=1e-9 * np.abs(dep).max())


def fd_tangent(params, e, hist=None, h=1e-7):
    n = len(e)
    C = np.zeros((n, 6, 6))
    for j in range(6):
        ep, em = e.copy(), e.copy()
        ep[:, j] += h
        em[:, j] -= h
        C[:, :, j] = (update(params, ep, hist)[0] - update(params, em, hist)[0]) / (2 * h)
    return C


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_consistent_tangent_equals_finite_differences(name):
    p = PARAMS[name]
    e = plastic_strains(3, 12)
    s, C, h, st = update(p, e)
    Cfd = fd_tangent(p, e)
    # central differences: truncation ~ h^2 |s'''| and round-off ~ eps |s| / h, both far
    # below 1e-6 of |C| for h = 1e-7 and strains ~ 1e-2
    for q in np.flatnonzero(st == 1):
        err = np.abs(C[q] - Cfd[q]).max() / np.abs(C[q]).max()
        assert err < 1e-6, (name, q, err)
    assert (st == 1).sum() >= 6
    # non-symmetric for non-associated flow
    q = np.flatnonzero(st == 1)[0]
    assert np.abs(C[q] - C[q].T).max() > 1e-3 * np.abs(C[q]).max()


def test_couple_stress_part_of_tangent_plastic():
    """With c_m > 0 the curvature columns couple into the force stresses and vice versa."""
    p = PARAMS["couple_softening"]
    e = plastic_strains(4, 8)
    e[:, 4:] = 0.02
    s, C, h, st = update(p, e)
    assert np.all(st == 1)
    assert np.all(np.abs(h[:, 5:7]) > 0)  # plastic curvature
    Cfd = fd_tangent(p, e)
    Ce = elastic_tangent(p)
    for q in range(len(e)):
        assert np.abs(C[q, :4, 4:]).max() > 1e-3 * Ce[4, 4]
        err = np.abs(C[q] - Cfd[q]).max() / np.abs(C[q]).max()
        assert err < 1e-6, err


def test_elastic_tangent_and_state():
    p = EhlersParams(mu_c=150.0, l=0.7)
    e = np.array([[1e-4, -2e-4, 3e-5, -4e-5, 1e-4, -2e-4]])
    s, C, h, st = update(p, e)
    assert st[0] == 0
    Ce = elastic_tangent(p)
    np.testing.assert_allclose(C[0], Ce, rtol=0, atol=1e-12 * Ce.max())
    np.testing.assert_allclose(C[0], fd_tangent(p, e)[0], rtol=0, atol=1e-6 * Ce.max())
    s0 = np.array([-p.p0, -p.p0, 0, 0, 0, 0])
    np.testing.assert_allclose(s[0], s0 + Ce @ e[0], rtol=1e-14, atol=1e-12)
    # sigma33 = -p0 + lam (e11 + e22)
    assert h[0, 9] == pytest.approx(-p.p0 + p.lam * (e[0, 0] + e[0, 1]), rel=1e-14)
    # closed forms of the entries
    assert Ce[2, 2] == pytest.approx(p.mu + p.mu_c) and Ce[2, 3] == pytest.approx(p.mu - p.mu_c)
    assert Ce[4, 4] == pytest.approx(4 * p.mu * p.l**2)


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_elastic_unloading_is_exact(name):
    p = PARAMS[name]
    e1 = plastic_strains(5, 20)
    s1, _, h1, st1 = update(p, e1)
    keep = st1 == 1
    assert keep.sum() >= 8
    e1, s1, h1 = e1[keep], s1[keep], h1[keep]
    de = -0.02 * e1  # reverse 2 % of the (proportional) loading path
    s2, C2, h2, st2 = update(p, e1 + de, h1)
    assert np.all(st2 == 0)
    Ce = elastic_tangent(p)
    np.testing.assert_allclose(s2, s1 + de @ Ce.T, rtol=0, atol=1e-10 * np.abs(s1).max())
    # plastic strains, xi, equivalent plastic strain and work unchanged
    idx = [0, 1, 2, 3, 4, 5, 6, 7, 8, 10]
    np.testing.assert_array_equal(h2[:, idx], h1[:, idx])
    for q in range(len(e1)):
        np.testing.assert_allclose(C2[q], Ce, atol=1e-12 * Ce.max())


def test_tension_apex_cohesionless_is_stress_free():
    """kappa = 0: a tensile trial returns to the apex I = 0 (tension cut-off), skew elastic."""
    p = EhlersParams(kappa=0.0)
    e = np.array([[0.05, 0.04, 0.002, -0.001, 0.0, 0.0],
                  [0.03, 0.06, -0.004, 0.0, 0.001, 0.0]])
    s, C, h, st = update(p, e)
    assert np.all(st == 2)
    skw = p.mu_c * (e[:, 2] - e[:, 3])
    np.testing.assert_allclose(s[:, 0:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(s[:, 2], skw, rtol=1e-12)
    np.testing.assert_allclose(s[:, 3], -skw, rtol=1e-12)
    np.testing.assert_allclose(h[:, 9], 0.0, atol=1e-12)
    # m elastic when c_m = 0
    np.testing.assert_allclose(s[:, 4:], e[:, 4:] * 4 * p.mu * p.l**2, rtol=1e-12)


def test_apex_with_cohesion_and_cap_params():
    """alpha = 0: a true cone tip at I = kappa/beta (alpha > 0 rounds it off, no apex)."""
    p = EhlersParams(kappa=0.5, c_m=0.3)
    e = np.array([[0.05, 0.05, 0.0, 0.0, 0.01, 0.0]])
    s, C, h, st = update(p, e)
    assert st[0] == 2
    i_apex = s[0, 0] + s[0, 1] + h[0, 9]
    assert i_apex > 0
    assert s[0, 0] == pytest.approx(s[0, 1]) and s[0, 0] == pytest.approx(h[0, 9])
    assert yield_function(s[0], h[0, 9], p, h[0, 10]) == pytest.approx(0.0, abs=1e-10)
    np.testing.assert_allclose(s[0, 4:], 0.0, atol=1e-14)  # c_m > 0: m in F, apex m = 0


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_large_increment_converges(name):
    """A 20 % strain increment in one call (the solver's first Newton guess can be wild)."""
    p = PARAMS[name]
    e = plastic_strains(6, 10, scale=0.08)
    s, C, h, st = update(p, e)
    assert np.all(st >= 0) and (st == 1).sum() >= 5, st
    for q in np.flatnonzero(st == 1):
        f = yield_function(s[q], h[q, 9], p, h[q, 10])
        assert abs(f) <= 1e-8 * stress_scale(s[q : q + 1])[0]
    assert np.all(np.isfinite(C))


def test_failure_reports_status_and_trial_state():
    """With no Newton budget and no substeps the update must fail cleanly: status -1,
    elastic trial stress and tangent, history unchanged, no NaN."""
    p = EhlersParams(max_iter=3, max_substeps=1, gamma=1.5, c_m=0.5, alpha=0.01)
    e = plastic_strains(7, 10, scale=0.1)
    hist = initial_history(len(e))
    hist[:, 10] = 0.0
    s, C, h, st = update(p, e, hist)
    assert np.any(st == -1)
    Ce = elastic_tangent(p)
    for q in np.flatnonzero(st == -1):
        np.testing.assert_allclose(s[q], np.array([-p.p0, -p.p0, 0, 0, 0, 0]) + Ce @ e[q])
        keep = [k for k in range(17) if k != 9]  # [9] = sigma33 of the trial state
        np.testing.assert_array_equal(h[q, keep], hist[q, keep])
        np.testing.assert_array_equal(C[q], Ce)
    assert np.all(np.isfinite(s)) and np.all(np.isfinite(C))


def test_substepping_path_matches_small_steps_for_proportional_loading():
    """Substeps reproduce the path integrated in separate calls (same sub-increments)."""
    base = PARAMS["couple_softening"]
    p = replace(base, max_iter=3, max_substeps=64)  # 3 iterations: big steps must substep
    e_end = plastic_strains(8, 3, scale=0.05)[1:2]
    s1, _, h1, st1 = update(p, e_end)
    assert st1[0] >= 1
    # find the substep count used: rerun the same sub-increments as separate calls
    nsub_ok = None
    for nsub in (1, 2, 4, 8, 16, 32, 64):
        hist = initial_history(1)
        ok = True
        for k in range(1, nsub + 1):
            s, _, hist, st = update(replace(p, max_substeps=1), e_end * k / nsub, hist)
            if st[0] < 0:
                ok = False
                break
        if ok:
            nsub_ok = nsub
            break
    assert nsub_ok is not None and nsub_ok > 1
    np.testing.assert_allclose(s1[0], s[0], rtol=1e-9, atol=1e-9)


def test_tangent_exact_through_substeps():
    """The tangent chained through the substeps equals finite differences of the update."""
    p = replace(PARAMS["couple_softening"], max_iter=3, max_substeps=64)
    e = plastic_strains(9, 8, scale=0.02)
    s, C, h, st = update(p, e)
    assert np.all(h[st == 1, 17] > 3 * p.max_iter)  # these points were substepped
    Cfd = fd_tangent(p, e)
    errs = [np.abs(C[q] - Cfd[q]).max() / np.abs(C[q]).max() for q in np.flatnonzero(st == 1)]
    assert len(errs) >= 3
    assert np.median(errs) < 1e-6, errs


def rotate_generalised(v, ang):
    """In-plane rotation of [a11, a22, a12, a21, b1, b2]: A -> Q A Q^T, b -> Q b."""
    c, s_ = np.cos(ang), np.sin(ang)
    Q = np.array([[c, -s_], [s_, c]])
    out = np.empty_like(v)
    for q in range(len(v)):
        A = np.array([[v[q, 0], v[q, 2]], [v[q, 3], v[q, 1]]])
        Ar = Q @ A @ Q.T
        out[q, :4] = [Ar[0, 0], Ar[1, 1], Ar[0, 1], Ar[1, 0]]
        out[q, 4:] = Q @ v[q, 4:]
    return out


@pytest.mark.parametrize("name", ["default", "couple_softening"])
def test_isotropy_under_in_plane_rotation(name):
    """Rotating the strain (non-symmetric eps and kappa) rotates the stress (T and m) and
    leaves sigma33 and the scalar history unchanged: catches any mix-up of T12/T21."""
    p = PARAMS[name]
    e = plastic_strains(10, 12)
    ang = 0.7
    s, _, h, st = update(p, e)
    sr, _, hr, str_ = update(p, rotate_generalised(e, ang))
    assert np.all(st == str_) and (st == 1).sum() >= 6
    np.testing.assert_allclose(sr, rotate_generalised(s, ang), rtol=0,
                               atol=1e-9 * np.abs(s).max())
    np.testing.assert_allclose(hr[:, [7, 8, 9, 10]], h[:, [7, 8, 9, 10]], rtol=1e-9, atol=1e-12)


def test_sigma33_is_the_plane_strain_elastic_stress():
    """sigma33 = -p0 + lam tr(eps_e) + 2 mu eps33_e with eps33 = 0, eps_e = e - e_p."""
    p = PARAMS["default"]
    e = plastic_strains(11, 10)
    s, _, h, st = update(p, e)
    assert (st == 1).sum() >= 5
    ee11, ee22, ee33 = e[:, 0] - h[:, 0], e[:, 1] - h[:, 1], -h[:, 4]
    s33 = -p.p0 + p.lam * (ee11 + ee22 + ee33) + 2 * p.mu * ee33
    np.testing.assert_allclose(h[:, 9], s33, rtol=1e-12, atol=1e-10)
    s11 = -p.p0 + p.lam * (ee11 + ee22 + ee33) + 2 * p.mu * ee11
    np.testing.assert_allclose(s[:, 0], s11, rtol=1e-12, atol=1e-10)
    assert np.any(np.abs(h[:, 4]) > 1e-4)  # the out-of-plane plastic strain is active


def test_backward_euler_path_converges_first_order():
    """Integrating a biaxial path with n steps: the stress at the end converges to the
    fine-step limit at rate ~1 (backward Euler), with hardening and softening active."""
    from micropolar_fem.calibration import element_test

    p = PARAMS["default"]
    ref = element_test(p, "biaxial", axial_strain_max=0.06, n_steps=3200)["axial_stress"][-1]
    errs = []
    for n in (25, 50, 100, 200):
        errs.append(abs(element_test(p, "biaxial", 0.06, n)["axial_stress"][-1] - ref))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rates > 0.8) and np.all(rates < 1.3), (errs, rates)


def test_non_finite_strain_never_gives_nan():
    """A NaN/inf strain (a diverged global iterate) gives status -1 and the stress of the
    last converged state, finite everywhere."""
    p = PARAMS["default"]
    e1 = plastic_strains(12, 3)
    s1, _, h1, st1 = update(p, e1)
    e2 = e1.copy()
    e2[0, 1] = np.nan
    e2[1, 0] = np.inf
    s2, C2, h2, st2 = update(p, e2, h1)
    assert list(st2[:2]) == [-1, -1]
    assert np.all(np.isfinite(s2)) and np.all(np.isfinite(C2)) and np.all(np.isfinite(h2))
    np.testing.assert_allclose(s2[:2], s1[:2], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(h2[:2, :9], h1[:2, :9])


def test_cohesionless_unconfined_start_on_the_apex():
    """kappa = p0 = 0: the initial state is the apex; compression then shear is plastic."""
    p = replace(PARAMS["default"], kappa=0.0, p0=0.0)
    p.validate()
    e = np.array([[0.0, -1e-3, 0.0, 0.0, 0.0, 0.0], [2e-3, -1e-3, 0.0, 0.0, 0.0, 0.0]])
    s, C, h, st = update(p, e)
    assert np.all(st >= 0) and np.all(np.isfinite(s))
    for q in np.flatnonzero(st == 1):
        assert abs(yield_function(s[q], h[q, 9], p, h[q, 10])) < 1e-9 * np.abs(s[q]).max()


def test_point_loop_is_allocation_free():
    """NRT allocations per call do not grow with the number of points (work arrays are
    allocated once per call), for a mix of elastic, plastic, apex and substepped points."""
    from numba.core.runtime import _nrt_python, rtsys

    _nrt_python.memsys_enable_stats()
    p = PARAMS["couple_softening"]
    counts = []
    for n in (10, 400):
        e = plastic_strains(13, n)
        e[::7] *= 4.0
        e[::5, 0] += 0.05  # tension: apex
        args = (e, initial_history(n), p.pack(), np.zeros((n, 6)), np.zeros((n, 6, 6)),
                np.zeros((n, HISTORY_SIZE)), np.zeros(n, np.int32))
        constitutive_update(*args)
        before = rtsys.get_allocation_stats().alloc
        constitutive_update(*args)
        counts.append(rtsys.get_allocation_stats().alloc - before)
        assert set(np.unique(args[-1])) >= {1, 2}
    assert counts[0] == counts[1], counts


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_local_newton_converges_in_few_iterations(name):
    """A correct local Jacobian gives quadratic convergence: 1-5 % strain increments from the
    initial state need at most 8 iterations at tol = 1e-10 (a wrong Jacobian term, masked by
    the line search, shows up as slow linear convergence here)."""
    p = PARAMS[name]
    s, _, h, st = update(p, plastic_strains(14, 40))
    its = h[st == 1, 17]
    assert len(its) >= 15
    assert its.max() <= 8 and its.mean() <= 6, (its.max(), its.mean())


@pytest.mark.parametrize("name", ["default", "couple_softening"])
def test_apex_tangent_with_hardening_equals_finite_differences(name):
    """At the apex sigma = I_a(beta(xi))/3 (1,1,1): the tangent carries d beta/d e through the
    hardening increment; its (small) normal block must match finite differences."""
    p = replace(PARAMS[name], kappa=0.5)
    e = np.array([[0.05, 0.04, 0.002, -0.001, 0.001, 0.0],
                  [0.03, 0.06, -0.004, 0.0, 0.001, 0.002]])
    hist = initial_history(2)
    hist[:, 10] = 0.003  # on the hardening branch: beta'(xi) != 0
    s, C, h, st = update(p, e, hist)
    assert np.all(st == 2)
    Cfd = fd_tangent(p, e, hist)
    for q in range(2):
        blk = np.abs(Cfd[q, :2, :4]).max()
        assert blk > 1e-3  # the apex moves with the strain through beta(xi)
        assert np.abs(C[q, :2, :4] - Cfd[q, :2, :4]).max() < 1e-6 * blk
        assert np.abs(C[q] - Cfd[q]).max() < 1e-8 * np.abs(Cfd[q]).max()


def test_couple_stress_yield_limit_closed_form():
    """Pure curvature with c_m > 0 and isochoric flow (psi2 = 0): the force stress stays
    isotropic (-p0), theta = 0, and F = sqrt(c_m) |m| / l + beta I - kappa gives the limit
    couple stress |m| = l (kappa + 3 beta p0) / sqrt(c_m); before it, m = B kappa."""
    p = replace(default_sand(), c_m=0.5, l=0.8, psi2=0.0, beta0=0.2154, beta_res=0.2154,
                xi_h=0.0, xi_s=0.0)
    B = 4 * p.mu * p.l**2
    m_lim = p.l * (p.kappa + 3 * p.beta * p.p0) / math.sqrt(p.c_m)
    hist = initial_history(1)
    for k in np.linspace(0.0, 3.0 * m_lim / B, 31)[1:]:
        e = np.array([[0.0, 0.0, 0.0, 0.0, 0.6 * k, -0.8 * k]])
        s, C, hist, st = update(p, e, hist)
        mag = np.hypot(s[0, 4], s[0, 5])
        if k * B <= m_lim * (1 + 1e-9):  # inside or on F = 0
            assert st[0] == 0 and mag == pytest.approx(B * k, rel=1e-12)
        else:
            assert st[0] == 1 and mag == pytest.approx(m_lim, rel=1e-9)
        np.testing.assert_allclose(s[0, :4], [-p.p0, -p.p0, 0, 0], atol=1e-9)
        assert s[0, 4] / s[0, 5] == pytest.approx(-0.75, rel=1e-9)  # flow along m
    # the tangent in the direction of m vanishes at the limit (perfect plasticity)
    d = np.array([0.6, -0.8])
    assert abs(d @ C[0, 4:, 4:] @ d) < 1e-8 * B
