"""Plastic dissipation D = int sig : de_p (history slot H_WP, written to fem.h5 as
`dissipation`): closed forms at a material point, the exact energy identity of the backward
Euler path, and the energy balance of a small biaxial run.

Energy (tension positive, initial stress s0 = -p0 on the three normal components):
psi = s0 : eps_e + 1/2 eps_e : C : eps_e, so d psi = sig : d eps_e and, for any strain path,
work in = psi + D. Backward Euler with the stress sig_n+1 of each step satisfies exactly

    sum sig_n+1 : de = psi_N - psi_0 + D_N + E_N,   E_N = sum 1/2 dsig : C^-1 : dsig >= 0,

(psi is quadratic: psi_n+1 - psi_n = 1/2 (sig_n + sig_n+1) : de_e); E_N is the algorithm's
elastic-energy error, first order in the step, and the trapezoidal work differs from
psi + D by -1/2 sum dsig : de_p, also first order.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from micropolar_fem.ehlers import EhlersParams
from micropolar_fem.return_map import H_S33, H_WP, HISTORY_SIZE, constitutive_update

# perfectly plastic (beta constant), isochoric flow (psi2 = 0): once yielded the stress stays
# on the surface and the whole work beyond the elastic limit is dissipated
PERFECT = EhlersParams(xi_h=0.0, xi_s=0.0, psi2=0.0, eta=0.0, kappa=0.5)


def drive(params: EhlersParams, path: np.ndarray, dtau: float = 0.0):
    """The kernel along a path of generalised strains (steps, 6) from the initial state:
    stress, sigma33 and dissipation after every step (step 0: the initial state)."""
    pp = params.pack()
    pp[-1] = dtau
    h = np.zeros((1, HISTORY_SIZE))
    s, C = np.zeros((1, 6)), np.zeros((1, 6, 6))
    h1, st = np.zeros((1, HISTORY_SIZE)), np.zeros(1, np.int32)
    sig, s33, diss = [], [], []
    for e in path:
        constitutive_update(e[None, :], h, pp, s, C, h1, st)
        assert st[0] >= 0
        h[:] = h1
        sig.append(s[0].copy())
        s33.append(h1[0, H_S33])
        diss.append(h1[0, H_WP])
    return np.array(sig), np.array(s33), np.array(diss)


def reduced(sig, s33):
    """[s11, s22, s33, sym s12, m1, m2] and the skew stress (T12 - T21)/2 (elastic)."""
    r = np.column_stack([sig[:, 0], sig[:, 1], s33, 0.5 * (sig[:, 2] + sig[:, 3]),
                         sig[:, 4], sig[:, 5]])
    return r, 0.5 * (sig[:, 2] - sig[:, 3])


def elastic_strain(p: EhlersParams, sig, s33):
    """Reduced elastic strain [e11, e22, e33, e12 + e21, k1, k2] = D^-1 (sig_r - s0) and the
    skew strain e12 - e21 = skw / mu_c (contract: T = lam tr eps I + 2 mu sym + 2 mu_c skw)."""
    r, skw = reduced(sig, s33)
    r[:, :3] += p.p0
    tr = r[:, :3].sum(axis=1)
    ee = np.empty_like(r)
    ee[:, :3] = (r[:, :3] - (p.lam / (3 * p.lam + 2 * p.mu)) * tr[:, None]) / (2 * p.mu)
    ee[:, 3] = r[:, 3] / p.mu
    ee[:, 4:] = r[:, 4:] / p.couple_modulus
    return ee, skw / p.mu_c


def elastic_energy(p: EhlersParams, sig, s33):
    """psi per unit volume at each state (N/mm^2 = mJ/mm^3)."""
    ee, g = elastic_strain(p, sig, s33)
    r, skw = reduced(sig, s33)
    s0 = np.array([-p.p0, -p.p0, -p.p0, 0.0, 0.0, 0.0])
    return ee @ s0 + 0.5 * np.sum((r - s0) * ee, axis=1) + 0.5 * skw * g


def test_shear_closed_form_perfect_plasticity():
    """Symmetric shear gamma = e12 + e21 at the isotropic state -p0: elastic up to
    s12 = mu gamma = tau_y = 3 beta p0 + kappa (F = |s12| + beta I - kappa with theta = 0),
    then D = tau_y (gamma - gamma_y) exactly, the work beyond the elastic energy."""
    p = PERFECT
    tau_y = 3 * p.beta * p.p0 + p.kappa
    gam_y = tau_y / p.mu
    gam = np.linspace(0.0, 6 * gam_y, 61)
    path = np.zeros((len(gam), 6))
    path[:, 2] = path[:, 3] = gam / 2
    sig, s33, D = drive(p, path)
    assert np.allclose(sig[:, 2], np.minimum(p.mu * gam, tau_y), rtol=1e-9, atol=1e-9)
    assert np.allclose(D, tau_y * np.maximum(gam - gam_y, 0.0), rtol=1e-8, atol=1e-12)
    # the exact work in, int tau dgamma, less the stored tau^2 / (2 mu), is D
    work = np.where(gam > gam_y, tau_y**2 / (2 * p.mu) + tau_y * (gam - gam_y),
                    p.mu * gam**2 / 2)
    psi = elastic_energy(p, sig, s33) - elastic_energy(p, sig[:1], s33[:1])
    assert np.allclose(work - psi, D, rtol=1e-8, atol=1e-12)


def test_couple_closed_form_plastic_curvature():
    """Curvature kappa1 at the isotropic state, couple stress in F (c_m > 0): m1 = B kappa1
    up to m_y = l (3 beta p0 + kappa) / sqrt(c_m), then D = m_y (kappa1 - kappa_y): the
    dissipation on the plastic curvature, which the shear part cannot supply."""
    p = replace(PERFECT, c_m=0.5, l=0.5)
    m_y = p.l * (3 * p.beta * p.p0 + p.kappa) / math.sqrt(p.c_m)
    k_y = m_y / p.couple_modulus
    k = np.linspace(0.0, 5 * k_y, 51)
    path = np.zeros((len(k), 6))
    path[:, 4] = k
    sig, _, D = drive(p, path)
    assert np.allclose(sig[:, 4], np.minimum(p.couple_modulus * k, m_y), rtol=1e-9, atol=1e-9)
    assert np.allclose(D, m_y * np.maximum(k - k_y, 0.0), rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("dtau", [0.0, 1e-3])  # rate-independent and Perzyna viscous
def test_backward_euler_energy_identity_on_a_mixed_path(dtau):
    """Compression, shear, rotation and curvature with hardening then softening and couple
    stress in F: work (sig_n+1 : de) = delta psi + D + E to round-off, at every step; the
    trapezoidal work approaches psi + D at first order in the step."""
    p = replace(EhlersParams(), c_m=0.3, l=0.8, eta=0.05 if dtau else 0.0)

    def path(n):
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        e_end = np.array([0.04, -0.05, 0.01, 0.002, 0.006, -0.004])
        return t * e_end + 0.004 * np.sin(3 * np.pi * t) * np.array([0, 1, 0, 1, 1, 0])

    gaps = []
    for n in (100, 200, 400):
        e = path(n)
        sig, s33, D = drive(p, e, dtau * 100 / n)
        psi = elastic_energy(p, sig, s33)
        de = np.diff(e, axis=0)
        work_be = np.concatenate([[0.0], np.cumsum(np.sum(sig[1:] * de, axis=1))])
        ds_r = np.diff(reduced(sig, s33)[0], axis=0)
        dskw = np.diff(reduced(sig, s33)[1])
        ee, g = elastic_strain(p, sig, s33)
        dee, dg = np.diff(ee, axis=0), np.diff(g)
        E = np.concatenate([[0.0], np.cumsum(0.5 * (np.sum(ds_r * dee, axis=1) + dskw * dg))])
        assert D[-1] > 0.3 * work_be[-1]  # markedly plastic
        assert np.all(np.diff(D) >= -1e-14) and np.all(E >= -1e-14)
        scale = np.abs(work_be).max()
        assert np.allclose(work_be, psi - psi[0] + D + E, rtol=0, atol=1e-11 * scale)
        work_tr = np.concatenate([[0.0], np.cumsum(
            np.sum(0.5 * (sig[1:] + sig[:-1]) * de, axis=1))])
        gaps.append(abs(work_tr[-1] - (psi[-1] - psi[0] + D[-1])) / work_be[-1])
    rates = np.log2(np.array(gaps[:-1]) / np.array(gaps[1:]))
    assert gaps[0] < 0.02 and np.all(rates > 0.8), (gaps, rates)


def biaxial_energies(n_steps: int, out=None, probes=None):
    """A small elasto-plastic biaxial run (couple stress in F): per converged step the
    external work (backward and trapezoidal sums of platen reaction x displacement plus the
    lateral pressure on the side displacement), psi, D and E integrated over the specimen
    (per unit thickness, N mm / mm)."""
    import ufl
    from dolfinx import fem

    from micropolar_fem.config import build_config, ehlers_params
    from micropolar_fem.run import run

    user = {"geometry": {"h": 4.0}, "material": {"c_m": 0.2},
            "loading": {"axial_strain": 0.03, "n_steps": n_steps},
            "output": {"grid_spacing": 2.0, "fields": False, "checkpoint_every": 0}}
    if probes:
        user["probes"] = probes
    cfg = build_config(user)
    p = ehlers_params(cfg)
    rows, qp = [], []

    def on_step(step, row, setup):
        s = setup.solver
        rows.append((row["axial_strain"], row["axial_stress"], row["lateral_strain"]))
        qp.append((s.stress().copy(), s.hist_new[:, H_S33].copy(), s.hist_new[:, H_WP].copy()))
        if step == 0:
            v = ufl.TestFunction(s.Qs)[0]  # quadrature weights x |det J| per point
            w = fem.assemble_vector(fem.form(v * s.dx)).array.reshape(-1, 6)[:, 0]
            qp.insert(0, w.copy())

    res = run(cfg, out, verbose=False, on_step=on_step)
    assert res.completed
    W, H = cfg["geometry"]["width"], cfg["geometry"]["height"]
    wq = qp.pop(0)
    ea, sa, lat = (np.array(c) for c in zip(*rows, strict=True))
    lateral = -p.p0 * W * H * np.diff(lat)  # the side pressure's work, exact
    work_be = np.concatenate([[0.0], np.cumsum(sa[1:] * W * H * np.diff(ea) + lateral)])
    work_tr = np.concatenate([[0.0], np.cumsum(0.5 * (sa[1:] + sa[:-1]) * W * H * np.diff(ea)
                                               + lateral)])
    psi = np.array([wq @ elastic_energy(p, s, s33) for s, s33, _ in qp])
    D = np.array([wq @ d for _, _, d in qp])
    E = [0.0]
    for (s0, t0, _), (s1, t1, _) in zip(qp[:-1], qp[1:], strict=True):
        (r0, k0), (r1, k1) = reduced(s0, t0), reduced(s1, t1)
        (e0, g0), (e1, g1) = elastic_strain(p, s0, t0), elastic_strain(p, s1, t1)
        dens = 0.5 * (np.sum((r1 - r0) * (e1 - e0), axis=1) + (k1 - k0) * (g1 - g0))
        E.append(E[-1] + wq @ dens)
    return work_be, work_tr, psi - psi[0], D, np.array(E)


def test_biaxial_energy_balance(tmp_path):
    """External work = elastic energy + dissipation: exactly for the backward sums with E
    (to the Newton tolerance); E, the time-discretisation error, halves with the step, and
    the trapezoidal work lies within it. fem.h5 holds the dissipation on the grid and at a
    probe: zero at the start, never negative, never decreasing."""
    import h5py

    n_steps = 6
    wb, wt, psi, D, E = biaxial_energies(n_steps, tmp_path, {"centre": {"point": [20.0, 40.0]}})
    assert D[-1] > 0.1 * wb[-1]  # the run went well past first yield
    assert np.allclose(wb, psi + D + E, rtol=0, atol=1e-7 * wb[-1])
    assert abs(wt[-1] - psi[-1] - D[-1]) < min(E[-1], 0.01 * wb[-1])
    wb2, wt2, psi2, D2, E2 = biaxial_energies(2 * n_steps)
    assert np.isclose(wb2[-1], psi2[-1] + D2[-1] + E2[-1], rtol=1e-7)
    assert abs(wt2[-1] - psi2[-1] - D2[-1]) < min(E2[-1], 0.01 * wb2[-1])
    assert 1.7 < E[-1] / E2[-1] < 2.3  # first order in the step
    with h5py.File(tmp_path / "fem.h5") as f:
        steps = sorted(f["steps"])
        assert len(steps) == n_steps + 1
        grid = np.array([f["steps"][k]["dissipation"][:] for k in steps])
        probe = f["probes/centre/dissipation"][:, 0]
    assert np.all(grid[0] == 0) and grid[-1].max() > 0
    from comparison.fields import read_fem  # the reader of format 1 takes 1.1 unchanged

    state = read_fem(tmp_path)
    assert np.array_equal(state.fields["dissipation"], grid[-1])
    assert np.all(np.diff(grid, axis=0) >= -1e-12 * grid.max())
    assert probe[0] == 0 and np.all(np.diff(probe) >= -1e-12 * grid.max())
