"""Implicit return mapping of the micropolar Ehlers model at quadrature points.

Kernel of the constitutive-kernel contract (docs/file-formats.md 'Constitutive kernel'):

    constitutive_update(e, hist_old, params, s_out, C_out, hist_new, status_out)

e = [eps11, eps22, eps12, eps21, kappa1, kappa2], s = [T11, T22, T12, T21, m1, m2],
eps33 = 0 (plane strain), sigma33 tracked. Plasticity acts on the reduced stress
sig_r = [s11, s22, s33, sym s12, m1, m2] (ehlers.py); skw(T) = mu_c skw(eps) stays elastic.

Backward Euler (closest-point form, Simo & Hughes 1998 §3.6 for a non-associated potential):

    r_s = sig - sig_trial + dlam D n(sig, xi) = 0,   r_F = F(sig, xi) = 0,   xi = xi_n + dlam

(with the Perzyna viscosity eta > 0 and the step's pseudo-time dtau set by the solver,
r_F = F - (eta/dtau) dlam: the overstress law dlam/dtau = <F>/eta, docs/ehlers_model.md §4b)
solved by a local Newton on (sig, dlam) with a backtracking line search on |r|^2; if it
fails, the strain increment e - e_n is subdivided (2, 4, ... up to max_substeps pieces).
Apex rule: when the smooth return fails or reverses the deviator, and the trial lies beyond
the apex of F on the hydrostatic axis (I_trial >= I_apex on the tension side, <= on a cap),
the stress returns to the apex (deviator and, with c_m > 0, couple stress zero); for a
cohesionless sand (kappa = 0) this is the tension cut-off sig = 0.
Consistent tangent: d sig / d sig_trial = [J^-1]_(sig,sig) with J the local Jacobian at the
converged point, so C_r = [J^-1]_(sig,sig) D, mapped to the generalised 6x6 components and the
elastic skew part added (docs/ehlers_model.md, 'Tangent').

History slots (HISTORY_SIZE = 18):
  [0:7] plastic strain eps11, eps22, eps12, eps21, eps33, kappa1, kappa2
  [7] accumulated equivalent plastic strain sqrt(2/3 dev de_p : dev de_p) summed
  [8] plastic work (sig : de_p summed, N/mm^2)
  [9] sigma33 (total)
  [10] xi, the accumulated plastic multiplier driving beta(xi)
  [11:17] total generalised strain of the last call (start of the substepping path)
  [17] local Newton iterations used in this update (diagnostic)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .ehlers import (
    P_CM,
    P_DTAU,
    P_ETA,
    P_L,
    P_LAM,
    P_MAXIT,
    P_MAXSUB,
    P_MU,
    P_MUC,
    P_P0,
    P_PSI2,
    P_TOL,
    P_XIH,
    P_XIS,
    EhlersParams,
    beta_of_xi,
    invariants,
    potential_gradient,
    yield_gradient,
    yield_value,
)

HISTORY_SIZE = 18
H_EP, H_EQ, H_WP, H_S33, H_XI, H_EN, H_IT = 0, 7, 8, 9, 10, 11, 17

STATUS_ELASTIC, STATUS_PLASTIC, STATUS_APEX, STATUS_FAILED = 0, 1, 2, -1


def initial_history(n: int) -> np.ndarray:
    """History of the undeformed initial state s0 = -p0 (all zeros)."""
    return np.zeros((n, HISTORY_SIZE))


def pack(params) -> np.ndarray:
    return params.pack() if isinstance(params, EhlersParams) else np.asarray(params, np.float64)


# -- elasticity in the reduced space ------------------------------------------------------------
@njit(cache=True)
def _reduced_stiffness(pp, D):
    """D of sig_r = s0 + D e_r, e_r = [e11, e22, e33, e12 + e21, k1, k2]."""
    lam, mu = pp[P_LAM], pp[P_MU]
    for a in range(6):
        for b in range(6):
            D[a, b] = 0.0
    for a in range(3):
        for b in range(3):
            D[a, b] = lam
        D[a, a] = lam + 2.0 * mu
    D[3, 3] = mu
    B = 4.0 * mu * pp[P_L] ** 2
    D[4, 4] = B
    D[5, 5] = B


@njit(cache=True)
def _reduced_strain_from_stress(pp, dsig, de):
    """de = D^-1 dsig (isotropic compliance); the curvature slots are 0 when B = 0."""
    lam, mu = pp[P_LAM], pp[P_MU]
    tr = dsig[0] + dsig[1] + dsig[2]
    c = lam / (3.0 * lam + 2.0 * mu)
    for a in range(3):
        de[a] = (dsig[a] - c * tr) / (2.0 * mu)
    de[3] = dsig[3] / mu
    B = 4.0 * mu * pp[P_L] ** 2
    if B > 0.0:
        de[4] = dsig[4] / B
        de[5] = dsig[5] / B
    else:
        de[4] = 0.0
        de[5] = 0.0


@njit(cache=True)
def _fill_elastic_tangent(pp, C):
    lam, mu, mu_c = pp[P_LAM], pp[P_MU], pp[P_MUC]
    for i in range(6):
        for j in range(6):
            C[i, j] = 0.0
    C[0, 0] = lam + 2.0 * mu
    C[1, 1] = lam + 2.0 * mu
    C[0, 1] = lam
    C[1, 0] = lam
    C[2, 2] = mu + mu_c  # T12 = (mu + mu_c) eps12 + (mu - mu_c) eps21
    C[3, 3] = mu + mu_c
    C[2, 3] = mu - mu_c
    C[3, 2] = mu - mu_c
    B = 4.0 * mu * pp[P_L] ** 2
    C[4, 4] = B
    C[5, 5] = B


def elastic_tangent(params) -> np.ndarray:
    """The (6,6) elastic tangent ds/de of the generalised vectors."""
    C = np.zeros((6, 6))
    _fill_elastic_tangent(pack(params), C)
    return C


# -- small dense linear algebra (allocation-free) -----------------------------------------------
@njit(cache=True)
def _lu_factor(A, piv, n):
    amax = 0.0
    for i in range(n):
        for j in range(n):
            amax = max(amax, abs(A[i, j]))
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        if not big > 1e-14 * amax:
            return False
        piv[k] = p
        if p != k:
            for j in range(n):
                t = A[k, j]
                A[k, j] = A[p, j]
                A[p, j] = t
        for i in range(k + 1, n):
            A[i, k] /= A[k, k]
            f = A[i, k]
            for j in range(k + 1, n):
                A[i, j] -= f * A[k, j]
    return True


@njit(cache=True)
def _lu_solve(A, piv, b, n):
    for k in range(n):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
    for i in range(n):
        for j in range(i):
            b[i] -= A[i, j] * b[j]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            b[i] -= A[i, j] * b[j]
        b[i] /= A[i, i]


# -- the local problem ------------------------------------------------------------------------------
@njit(cache=True)
def _residual(x, sig_tr, xi_n, pp, D, n, dn, g, r, visc):
    """r = [sig - sig_tr + dlam D n ; F - visc dlam]; leaves n, dn = dG, d2G and g = dF at x.

    visc = eta / dtau (Perzyna overstress F = eta dlam/dtau; 0: rate-independent).

    Returns d beta / d xi at xi_n + dlam."""
    dl = x[6]
    beta, dbeta = beta_of_xi(pp, xi_n + dl)
    sig = x[:6]
    potential_gradient(sig, pp, beta, n, dn)
    f = yield_gradient(sig, pp, beta, g)
    for a in range(6):
        if a < 3:
            acc = D[a, 0] * n[0] + D[a, 1] * n[1] + D[a, 2] * n[2]
        else:
            acc = D[a, a] * n[a]
        r[a] = sig[a] - sig_tr[a] + dl * acc
    r[6] = f - visc * dl
    return dbeta


@njit(cache=True)
def _jacobian(x, pp, D, n, dn, g, dbeta, J, visc):
    dl = x[6]
    ps2 = pp[P_PSI2]
    # D is block diagonal: a full 3x3 normal block, then diagonal (shear, couple) entries
    for a in range(6):
        if a < 3:
            for b in range(6):
                J[a, b] = dl * (D[a, 0] * dn[0, b] + D[a, 1] * dn[1, b] + D[a, 2] * dn[2, b])
            c3 = dl * ps2 * dbeta  # dn/dxi: G contains psi2 beta(xi) I
            J[a, 6] = (D[a, 0] * (n[0] + c3) + D[a, 1] * (n[1] + c3)
                       + D[a, 2] * (n[2] + c3))
        else:
            for b in range(6):
                J[a, b] = dl * D[a, a] * dn[a, b]
            J[a, 6] = D[a, a] * n[a]
        J[a, a] += 1.0
    for b in range(6):
        J[6, b] = g[b]
    J[6, 6] = dbeta * (x[0] + x[1] + x[2]) - visc  # dF/dxi = beta'(xi) I; viscous term


@njit(cache=True)
def _merit(r, scale):
    acc = 0.0
    for a in range(7):
        acc += (r[a] / scale) ** 2
    return 0.5 * acc


@njit(cache=True)
def _converged(r, scale, tol):
    for a in range(7):
        if not abs(r[a]) <= tol * scale:
            return False
    return True


@njit(cache=True)
def _stress_scale(sig_tr, pp):
    i1, ii, _ = invariants(sig_tr, pp)
    return max(abs(i1) / 3.0, math.sqrt(max(ii, 0.0)), pp[P_P0], 1e-12)


@njit(cache=True)
def _apex_root(pp, beta, side, i_guess):
    """Root of F(I, II^D = 0) = 0: side +1 the tension apex (I >= 0), -1 a cap (I < 0).

    Returns NaN where no root exists on that side."""
    al, de, ep, ka = pp[5], pp[9], pp[10], pp[11]

    def fa(i):
        return math.sqrt(0.5 * al * i * i + de * de * i**4) + beta * i + ep * i * i - ka

    if side > 0:
        lo, hi = 0.0, ka / beta
        if ka <= 0.0:
            return 0.0
    else:
        if de <= 0.0 and ep <= 0.0:
            return math.nan
        hi = 0.0
        lo = -max(abs(i_guess), 1.0)
        k = 0
        while fa(lo) <= 0.0:
            lo *= 2.0
            k += 1
            if k > 200:
                return math.nan
        if fa(hi) >= 0.0:
            return math.nan
    for _ in range(200):  # bisection: robust and the apex is rare
        mid = 0.5 * (lo + hi)
        fm = fa(mid)
        if (fm > 0.0) == (side > 0):
            hi = mid
        else:
            lo = mid
        if hi - lo <= 1e-15 * max(abs(lo), abs(hi), 1e-300):
            break
    return 0.5 * (lo + hi)


@njit(cache=True)
def _apex_stress(sig_tr, ia, pp, sig):
    for a in range(3):
        sig[a] = ia / 3.0
    sig[3] = 0.0
    if pp[P_CM] > 0.0:
        sig[4] = 0.0
        sig[5] = 0.0
    else:  # couple stress not in F: stays elastic
        sig[4] = sig_tr[4]
        sig[5] = sig_tr[5]


@njit(cache=True)
def _return_apex(sig_tr, xi_n, pp, sig, dep):
    """Apex rule. Returns the hardening increment dxi >= 0, or -1 if the trial is not
    beyond an apex of F on the hydrostatic axis.

    dxi = |de_p| (the multiplier is undefined at the apex), solved by fixed point together
    with beta(xi_n + dxi)."""
    i_tr = sig_tr[0] + sig_tr[1] + sig_tr[2]
    dxi = 0.0
    for _ in range(50):
        beta, _ = beta_of_xi(pp, xi_n + dxi)
        ia = _apex_root(pp, beta, 1, i_tr)
        if not i_tr >= ia:
            ia = _apex_root(pp, beta, -1, i_tr)
            if not (ia == ia and i_tr <= ia):
                return -1.0
        _apex_stress(sig_tr, ia, pp, sig)
        for a in range(6):
            dep[a] = sig_tr[a] - sig[a]
        _reduced_strain_from_stress(pp, dep, dep)
        new = math.sqrt(dep[0] ** 2 + dep[1] ** 2 + dep[2] ** 2 + 0.5 * dep[3] ** 2)
        if abs(new - dxi) <= 1e-14 * max(new, 1e-300):
            return new
        dxi = new
    return dxi


@njit(cache=True)
def _cone_apex_predicted(sig_tr, xi_n, pp):
    """Exact apex test of the open cone (alpha = delta = epsilon = 0, beta at xi_n).

    Backward Euler on G = sqrt(psi1 II^D) + psi2 beta I scales the deviator by
    1/(1 + a u) and m by 1/(1 + b u) (u = dlam / sqrt(II^D), a = mu sqrt(psi1),
    b = 4 mu sqrt(psi1) c_m); II^D -> 0 at dlam* = sqrt(II_s,tr/a^2 + c_m m_tr.m_tr/(l b)^2).
    The return ends at the apex iff I(dlam*) = I_tr - 9 K psi2 beta dlam* >= I_apex."""
    if pp[5] != 0.0 or pp[9] != 0.0 or pp[10] != 0.0:
        return False
    beta, _ = beta_of_xi(pp, xi_n)
    lam, mu = pp[P_LAM], pp[P_MU]
    K = lam + 2.0 * mu / 3.0
    i_tr = sig_tr[0] + sig_tr[1] + sig_tr[2]
    d0, d1, d2 = sig_tr[0] - i_tr / 3.0, sig_tr[1] - i_tr / 3.0, sig_tr[2] - i_tr / 3.0
    ii_s = 0.5 * (d0 * d0 + d1 * d1 + d2 * d2) + sig_tr[3] * sig_tr[3]
    a = mu * math.sqrt(pp[12])
    dl2 = ii_s / (a * a)
    cm = pp[P_CM]
    if cm > 0.0:
        b = 4.0 * a * cm
        dl2 += cm * (sig_tr[4] ** 2 + sig_tr[5] ** 2) / (pp[P_L] * b) ** 2
    ia = pp[11] / beta
    return i_tr - 9.0 * K * pp[P_PSI2] * beta * math.sqrt(dl2) >= ia


@njit(cache=True)
def _newton(x, sig_tr, xi_n, pp, D, scale, maxit, w, visc):
    """Local Newton on (sig, dlam) from the start x, backtracking on |r|^2 (Armijo).
    Returns (converged, iterations, beta'(xi) at x); leaves n, dn, g at x."""
    _, xt, r, rt, n, dn, g, J, piv, rhs = w
    tol = pp[P_TOL]
    dbeta = _residual(x, sig_tr, xi_n, pp, D, n, dn, g, r, visc)
    merit = _merit(r, scale)
    it = 0
    while it < maxit:
        it += 1
        _jacobian(x, pp, D, n, dn, g, dbeta, J, visc)
        if not _lu_factor(J, piv, 7):
            return False, it, dbeta
        for a in range(7):
            rhs[a] = -r[a]
        _lu_solve(J, piv, rhs, 7)
        t = 1.0
        mt = merit
        for _ls in range(12):
            for a in range(7):
                xt[a] = x[a] + t * rhs[a]
            if xt[6] < 0.0:
                xt[6] = 0.0
            dbeta = _residual(xt, sig_tr, xi_n, pp, D, n, dn, g, rt, visc)
            mt = _merit(rt, scale)
            if mt <= (1.0 - 2e-4 * t) * merit:
                break
            t *= 0.5
        for a in range(7):
            x[a] = xt[a]
            r[a] = rt[a]
        merit = mt
        if _converged(r, scale, tol):
            return True, it, dbeta
    return False, it, dbeta


@njit(cache=True)
def _valid_return(x, sig_tr, pp, scale):
    """A smooth return keeps the deviator's orientation (no jump over the apex), dlam >= 0."""
    i_tr = sig_tr[0] + sig_tr[1] + sig_tr[2]
    i1 = x[0] + x[1] + x[2]
    dot = 0.0
    for a in range(3):
        dot += (x[a] - i1 / 3.0) * (sig_tr[a] - i_tr / 3.0)
    dot += 2.0 * x[3] * sig_tr[3]
    if pp[P_CM] > 0.0:
        dot += 2.0 * pp[P_CM] * (x[4] * sig_tr[4] + x[5] * sig_tr[5]) / pp[P_L] ** 2
    _, ii, _ = invariants(x[:6], pp)
    return dot > 0.0 and ii > (1e-9 * scale) ** 2 and x[6] >= 0.0


@njit(cache=True)
def _tip_start(sig_tr, xi_n, pp, x, work):
    """Start for a trial beyond a rounded tip of F (Psi > 0 there): the hydrostatic apex
    stress, dlam from the volumetric return and the deviator scaled as in a radial return.
    False where the tip is a true cone apex or the trial is not beyond it."""
    if _return_apex(sig_tr, xi_n, pp, work, x[:6]) < 0.0:
        return False
    ia = work[0] + work[1] + work[2]
    al, de, ep = pp[5], pp[9], pp[10]
    psi_a = 0.5 * al * ia * ia + de * de * ia**4
    if psi_a <= 0.0:
        return False
    beta, _ = beta_of_xi(pp, xi_n)
    sq = math.sqrt(psi_a)
    dgdi = (al * ia + 4.0 * de * de * ia**3) / (2.0 * sq) + pp[P_PSI2] * beta + 2.0 * ep * ia
    K = pp[P_LAM] + 2.0 * pp[P_MU] / 3.0
    i_tr = sig_tr[0] + sig_tr[1] + sig_tr[2]
    dl = (i_tr - ia) / (9.0 * K * dgdi)
    if not dl > 0.0:
        return False
    ps1, mu = pp[12], pp[P_MU]
    f = 1.0 / (1.0 + dl * mu * ps1 / sq)
    for a in range(3):
        x[a] = ia / 3.0 + f * (sig_tr[a] - i_tr / 3.0)
    x[3] = f * sig_tr[3]
    if pp[P_CM] > 0.0:
        B = 4.0 * mu * pp[P_L] ** 2
        fm = 1.0 / (1.0 + dl * B * ps1 * pp[P_CM] / (pp[P_L] ** 2 * sq))
        x[4] = fm * sig_tr[4]
        x[5] = fm * sig_tr[5]
    else:
        x[4] = sig_tr[4]
        x[5] = sig_tr[5]
    x[6] = dl
    return True


@njit(cache=True)
def _return_step(sig_tr, xi_n, pp, D, sig, Ain, zin, Cr, zout, w, visc):
    """One backward-Euler step from the trial state. Writes sig and the tangent Cr.

    Ain = d sig_trial / d e and zin = d xi_n / d e (e: the reduced strain the caller
    differentiates by; D and 0 for a single step, the accumulated chain for substeps); on
    return Cr = d sig / d e and zout = d xi / d e. Returns (status, dlam, iterations).
    w: work arrays (x, xt, r, rt, n, dn, g, J, piv, rhs)."""
    x, xt, r, rt, n, dn, g, J, piv, rhs = w
    tol = pp[P_TOL]
    maxit = int(pp[P_MAXIT])
    scale = _stress_scale(sig_tr, pp)
    for a in range(6):
        x[a] = sig_tr[a]
    x[6] = 0.0
    if yield_value(sig_tr, pp, beta_of_xi(pp, xi_n)[0]) <= tol * scale:  # elastic
        for a in range(6):
            sig[a] = sig_tr[a]
            zout[a] = zin[a]
            for b in range(6):
                Cr[a, b] = Ain[a, b]
        return 0, 0.0, 0
    ok = False
    it = 0
    dbeta = 0.0
    if _cone_apex_predicted(sig_tr, xi_n, pp):
        # exact without hardening; with beta(xi) varying a smooth return may still exist
        maxit = 0 if (pp[P_XIH] <= 0.0 and pp[P_XIS] <= 0.0) else min(maxit, 8)
    if maxit > 0:
        ok, it, dbeta = _newton(x, sig_tr, xi_n, pp, D, scale, maxit, w, visc)
        ok = ok and _valid_return(x, sig_tr, pp, scale)
        if not ok and _tip_start(sig_tr, xi_n, pp, x, rt):
            # second start near the rounded tip (alpha, delta > 0): the far-tension returns
            ok, it2, dbeta = _newton(x, sig_tr, xi_n, pp, D, scale, maxit, w, visc)
            it += it2
            ok = ok and _valid_return(x, sig_tr, pp, scale)
    if ok:
        _jacobian(x, pp, D, n, dn, g, dbeta, J, visc)
        if not _lu_factor(J, piv, 7):
            return -1, 0.0, it
        # J d(sig, dlam) = (d sig_tr, 0) - (dr/dxi_n) d xi_n, with
        # dr_s/dxi_n = dlam D psi2 beta' dI/dsig and dr_F/dxi_n = beta' I
        cxi = x[6] * pp[P_PSI2] * dbeta
        fxi = dbeta * (x[0] + x[1] + x[2])
        for b in range(6):
            zb = zin[b]
            for a in range(6):
                rhs[a] = Ain[a, b] - cxi * (D[a, 0] + D[a, 1] + D[a, 2]) * zb
            rhs[6] = -fxi * zb
            _lu_solve(J, piv, rhs, 7)
            for a in range(6):
                Cr[a, b] = rhs[a]
            zout[b] = zb + rhs[6]
        for a in range(6):
            sig[a] = x[a]
        return 1, x[6], it
    dxi = _return_apex(sig_tr, xi_n, pp, sig, rt)
    if dxi >= 0.0:
        # sig_a = I_a(beta)/3 (1,1,1): d sig_a = v d beta, v = dI_a/dbeta / 3 = -I_a/(3 f'(I_a));
        # d beta = beta' (d xi_n + d dxi), d dxi = a.(d sig_tr - d sig_a), a = D^-1 (w de_p)/dxi
        beta, dbeta = beta_of_xi(pp, xi_n + dxi)
        ia = sig[0] + sig[1] + sig[2]
        al, de, ep = pp[5], pp[9], pp[10]
        q = 0.5 * al * ia * ia + de * de * ia**4
        fp = beta + 2.0 * ep * ia
        if q > 0.0:
            fp += (al * ia + 4.0 * de * de * ia**3) / (2.0 * math.sqrt(q))
        v = -ia / (3.0 * fp) if fp != 0.0 else 0.0
        for k in range(6):
            g[k] = rt[k] * (0.5 if k == 3 else (1.0 if k < 3 else 0.0))
        _reduced_strain_from_stress(pp, g, n)
        inv = 1.0 / dxi if dxi > 0.0 else 0.0
        av = v * (n[0] + n[1] + n[2]) * inv
        den = 1.0 + dbeta * av
        for b in range(6):
            ada = 0.0
            for k in range(6):
                ada += n[k] * Ain[k, b]
            ada *= inv
            db = dbeta * (zin[b] + ada) / den
            for a in range(3):
                Cr[a, b] = v * db
            Cr[3, b] = 0.0
            if pp[P_CM] <= 0.0:  # couple stress not in F: stays elastic at the apex
                Cr[4, b] = Ain[4, b]
                Cr[5, b] = Ain[5, b]
            else:
                Cr[4, b] = 0.0
                Cr[5, b] = 0.0
            zout[b] = zin[b] + ada - av * db
        return 2, dxi, it
    return -1, 0.0, it


@njit(cache=True)
def _trial(pp, D, e, ep, sig_tr):
    """Reduced trial stress from total generalised strain e and reduced plastic strain ep."""
    er0 = e[0] - ep[0]
    er1 = e[1] - ep[1]
    er2 = -ep[2]
    er3 = e[2] + e[3] - ep[3]
    er4 = e[4] - ep[4]
    er5 = e[5] - ep[5]
    p0 = pp[P_P0]
    for a in range(6):
        sig_tr[a] = (D[a, 0] * er0 + D[a, 1] * er1 + D[a, 2] * er2 + D[a, 3] * er3
                     + D[a, 4] * er4 + D[a, 5] * er5)
    for a in range(3):
        sig_tr[a] -= p0


@njit(cache=True)
def _update_point(e, ho, pp, D, s, C, hn, w, v):
    """One quadrature point. v: work arrays (sig_tr, sig, ep, dep, esub, Cr, Ain, z, zt)."""
    sig_tr, sig, ep, dep, esub, Cr, Ain, z, zt = v
    # reduced plastic strain [e11, e22, e33, e12 + e21, k1, k2] from the history
    ep[0], ep[1], ep[2] = ho[0], ho[1], ho[4]
    ep[3] = ho[2] + ho[3]
    ep[4], ep[5] = ho[5], ho[6]
    xi = ho[H_XI]
    eq = ho[H_EQ]
    wp = ho[H_WP]
    maxsub = int(pp[P_MAXSUB])
    # Perzyna: dlam = dtau <F>/eta over the step dtau (a substep takes dtau/nsub)
    visc = pp[P_ETA] / pp[P_DTAU] if pp[P_DTAU] > 0.0 else 0.0
    status = -1
    iters = 0
    nsub = 1
    while nsub <= maxsub:
        # restart from the converged state of the last step
        ep[0], ep[1], ep[2] = ho[0], ho[1], ho[4]
        ep[3] = ho[2] + ho[3]
        ep[4], ep[5] = ho[5], ho[6]
        xi, eq, wp = ho[H_XI], ho[H_EQ], ho[H_WP]
        any_plastic = 0
        failed = False
        # tangent chain through the substeps: d sig_tr,k / de = d sig_k-1 / de + D / nsub
        for a in range(6):
            z[a] = 0.0
            for b in range(6):
                Cr[a, b] = 0.0
        for k in range(1, nsub + 1):
            if nsub == 1:
                for a in range(6):
                    esub[a] = e[a]
            else:
                f = k / nsub
                for a in range(6):
                    esub[a] = ho[H_EN + a] + f * (e[a] - ho[H_EN + a])
            _trial(pp, D, esub, ep, sig_tr)
            for a in range(6):
                for b in range(6):
                    Ain[a, b] = Cr[a, b] + D[a, b] / nsub
            st, dl, itk = _return_step(sig_tr, xi, pp, D, sig, Ain, z, Cr, zt, w, visc * nsub)
            for a in range(6):
                z[a] = zt[a]
            iters += itk
            if st < 0:
                failed = True
                break
            if st > 0:
                any_plastic = st if st > any_plastic else any_plastic
                for a in range(6):
                    dep[a] = sig_tr[a] - sig[a]
                _reduced_strain_from_stress(pp, dep, dep)
                wk = 0.0
                for a in range(6):
                    ep[a] += dep[a]
                    wk += sig[a] * dep[a]
                wp += wk
                tr = (dep[0] + dep[1] + dep[2]) / 3.0
                dd = ((dep[0] - tr) ** 2 + (dep[1] - tr) ** 2 + (dep[2] - tr) ** 2
                      + 0.5 * dep[3] ** 2)
                deq = math.sqrt(2.0 / 3.0 * dd)
                eq += deq
                xi += dl
        if not failed:
            status = any_plastic
            break
        nsub *= 2
    if status < 0:
        # failure: the elastic trial state of the whole increment, history unchanged
        ep[0], ep[1], ep[2] = ho[0], ho[1], ho[4]
        ep[3] = ho[2] + ho[3]
        ep[4], ep[5] = ho[5], ho[6]
        _trial(pp, D, e, ep, sig)
        for a in range(6):
            for b in range(6):
                Cr[a, b] = D[a, b]
        for k in range(HISTORY_SIZE):
            hn[k] = ho[k]
        hn[H_IT] = iters
    else:
        hn[0], hn[1] = ep[0], ep[1]
        hn[2] = 0.5 * ep[3]
        hn[3] = 0.5 * ep[3]
        hn[4] = ep[2]
        hn[5], hn[6] = ep[4], ep[5]
        hn[H_EQ], hn[H_WP], hn[H_XI] = eq, wp, xi
        for a in range(6):
            hn[H_EN + a] = e[a]
        hn[H_IT] = iters
    hn[H_S33] = sig[2]
    # generalised stress and tangent (rows/cols: T11, T22, T12, T21, m1, m2)
    mu_c = pp[P_MUC]
    skw = mu_c * ((e[2] - e[3]) - (hn[2] - hn[3]))
    s[0], s[1] = sig[0], sig[1]
    s[2] = sig[3] + skw
    s[3] = sig[3] - skw
    s[4], s[5] = sig[4], sig[5]
    red = (0, 1, 3, 3, 4, 5)  # generalised component -> reduced component
    for i in range(6):
        for j in range(6):
            C[i, j] = Cr[red[i], red[j]]
    C[2, 2] += mu_c
    C[3, 3] += mu_c
    C[2, 3] -= mu_c
    C[3, 2] -= mu_c
    return status


@njit(cache=True)
def _elastic_trial_state(e, ho, pp, D, s, C, sig, ep):
    ep[0], ep[1], ep[2] = ho[0], ho[1], ho[4]
    ep[3] = ho[2] + ho[3]
    ep[4], ep[5] = ho[5], ho[6]
    _trial(pp, D, e, ep, sig)
    skw = pp[P_MUC] * ((e[2] - e[3]) - (ho[2] - ho[3]))
    s[0], s[1] = sig[0], sig[1]
    s[2] = sig[3] + skw
    s[3] = sig[3] - skw
    s[4], s[5] = sig[4], sig[5]
    _fill_elastic_tangent(pp, C)


@njit(cache=True)
def constitutive_update(e, hist_old, params, s_out, C_out, hist_new, status_out):
    """Ehlers return mapping at n points (contract: docs/file-formats.md 'Constitutive kernel')."""
    D = np.empty((6, 6))
    _reduced_stiffness(params, D)
    w = (np.empty(7), np.empty(7), np.empty(7), np.empty(7), np.empty(6), np.empty((6, 6)),
         np.empty(6), np.empty((7, 7)), np.empty(7, dtype=np.int64), np.empty(7))
    v = (np.empty(6), np.empty(6), np.empty(6), np.empty(6), np.empty(6), np.empty((6, 6)),
         np.empty((6, 6)), np.empty(6), np.empty(6))
    for q in range(e.shape[0]):
        st = _update_point(e[q], hist_old[q], params, D, s_out[q], C_out[q], hist_new[q], w, v)
        ok = True
        for a in range(6):
            if not math.isfinite(s_out[q, a]):
                ok = False
            for b in range(6):
                if not math.isfinite(C_out[q, a, b]):
                    ok = False
        if not ok:  # never hand NaN to the solver: the elastic trial state instead
            st = -1
            _elastic_trial_state(e[q], hist_old[q], params, D, s_out[q], C_out[q], v[0], v[2])
            finite = True
            for a in range(6):
                if not math.isfinite(s_out[q, a]):
                    finite = False
            if not finite:  # a non-finite strain: the stress of the last converged state
                for a in range(6):
                    v[4][a] = hist_old[q, H_EN + a]
                _elastic_trial_state(v[4], hist_old[q], params, D, s_out[q], C_out[q], v[0],
                                     v[2])
            for k in range(hist_old.shape[1]):
                hist_new[q, k] = hist_old[q, k]
        status_out[q] = st


# -- a single point in the reduced (3-d normal stress) space, for drivers and tests ---------------
@njit(cache=True)
def reduced_update(er, ep_old, xi_old, params):
    """Return mapping for a reduced total strain er = [e11, e22, e33, e12 + e21, k1, k2]
    (e33 free, unlike the plane-strain kernel), used by calibration.py for triaxial and
    biaxial paths. Returns (status, sig_r, Cr, ep_new, xi_new, iterations), no substepping."""
    D = np.empty((6, 6))
    _reduced_stiffness(params, D)
    w = (np.empty(7), np.empty(7), np.empty(7), np.empty(7), np.empty(6), np.empty((6, 6)),
         np.empty(6), np.empty((7, 7)), np.empty(7, dtype=np.int64), np.empty(7))
    sig_tr = np.empty(6)
    sig = np.empty(6)
    Cr = np.empty((6, 6))
    for a in range(6):
        sig_tr[a] = 0.0
        for b in range(6):
            sig_tr[a] += D[a, b] * (er[b] - ep_old[b])
    for a in range(3):
        sig_tr[a] -= params[P_P0]
    z = np.zeros(6)
    st, dl, it = _return_step(sig_tr, xi_old, params, D, sig, D.copy(), z, Cr, np.zeros(6), w,
                              0.0)
    ep = ep_old.copy()
    if st > 0:
        dep = np.empty(6)
        for a in range(6):
            dep[a] = sig_tr[a] - sig[a]
        _reduced_strain_from_stress(params, dep, dep)
        for a in range(6):
            ep[a] += dep[a]
    return st, sig, Cr, ep, xi_old + dl, it
