"""Perzyna viscoplastic regularisation of the Ehlers return mapping: the overstress law, the
consistent tangent, substeps, and the rate-independent limit eta -> 0."""

from dataclasses import replace

import numpy as np

from micropolar_fem.ehlers import P_DTAU, EhlersParams, yield_function
from micropolar_fem.return_map import HISTORY_SIZE, constitutive_update, initial_history

P = EhlersParams(beta0=0.16, beta_res=0.14, xi_h=0.002, xi_s=0.05)  # softening set


def update(params, e, dtau, hist=None):
    e = np.atleast_2d(np.asarray(e, float))
    n = len(e)
    pp = params.pack()
    pp[P_DTAU] = dtau
    s, C = np.zeros((n, 6)), np.zeros((n, 6, 6))
    h1, st = np.zeros((n, HISTORY_SIZE)), np.zeros(n, np.int32)
    constitutive_update(e, initial_history(n) if hist is None else hist, pp, s, C, h1, st)
    return s, C, h1, st


def strains(seed, n, scale=0.01):
    rng = np.random.default_rng(seed)
    e = rng.normal(size=(n, 6)) * scale
    e[:, 1] -= 3.0 * scale
    e[:, 0] += 1.5 * scale
    return e


def test_overstress_is_eta_times_multiplier_rate():
    """Backward Euler of dlam/dtau = F/eta: F at the returned stress = eta dxi / dtau."""
    p, dtau = replace(P, eta=0.5), 0.01
    s, _, h, st = update(p, strains(1, 30), dtau)
    plastic = np.flatnonzero(st == 1)
    assert len(plastic) >= 10
    for q in plastic:
        f = yield_function(s[q], h[q, 9], p, h[q, 10])
        over = p.eta * h[q, 10] / dtau
        assert over > 1e-3  # a real overstress, not F = 0
        assert abs(f - over) <= 1e-8 * max(abs(s[q]).max(), 1.0), (q, f, over)


def test_viscous_tangent_equals_finite_differences():
    p, dtau, d = replace(P, eta=0.5), 0.01, 1e-7
    e = strains(3, 12)
    s, C, _, st = update(p, e, dtau)
    for q in np.flatnonzero(st == 1):
        Cfd = np.zeros((6, 6))
        for j in range(6):
            ep, em = e[q].copy(), e[q].copy()
            ep[j] += d
            em[j] -= d
            Cfd[:, j] = (update(p, ep, dtau)[0][0] - update(p, em, dtau)[0][0]) / (2 * d)
        # central differences: truncation ~ d^2, round-off ~ 1e-16 |s| / d, both << 1e-6 |C|
        assert np.abs(C[q] - Cfd).max() < 1e-6 * np.abs(C[q]).max()
    assert (st == 1).sum() >= 6


def test_substeps_take_their_share_of_the_time_step():
    """A substepped viscous update equals the same sub-increments in separate calls, each
    over dtau / nsub (the overstress uses the substep's time)."""
    p = replace(P, eta=0.5, max_iter=3, max_substeps=64)
    dtau = 0.02
    e_end = strains(8, 3, scale=0.05)[1:2]
    s1, _, _, st1 = update(p, e_end, dtau)
    assert st1[0] >= 1
    for nsub in (1, 2, 4, 8, 16, 32, 64):
        hist, ok = initial_history(1), True
        for k in range(1, nsub + 1):
            s, _, hist, st = update(replace(p, max_substeps=1), e_end * k / nsub, dtau / nsub,
                                    hist)
            if st[0] < 0:
                ok = False
                break
        if ok:
            break
    assert ok and nsub > 1
    np.testing.assert_allclose(s1[0], s[0], rtol=1e-9, atol=1e-9)


def test_rate_independent_limit_is_first_order_in_eta():
    """|s(eta) - s(0)| = O(eta): halving eta halves the difference; dtau = 0 (no step set)
    is the rate-independent kernel."""
    e = strains(5, 20)
    s0, _, _, st0 = update(P, e, 0.01)
    np.testing.assert_array_equal(update(replace(P, eta=0.5), e, 0.0)[0], s0)
    plastic = st0 == 1
    diffs = [np.abs(update(replace(P, eta=eta), e, 0.01)[0] - s0)[plastic].max()
             for eta in (0.04, 0.02, 0.01)]
    assert diffs[0] > 0
    ratios = np.array(diffs[1:]) / np.array(diffs[:-1])
    assert np.all(np.abs(ratios - 0.5) < 0.05), ratios
