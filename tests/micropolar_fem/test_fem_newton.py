"""Global Newton with the consistent tangent converges quadratically in a plastic step
(biaxial specimen, hardening branch, most quadrature points plastic)."""

import numpy as np

from micropolar_fem.config import build_config
from micropolar_fem.problems import biaxial_setup


def _specimen_at_rest():
    """The coarse biaxial specimen in its converged initial state: (setup, solver, axial
    strain of the full load)."""
    cfg = build_config({"geometry": {"h": 4.0}, "trigger": {"size": 0.0}})
    st = biaxial_setup(cfg)
    st.set_load(0.0)
    assert st.solver.newton().converged
    st.solver.commit()
    return st, st.solver, cfg["loading"]["axial_strain"]


def test_newton_quadratic_in_plastic_step():
    st, s, end = _specimen_at_rest()
    st.set_load(0.012 / end)  # elastic: one correction solves it exactly
    r = s.newton()
    assert r.converged and r.iterations == 1 and (s.status == 0).all()
    s.commit()
    for eps in (0.018, 0.022):  # into the plastic hardening branch
        st.set_load(eps / end)
        r = s.newton()
        assert r.converged
        s.commit()
    assert np.mean(s.status > 0) > 0.5
    rho = np.array(r.residuals[1:]) / r.residuals[1]  # after the first correction
    assert r.iterations <= 6, r.residuals
    assert rho[-1] < 1e-8
    # quadratic: rho_{k+1} <= C rho_k^2 once in the convergence basin (rho_k < 0.1), for
    # iterates above the round-off floor of the residual (~1e-11 relative to the first)
    k = np.flatnonzero((rho[:-1] < 0.1) & (rho[1:] > 1e-10))
    assert len(k) >= 1, rho
    assert np.all(rho[k + 1] <= 1.0 * rho[k] ** 2), rho
    order = np.log(rho[2] / rho[1]) / np.log(rho[1] / rho[0])
    assert order > 1.7, (rho, order)


def test_restore_after_a_rejected_step_restores_the_stress():
    """A rejected Newton attempt leaves no trace: after `restore` the stress, tangent and
    yield status are those of the last converged state (what a failure snapshot writes)."""
    st, s, end = _specimen_at_rest()
    st.set_load(0.012 / end)
    s.newton()
    s.commit()
    stress, status = s.q_s.x.array.copy(), s.status.copy()
    st.set_load(0.05 / end)  # far into the plastic range: one iteration cannot converge
    assert not s.newton(max_it=1).converged
    assert not np.allclose(s.q_s.x.array, stress)
    s.restore()
    assert np.allclose(s.q_s.x.array, stress, rtol=1e-12, atol=1e-12 * np.abs(stress).max())
    assert np.array_equal(s.status, status)


def test_predictor_starts_an_elastic_step_at_its_solution():
    """In the elastic range w is linear in the load: the last step's increment, scaled to
    the next (larger) step, is that step's solution to round-off, and Newton accepts it
    after one correction that changes nothing."""
    st, s, end = _specimen_at_rest()
    loads = [0.004 / end, 0.010 / end]       # elastic, the second increment 1.5 times larger
    st.set_load(loads[0])
    assert s.newton().converged
    s.commit(loads[0])
    w0 = s.w.x.array.copy()
    st.set_load(loads[1])
    s.predict(loads[1] - loads[0])
    w_pred = s.w.x.array.copy()
    r = s.newton()
    assert r.converged and r.iterations == 1 and (s.status == 0).all()
    step = np.linalg.norm(s.w.x.array - w0)
    assert np.linalg.norm(w_pred - s.w.x.array) < 1e-9 * step
    assert np.linalg.norm(w_pred - w0) > 0.99 * step     # it did move: not the old state
