"""Ehlers' single-surface yield function for a micropolar (Cosserat) granular solid.

The material law of docs/design.md §6, documented with equations and sources in
docs/ehlers_model.md. Tension is positive, so I = tr T < 0 in compression.

Yield function (Ehlers 1995, eq. 23 there; the same form as OpenGeoSys' `Ehlers` model):

    F = sqrt(Phi) + beta I + epsilon I^2 - kappa,
    Phi = II^D (1 + gamma theta)^m + 1/2 alpha I^2 + delta^2 I^4,
    theta = III^D / (II^D)^(3/2),   |theta| <= 2/(3 sqrt 3).

Plastic potential (Ehlers & Volk 1997/1998 form, chosen here):

    G = sqrt(psi1 II^D + 1/2 alpha I^2 + delta^2 I^4) + psi2 beta I + epsilon I^2.

psi1 scales the deviatoric flow, psi2 the dilatancy; psi1 = psi2 = 1 with gamma = 0 is
associated flow. The potential follows the current beta(xi), so dilatancy softens with the
friction.

Micropolar extension ([decision] of docs/design.md §6, after Ehlers & Volk 1997): I and III^D
are taken from sym(T) including the plane-strain sigma33, and

    II^D = 1/2 sym(T)^D : sym(T)^D + c_m m.m / l^2        (c_m >= 0)

so the couple stress m enters F and G (plastic curvature flows along dG/dm); skw(T) stays
elastic.

Hardening/softening of the friction parameter beta with the accumulated plastic multiplier
xi = int lambda_dot dt (dimensionless; dG/dT is dimensionless so lambda is a strain):

    beta(xi) = beta - (beta - beta0) exp(-xi/xi_h) - (beta - beta_res) (1 - exp(-xi/xi_s))

beta0 at first yield, a rise towards the peak value beta over xi_h, softening to beta_res
over xi_s (xi_h <= 0 drops the hardening term, xi_s <= 0 the softening term). The
softening modulus at the peak is dF/dxi = beta'(xi) I ~ (beta - beta_res)/xi_s * |I|.

Reduced stress vector used by the kernels (work conjugates in brackets):
    sig_r = [s11, s22, s33, s12 = sym T12, m1, m2]   [e11, e22, e33, e12 + e21, k1, k2]
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np
from numba import njit

from common.config import ConfigError

SQRT3 = math.sqrt(3.0)
THETA_MAX = 2.0 / (3.0 * SQRT3)  # |theta| bound (Lode term)
GAMMA_MAX = 1.5 * SQRT3  # 1 + gamma theta > 0 for all theta needs gamma < 3 sqrt(3)/2

# indices into the packed parameter vector (pack())
P_LAM, P_MU, P_MUC, P_L, P_P0 = 0, 1, 2, 3, 4
P_ALPHA, P_BETA, P_GAMMA, P_M, P_DELTA, P_EPS, P_KAPPA = 5, 6, 7, 8, 9, 10, 11
P_PSI1, P_PSI2, P_CM = 12, 13, 14
P_BETA0, P_BETARES, P_XIH, P_XIS = 15, 16, 17, 18
P_TOL, P_MAXIT, P_MAXSUB = 19, 20, 21
P_ETA, P_DTAU = 22, 23  # Perzyna viscosity; the step's pseudo-time increment (solver sets it)
N_PARAMS = 24


@dataclass(frozen=True)
class EhlersParams:
    """Material parameters in mm-N-s (stresses in N/mm^2 = MPa).

    Defaults: a dense sand-like granulate at p0 = 20 N/mm^2, see `default_sand` and
    docs/ehlers_model.md for the sources and the angles they imply.
    """

    lam: float = 800.0  # Lame lambda [N/mm^2]
    mu: float = 800.0  # shear modulus [N/mm^2]
    mu_c: float = 200.0  # Cosserat (rotational) shear modulus [N/mm^2]; N^2 = mu_c/(mu+mu_c)
    l: float = 1.0  # internal length [mm]; couple modulus B = 4 mu l^2
    p0: float = 20.0  # initial isotropic pressure [N/mm^2] (stress -p0 in all 3 directions)
    alpha: float = 0.0  # [-]  hydrostatic term of Phi
    beta: float = 0.2154  # [-]  friction scale of beta(xi) (open cone phi_c = 35 deg)
    gamma: float = 1.5  # [-]  Lode-angle term, 0 <= gamma < 3 sqrt(3)/2
    m: float = 0.55  # [-]  Lode exponent
    delta: float = 0.0  # [mm^2/N]  cap term (delta^2 I^4)
    epsilon: float = 0.0  # [mm^2/N]  cap curvature
    kappa: float = 0.02  # [N/mm^2] cohesion
    psi1: float = 1.2  # [-]  deviatoric flow factor of G
    psi2: float = 0.25  # [-]  dilatancy factor of G (0: isochoric flow on the cone)
    c_m: float = 0.0  # [-]  weight of the couple stress in II^D (0: couple stress elastic)
    beta0: float = 0.1616  # [-]  beta at first yield (hardening start), 0.75 beta
    beta_res: float = 0.1831  # [-]  residual beta after softening, 0.85 beta
    xi_h: float = 0.004  # [-]  hardening scale of xi (<= 0: no hardening term)
    xi_s: float = 0.08  # [-]  softening scale of xi (<= 0: no softening term)
    tol: float = 1e-10  # relative tolerance of the local Newton
    max_iter: int = 30  # local Newton iterations per (sub)step
    max_substeps: int = 64  # increment subdivisions before giving up (status -1)
    eta: float = 0.0  # [N/mm^2] Perzyna viscosity per unit pseudo-time (0: rate-independent)

    def validate(self) -> None:
        """Raise ConfigError(name, value, allowed range) on the first invalid parameter."""
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f.name, v, "a finite number")
        _check("mu", self.mu, "> 0", self.mu > 0)
        _check("lam", self.lam, "> -2/3 mu (positive bulk modulus)",
               self.lam + 2.0 * self.mu / 3.0 > 0)
        _check("mu_c", self.mu_c, ">= 0", self.mu_c >= 0)
        _check("l", self.l, ">= 0", self.l >= 0)
        _check("p0", self.p0, ">= 0", self.p0 >= 0)
        _check("gamma", self.gamma, f"0 <= gamma < 3 sqrt(3)/2 = {GAMMA_MAX:.6f}",
               0 <= self.gamma < GAMMA_MAX)
        _check("m", self.m, ">= 0", self.m >= 0)
        _check("alpha", self.alpha, ">= 0", self.alpha >= 0)
        _check("delta", self.delta, ">= 0", self.delta >= 0)
        _check("epsilon", self.epsilon, ">= 0", self.epsilon >= 0)
        _check("kappa", self.kappa, ">= 0", self.kappa >= 0)
        for name in ("beta", "beta0", "beta_res"):
            b = getattr(self, name)
            _check(name, b, f"> sqrt(alpha/2) = {math.sqrt(self.alpha / 2):.6g} (an open cone)",
                   b > math.sqrt(self.alpha / 2.0))
        _check("beta0", self.beta0, f"<= beta = {self.beta}", self.beta0 <= self.beta)
        _check("beta_res", self.beta_res, f"<= beta = {self.beta}", self.beta_res <= self.beta)
        _check("psi1", self.psi1, "> 0", self.psi1 > 0)
        _check("psi2", self.psi2, "0 <= psi2 <= 1 (no more dilatancy than associated flow)",
               0 <= self.psi2 <= 1)
        _check("c_m", self.c_m, ">= 0", self.c_m >= 0)
        _check("eta", self.eta, ">= 0", self.eta >= 0)
        if self.c_m > 0:
            _check("l", self.l, "> 0 when c_m > 0 (II^D contains m.m/l^2)", self.l > 0)
        _check("tol", self.tol, "1e-15 < tol < 1e-3", 1e-15 < self.tol < 1e-3)
        _check("max_iter", self.max_iter, "an integer in [3, 200]",
               isinstance(self.max_iter, int) and 3 <= self.max_iter <= 200)
        _check("max_substeps", self.max_substeps, "an integer in [1, 4096]",
               isinstance(self.max_substeps, int) and 1 <= self.max_substeps <= 4096)
        # the initial isotropic state must lie inside the yield surface
        i0 = -3.0 * self.p0
        f0 = (math.sqrt(0.5 * self.alpha * i0 * i0 + self.delta**2 * i0**4) + self.beta0 * i0
              + self.epsilon * i0 * i0 - self.kappa)
        _check("p0", self.p0, f"an isotropic state -p0 inside or on the yield surface "
               f"(F = {f0:.4g} > 0)", f0 <= 0)

    def pack(self) -> np.ndarray:
        """float64 vector for the Numba kernels (indices P_* of this module)."""
        p = np.zeros(N_PARAMS)
        p[P_LAM], p[P_MU], p[P_MUC], p[P_L], p[P_P0] = (
            self.lam, self.mu, self.mu_c, self.l, self.p0)
        p[P_ALPHA], p[P_BETA], p[P_GAMMA], p[P_M] = self.alpha, self.beta, self.gamma, self.m
        p[P_DELTA], p[P_EPS], p[P_KAPPA] = self.delta, self.epsilon, self.kappa
        p[P_PSI1], p[P_PSI2], p[P_CM] = self.psi1, self.psi2, self.c_m
        p[P_BETA0], p[P_BETARES], p[P_XIH], p[P_XIS] = (
            self.beta0, self.beta_res, self.xi_h, self.xi_s)
        p[P_TOL], p[P_MAXIT], p[P_MAXSUB] = self.tol, self.max_iter, self.max_substeps
        p[P_ETA] = self.eta  # p[P_DTAU] = 0 until the solver sets a step: rate-independent
        return p

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EhlersParams:
        """Build and validate; unknown keys are rejected with the list of known ones."""
        known = {f.name for f in fields(cls)}
        for k, v in d.items():
            if k not in known:
                raise ConfigError(k, v, "one of " + ", ".join(sorted(known)))
        p = cls(**d)
        p.validate()
        return p

    # -- engineering quantities ------------------------------------------------------------
    @property
    def bulk(self) -> float:
        return self.lam + 2.0 * self.mu / 3.0

    @property
    def coupling_number(self) -> float:
        return math.sqrt(self.mu_c / (self.mu + self.mu_c))


def _check(name, value, allowed, ok):
    if not ok:
        raise ConfigError(name, value, allowed)


def default_sand() -> EhlersParams:
    """The documented default set (docs/ehlers_model.md, 'Default parameters')."""
    return EhlersParams()


# -- friction angle of the open cone (docs/design.md §6) ----------------------------------------
def cone_slope_triaxial(alpha: float, beta: float, gamma: float, m: float) -> float:
    """M_c = 3 sqrt3 sqrt(beta^2 - alpha/2) / (1 - gamma 2/(3 sqrt3))^(m/2), q = M_c p.

    Valid for delta = epsilon = kappa = 0 (open cone) in triaxial compression (theta =
    -2/(3 sqrt 3) with tension positive).
    """
    return 3.0 * SQRT3 * math.sqrt(beta**2 - alpha / 2.0) / (1.0 - gamma * THETA_MAX) ** (m / 2.0)


def friction_angle_triaxial(alpha: float, beta: float, gamma: float, m: float) -> float:
    """Triaxial-compression friction angle [deg] of the open cone: sin phi = 3 M/(6 + M)."""
    mc = cone_slope_triaxial(alpha, beta, gamma, m)
    return math.degrees(math.asin(3.0 * mc / (6.0 + mc)))


def beta_for_friction_angle(phi_deg: float, alpha: float, gamma: float, m: float) -> float:
    """Inverse of friction_angle_triaxial for beta (closed form)."""
    s = math.sin(math.radians(phi_deg))
    mc = 6.0 * s / (3.0 - s)
    return math.sqrt((mc * (1.0 - gamma * THETA_MAX) ** (m / 2.0) / (3.0 * SQRT3)) ** 2
                     + alpha / 2.0)


# -- invariants and their derivatives (reduced vector sig_r, see module docstring) ----------
@njit(cache=True)
def beta_of_xi(pp, xi):
    """beta(xi) and d beta / d xi of the hardening/softening law (module docstring)."""
    b, b0, br = pp[P_BETA], pp[P_BETA0], pp[P_BETARES]
    xh, xs = pp[P_XIH], pp[P_XIS]
    val, der = b, 0.0
    if xh > 0.0:
        h = math.exp(-xi / xh)
        val -= (b - b0) * h
        der += (b - b0) * h / xh
    if xs > 0.0:
        s = math.exp(-xi / xs)
        val -= (b - br) * (1.0 - s)
        der -= (b - br) * s / xs
    return val, der


@njit(cache=True)
def invariants(sr, pp):
    """I, II^D (extended by c_m m.m/l^2), III^D of the reduced stress sr."""
    i1 = sr[0] + sr[1] + sr[2]
    d1, d2, d3 = sr[0] - i1 / 3.0, sr[1] - i1 / 3.0, sr[2] - i1 / 3.0
    ii = 0.5 * (d1 * d1 + d2 * d2 + d3 * d3) + sr[3] * sr[3]
    cm = pp[P_CM]
    if cm > 0.0:
        ii += cm * (sr[4] * sr[4] + sr[5] * sr[5]) / (pp[P_L] * pp[P_L])
    iii = d1 * d2 * d3 - d3 * sr[3] * sr[3]
    return i1, ii, iii


@njit(cache=True)
def lode_theta(ii, iii):
    """theta = III^D / II^D^(3/2), clipped to its bound against round-off; 0 at II^D = 0."""
    if ii <= 1e-300:
        return 0.0
    th = iii / (ii * math.sqrt(ii))
    return min(max(th, -THETA_MAX), THETA_MAX)


@njit(cache=True)
def yield_value(sr, pp, beta):
    """F (Ehlers 1995) at the reduced stress sr with the current friction beta."""
    i1, ii, iii = invariants(sr, pp)
    th = lode_theta(ii, iii)
    al, ga, mm, de = pp[P_ALPHA], pp[P_GAMMA], pp[P_M], pp[P_DELTA]
    i2 = i1 * i1
    phi = ii * (1.0 + ga * th) ** mm + 0.5 * al * i2 + de * de * i2 * i2
    return math.sqrt(max(phi, 0.0)) + beta * i1 + pp[P_EPS] * i1 * i1 - pp[P_KAPPA]


@njit(cache=True)
def _dii(sr, pp, out):
    """d II^D / d sr (reduced components; the shear slot is s12 as one variable)."""
    i1 = sr[0] + sr[1] + sr[2]
    out[0], out[1], out[2] = sr[0] - i1 / 3.0, sr[1] - i1 / 3.0, sr[2] - i1 / 3.0
    out[3] = 2.0 * sr[3]
    cm = pp[P_CM]
    l2 = pp[P_L] * pp[P_L]
    if cm > 0.0:
        out[4] = 2.0 * cm * sr[4] / l2
        out[5] = 2.0 * cm * sr[5] / l2
    else:
        out[4] = 0.0
        out[5] = 0.0


@njit(cache=True)
def yield_gradient(sr, pp, beta, g):
    """g = dF/dsr; returns F. Uses dIII/dS = (S^D S^D)^D on the symmetric part."""
    i1, ii, iii = invariants(sr, pp)
    al, ga, mm, de = pp[P_ALPHA], pp[P_GAMMA], pp[P_M], pp[P_DELTA]
    d1, d2, d3 = sr[0] - i1 / 3.0, sr[1] - i1 / 3.0, sr[2] - i1 / 3.0
    s12 = sr[3]
    _dii(sr, pp, g)
    sii = math.sqrt(ii) if ii > 0.0 else 0.0
    if ii > 1e-300:
        th = iii / (ii * sii)
        th = min(max(th, -THETA_MAX), THETA_MAX)
    else:
        th = 0.0
    lt = 1.0 + ga * th
    ltm = lt**mm if ga != 0.0 else 1.0
    i2 = i1 * i1
    phi = ii * ltm + 0.5 * al * i2 + de * de * i2 * i2
    dphi_di = al * i1 + 4.0 * de * de * i2 * i1
    if phi <= 1e-300:  # the apex of a pure cone: no gradient, caller handles it
        for a in range(6):
            g[a] = 0.0
        return beta * i1 + pp[P_EPS] * i1 * i1 - pp[P_KAPPA]
    sq = math.sqrt(phi)
    # dtheta = dIII/II^1.5 - 1.5 III/II^2.5 dII ; coefficient of theta term in dPhi
    cth = 0.0
    if ga != 0.0 and ii > 1e-300:
        cth = ii * mm * (ltm / lt) * ga
    tr2 = d1 * d1 + d2 * d2 + d3 * d3 + 2.0 * s12 * s12  # tr(S^D S^D) of sym part
    di3_0 = d1 * d1 + s12 * s12 - tr2 / 3.0
    di3_1 = d2 * d2 + s12 * s12 - tr2 / 3.0
    di3_2 = d3 * d3 - tr2 / 3.0
    di3_3 = -2.0 * d3 * s12
    a_ii = ltm
    if cth != 0.0:
        b3 = cth / (ii * sii)
        a_ii -= 1.5 * b3 * iii / ii
    else:
        b3 = 0.0
    dfi = beta + 2.0 * pp[P_EPS] * i1 + dphi_di / (2.0 * sq)
    g[0] = (a_ii * g[0] + b3 * di3_0) / (2.0 * sq) + dfi
    g[1] = (a_ii * g[1] + b3 * di3_1) / (2.0 * sq) + dfi
    g[2] = (a_ii * g[2] + b3 * di3_2) / (2.0 * sq) + dfi
    g[3] = (a_ii * g[3] + b3 * di3_3) / (2.0 * sq)
    g[4] = a_ii * g[4] / (2.0 * sq)
    g[5] = a_ii * g[5] / (2.0 * sq)
    return sq + beta * i1 + pp[P_EPS] * i1 * i1 - pp[P_KAPPA]


@njit(cache=True)
def potential_gradient(sr, pp, beta, n, dn):
    """n = dG/dsr and dn = d^2G/dsr^2 (6x6) of the Ehlers/Volk potential; returns Psi.

    Psi = psi1 II^D + 1/2 alpha I^2 + delta^2 I^4; G = sqrt(Psi) + psi2 beta I + eps I^2.
    """
    i1 = sr[0] + sr[1] + sr[2]
    _, ii, _ = invariants(sr, pp)
    al, de, ep = pp[P_ALPHA], pp[P_DELTA], pp[P_EPS]
    ps1, ps2 = pp[P_PSI1], pp[P_PSI2]
    i2 = i1 * i1
    psi = ps1 * ii + 0.5 * al * i2 + de * de * i2 * i2
    _dii(sr, pp, n)
    dpsi_di = al * i1 + 4.0 * de * de * i2 * i1
    for a in range(6):
        n[a] *= ps1
    for a in range(3):
        n[a] += dpsi_di
    # n currently holds dPsi
    for a in range(6):
        for b in range(6):
            dn[a, b] = 0.0
    if psi <= 1e-300:
        for a in range(6):
            n[a] = 0.0
        for a in range(3):
            n[a] = ps2 * beta + 2.0 * ep * i1
        return psi
    sq = math.sqrt(psi)
    # d^2 Psi
    d2i = al + 12.0 * de * de * i2
    for a in range(3):
        for b in range(3):
            dn[a, b] = ps1 * ((1.0 if a == b else 0.0) - 1.0 / 3.0) + d2i
    dn[3, 3] = 2.0 * ps1
    cm = pp[P_CM]
    if cm > 0.0:
        c = 2.0 * ps1 * cm / (pp[P_L] * pp[P_L])
        dn[4, 4] = c
        dn[5, 5] = c
    inv2 = 1.0 / (2.0 * sq)
    inv4 = 1.0 / (4.0 * psi * sq)
    for a in range(6):
        for b in range(6):
            dn[a, b] = dn[a, b] * inv2 - n[a] * n[b] * inv4
    for a in range(3):
        for b in range(3):
            dn[a, b] += 2.0 * ep
    for a in range(6):
        n[a] *= inv2
    for a in range(3):
        n[a] += ps2 * beta + 2.0 * ep * i1
    return psi


# -- Python conveniences (contract names) ----------------------------------------------------
def reduced_stress(sig, sig33):
    """[s11, s22, s33, sym s12, m1, m2] from s = [T11, T22, T12, T21, m1, m2] and sigma33."""
    sig = np.asarray(sig, dtype=float)
    return np.array([sig[0], sig[1], sig33, 0.5 * (sig[2] + sig[3]), sig[4], sig[5]])


def yield_function(sig, sig33, params, xi: float = 0.0) -> float:
    """F at the generalised stress sig (6) and sigma33, beta taken at hardening state xi."""
    pp = params.pack() if isinstance(params, EhlersParams) else np.asarray(params, float)
    beta, _ = beta_of_xi(pp, xi)
    return float(yield_value(reduced_stress(sig, sig33), pp, beta))


def plastic_potential_gradient(sig, sig33, params, xi: float = 0.0):
    """dG/dT as generalised components [dG/dT11, dG/dT22, dG/dT12, dG/dT21, dG/dm1, dG/dm2]
    and dG/dsigma33. The shear derivative is split evenly on T12 and T21 (G sees sym T)."""
    pp = params.pack() if isinstance(params, EhlersParams) else np.asarray(params, float)
    beta, _ = beta_of_xi(pp, xi)
    n = np.zeros(6)
    dn = np.zeros((6, 6))
    potential_gradient(reduced_stress(sig, sig33), pp, beta, n, dn)
    return np.array([n[0], n[1], 0.5 * n[3], 0.5 * n[3], n[4], n[5]]), float(n[2])


def lode_term(sig, sig33, params) -> float:
    """theta of the symmetric stress (with the extended II^D)."""
    pp = params.pack() if isinstance(params, EhlersParams) else np.asarray(params, float)
    _, ii, iii = invariants(reduced_stress(sig, sig33), pp)
    return float(lode_theta(ii, iii))


def beta_peak(params: EhlersParams) -> tuple[float, float]:
    """(max over xi of beta(xi), xi at that maximum) of the hardening/softening law."""
    pp = params.pack()
    xs = np.concatenate([[0.0], np.geomspace(1e-8, 1e3, 2000)])
    vals = np.array([beta_of_xi(pp, x)[0] for x in xs])
    k = int(np.argmax(vals))
    lo, hi = xs[max(k - 1, 0)], xs[min(k + 1, len(xs) - 1)]
    for _ in range(100):  # golden-free bisection on beta'(xi) = 0
        mid = 0.5 * (lo + hi)
        if beta_of_xi(pp, mid)[1] > 0:
            lo = mid
        else:
            hi = mid
    xm = 0.5 * (lo + hi) if 0 < k < len(xs) - 1 else xs[k]
    return float(beta_of_xi(pp, xm)[0]), float(xm)


def softening_modulus(params: EhlersParams, pressure: float | None = None) -> float:
    """Hardening modulus H = -dF/dxi = 3 p beta'(xi) [N/mm^2 per unit xi] at its steepest
    after the peak of beta(xi), at the mean pressure `pressure` (default p0; I = -3 p).
    Negative: softening (0 without a softening term). For a band-width study with l > 0
    the ratio |H| / mu sets how brittle the response is."""
    pp = params.pack()
    p = params.p0 if pressure is None else pressure
    _, xm = beta_peak(params)
    xs = xm + np.concatenate([[0.0], np.geomspace(1e-8, 1e3, 2000)])
    slope = min(beta_of_xi(pp, x)[1] for x in xs)
    return float(3.0 * p * slope) if slope < 0 else 0.0
