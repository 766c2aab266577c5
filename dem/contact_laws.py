"""Contact laws of the paper (eqs. 2-7) and their evaluation over all contacts.

Per contact between particles i and j (a wall has infinite radius, r* = r_i):
  overlap   delta = <r_i + r_j - |x_i - x_j|>, n from j to i, r* = r_i r_j/(r_i + r_j)  (2)
  normal    f_n = (4/3) E_n sqrt(r*) delta^{3/2} + D_n d(delta)/dt, clamped >= 0        (4)
  tangent   trial f_t = -E_t xi, xi the accumulated tangential displacement of the
            contact point, rotated into the current tangent plane every step        (7)
  Coulomb   stick while |f_t| <= mu0 f_n (6); on sliding the trial force is scaled back
            to mu f_n (return mapping, (5)) and xi reset to -f_t/E_t. A sliding contact
            keeps the cap mu f_n while its trial force exceeds it and sticks again below
            it (static mu0 >= kinetic mu, no stick-slip chatter). docs/design.md §3.
Contact point: the middle of the overlap, x_i - (r_i - delta/2) n, for pairs and walls (a
wall is the limit r_j -> inf of a pair, whose lever r_i - delta/2 this is; LAMMPS's
wall/gran uses r_i). Moments l_c x f_c. At wall w the
friction coefficients are walls.friction[w] x (mu0, mu); a factor 0 (smooth wall) skips the
tangential law there (no force, no history, no tangential dashpot).

Optional terms that are not in the paper, off by default (nothing extra is computed then),
for comparisons with LIGGGHTS/LAMMPS (the peer scene of docs/performance.md):
  D_t > 0                  tangential dashpot, trial f_t = -E_t xi - D_t v_t;
  damping="restitution"    the Tsuji/LIGGGHTS damping of a restitution coefficient e:
                           gamma_n = 2 sqrt(5/6)|beta| sqrt(S_n m*), S_n = 2 E_n a,
                           a = sqrt(r* delta), beta = ln e/sqrt(ln^2 e + pi^2); the total
                           normal force is NOT clamped; tangential dashpot
                           gamma_t = 2 sqrt(5/6)|beta| sqrt(E_t m*) (linear k_t = E_t);
                           m* = m_i m_j/(m_i + m_j), m_i on a wall. D_n, D_t are unused.
With a dashpot the return map leaves xi such that -E_t xi - g_t v_t is the capped force
(LAMMPS `granular`); the Coulomb cap is mu |f_n|.

Friction off (mu0 == mu == 0): no tangential history is allocated or updated.

Storage (structs of arrays): PairHistory, one slot per pair of the half neighbour list
(neighbours.py), and WallHistory per particle and wall. The frictional and dashpot work of
all contacts is accumulated per particle (the row owner), work (N, 2), so a list rebuild
has nothing to carry for the energy balance.

Per contact, pairs and walls share the steps: overlap and normal (eq. 2), the velocity of
the contact point (contact_point_velocity), the law with its history (contact_law:
eqs. 4-7; end_contact when it opens) and the moments (n_cross); a wall is the pair with
r_j -> inf, v_j its velocity and omega_j = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from common.periodic import nearest_image

from .integrator import CHUNK, ParticleArrays, Resultants, flat

# LLVM fast-math flags of the contact pass only: fused multiply-adds, reciprocals,
# reassociation, approximate functions, no signed zeros; NaN and inf keep their IEEE
# meaning (nnan/ninf are not set, so check_state still sees a diverged run). Every path
# (fused, hooks, any thread count) runs this one kernel: the bitwise tests still hold.
FASTMATH = {"contract", "arcp", "reassoc", "afn", "nsz"}


class LawParams(NamedTuple):
    """ContactParams as the kernels read it (ContactParams.kernel_params())."""

    E_n: float
    E_t: float
    D_n: float  # 0 with damping="restitution"
    mu0: float
    mu: float
    D_t: float  # 0 with damping="restitution"
    tsuji: bool  # damping="restitution"
    c_damp: float  # 2 sqrt(5/6)|beta| of the restitution model
    friction: bool  # mu0 > 0 or mu > 0: the tangential law and its history


class PassSettings(NamedTuple):
    """What a force pass needs besides the arrays."""

    gravity: np.ndarray  # (D,) mm/s^2
    has_gravity: bool
    dt: float
    update: bool  # advance the contact history (False: evaluate the forces only)


class PairHistory(NamedTuple):
    """Contact history in the M slots of the half neighbour list (neighbours.py)."""

    state: np.ndarray  # (M,) uint8: 0 no contact, 1 stick, 2 slip
    xi: np.ndarray  # (M, D) tangential spring; (0, D) without friction
    diss: np.ndarray  # (M,) frictional work of the current contact
    fdp: np.ndarray  # (M,) dashpot part of the normal force at the last step
    fj: np.ndarray  # (M, D) force on the second particle, last step (for the gather)
    tqj: np.ndarray  # (M, R) moment on the second particle, last step


class WallHistory(NamedTuple):
    """The same per particle and wall; f is the force on the particle."""

    state: np.ndarray  # (N, W) uint8
    xi: np.ndarray  # (N, W, D); (0, W, D) without friction
    diss: np.ndarray  # (N, W)
    fdp: np.ndarray  # (N, W)
    f: np.ndarray  # (N, W, D)


@dataclass(frozen=True)
class ContactParams:
    """Table 1 of the paper (mm, N, s, t), plus the optional damping terms above."""

    E_n: float = 1.0e4  # N/mm^2, Hertz contact modulus (used as E* in eq. 4)
    E_t: float = 1.0e2  # N/mm, tangential spring
    D_n: float = 1.0e2  # N s/mm, normal dashpot
    mu0: float = 0.8  # static (sticking) friction coefficient
    mu: float = 0.6  # kinetic (sliding) friction coefficient
    D_t: float = 0.0  # N s/mm, tangential dashpot (not in the paper)
    damping: str = "paper"  # "paper" (D_n, D_t, f_n >= 0) or "restitution" (from e)
    restitution: float = 0.5  # e of damping="restitution"

    def __post_init__(self):
        for name in ("E_n", "E_t", "D_n", "mu0", "mu", "D_t"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val >= 0):
                raise ValueError(f"ContactParams.{name} = {val!r}; allowed: finite >= 0")
        if self.E_n <= 0:
            raise ValueError(f"ContactParams.E_n = {self.E_n!r}; allowed: > 0")
        if self.mu0 < self.mu:
            raise ValueError(f"ContactParams.mu0 = {self.mu0!r}; allowed: >= mu = {self.mu!r}")
        if self.friction and self.E_t <= 0:
            raise ValueError(f"ContactParams.E_t = {self.E_t!r}; allowed: > 0 with friction")
        if self.damping not in ("paper", "restitution"):
            raise ValueError(f"ContactParams.damping = {self.damping!r}; allowed: 'paper', "
                             "'restitution'")
        if not 0.0 < self.restitution <= 1.0:
            raise ValueError(f"ContactParams.restitution = {self.restitution!r}; allowed: "
                             "(0, 1]")

    @property
    def friction(self) -> bool:
        return self.mu0 > 0.0 or self.mu > 0.0

    @property
    def damping_coefficient(self) -> float:
        """2 sqrt(5/6)|beta| of the restitution model (0 for the paper's damping)."""
        if self.damping != "restitution":
            return 0.0
        le = math.log(self.restitution)
        return 2.0 * math.sqrt(5.0 / 6.0) * abs(le) / math.sqrt(le * le + math.pi**2)

    def kernel_params(self) -> LawParams:
        """The kernels' parameters (the restitution model uses no D_n, D_t)."""
        tsuji = self.damping == "restitution"
        return LawParams(float(self.E_n), float(self.E_t), 0.0 if tsuji else float(self.D_n),
                         float(self.mu0), float(self.mu), 0.0 if tsuji else float(self.D_t),
                         tsuji, self.damping_coefficient, self.friction)


@njit(cache=True, error_model="numpy", inline="always")
def hertz_normal_force(E_n, D_n, rstar, delta, delta_dot):
    """Eq. (4): returns (f_n clamped >= 0, elastic part f_s)."""
    f_s = (4.0 / 3.0) * E_n * math.sqrt(rstar * delta) * delta
    f_n = f_s + D_n * delta_dot
    if f_n < 0.0:
        f_n = 0.0
    return f_n, f_s


@njit(cache=True, error_model="numpy", inline="always")
def tsuji_normal_force(E_n, c_damp, rstar, mstar, delta, delta_dot):
    """Hertz spring with the restitution (Tsuji/LIGGGHTS) dashpot gamma_n = c sqrt(S_n m*),
    S_n = 2 E_n a, a = sqrt(r* delta), c = 2 sqrt(5/6)|beta|; not clamped (as the peers).
    Returns (f_n, elastic part f_s)."""
    a = math.sqrt(rstar * delta)
    f_s = (4.0 / 3.0) * E_n * a * delta
    return f_s + c_damp * math.sqrt(2.0 * E_n * a * mstar) * delta_dot, f_s


@njit(cache=True, error_model="numpy")
def hertz_energy(E_n, rstar, delta):
    """Elastic energy of the Hertz spring, integral of (4/3) E_n sqrt(r*) delta^{3/2}."""
    return (8.0 / 15.0) * E_n * math.sqrt(rstar * delta) * delta * delta


@njit(cache=True, error_model="numpy", inline="always")
def coulomb_return_map(ft_trial2, f_n, mu0, mu, state):
    """Eqs. (5)-(6) with mu0/mu hysteresis, on the squared trial force |f_t|^2 (cap on |f_n|:
    the restitution model's normal force may pull). Returns (scale of the trial force, new
    state, |f_t trial| when sliding)."""
    fa = abs(f_n)
    cap = mu * fa if state == 2 else mu0 * fa
    if ft_trial2 > cap * cap:
        ftn = math.sqrt(ft_trial2)
        return mu * fa / ftn, 2, ftn
    return 1.0, 1, 0.0


@njit(cache=True, error_model="numpy", inline="always")
def tangential_spring_force(x0, x1, x2, nx, ny, nz, vt0, vt1, vt2, f_n, E_t, g_t, mu0, mu,
                            dt, update, state):
    """Eq. (7): rotate xi into the current tangent plane keeping its length, add the slip
    increment v_t dt, trial f_t = -E_t xi (- g_t v_t with the optional dashpot),
    return-map (eqs. 5-6; on sliding xi is reset so that -E_t xi - g_t v_t is the capped
    force). Returns the new xi, f_t, state, frictional and dashpot work."""
    xn = x0 * nx + x1 * ny + x2 * nz
    if xn != 0.0:
        old2 = x0 * x0 + x1 * x1 + x2 * x2
        x0 -= xn * nx
        x1 -= xn * ny
        x2 -= xn * nz
        new2 = x0 * x0 + x1 * x1 + x2 * x2
        if new2 > 0.0:
            q = old2 / new2 - 1.0
            # the normal turns by ~1e-6 rad per step: sqrt(1 + q) by its series (exact to
            # round-off for |q| < 1e-6), one square root less per contact
            sc = 1.0 + q * (0.5 - 0.125 * q) if q < 1e-6 else math.sqrt(1.0 + q)
            x0 *= sc
            x1 *= sc
            x2 *= sc
    if update:
        x0 += vt0 * dt
        x1 += vt1 * dt
        x2 += vt2 * dt
    ft0 = -E_t * x0
    ft1 = -E_t * x1
    ft2 = -E_t * x2
    wd = 0.0
    if g_t > 0.0:
        ft0 -= g_t * vt0
        ft1 -= g_t * vt1
        ft2 -= g_t * vt2
        if update:
            wd = g_t * (vt0 * vt0 + vt1 * vt1 + vt2 * vt2) * dt
    scale, st, ftn = coulomb_return_map(ft0 * ft0 + ft1 * ft1 + ft2 * ft2, f_n, mu0, mu,
                                        state)
    work = 0.0
    if st == 2:
        ft0 *= scale
        ft1 *= scale
        ft2 *= scale
        # plastic work: cap force times the slip removed from the spring
        cap = mu * abs(f_n)
        work = cap * (ftn - cap) / E_t
        x0 = -(ft0 + g_t * vt0) / E_t
        x1 = -(ft1 + g_t * vt1) / E_t
        x2 = -(ft2 + g_t * vt2) / E_t
    return x0, x1, x2, ft0, ft1, ft2, st, work, wd


@njit(cache=True, error_model="numpy", inline="always")
def particle_velocity(DIM, i, v, om):
    """v_i and omega_i from the flat arrays (2-d: omega about e3 as the first component).
    Read per contact, not per particle: most particles of a loose packing have no contact,
    and the six values held across the pair loop were spilled to the stack (3 % of a loose
    step, measured)."""
    R = 1 if DIM == 2 else 3
    return (v[DIM * i], v[DIM * i + 1], v[DIM * i + 2] if DIM == 3 else 0.0,
            om[R * i], om[R * i + 1] if DIM == 3 else 0.0, om[R * i + 2] if DIM == 3 else 0.0)


@njit(cache=True, error_model="numpy", inline="always")
def contact_point_velocity(DIM, dv0, dv1, dv2, W0, W1, W2, nx, ny, nz):
    """Velocity of the contact point of i relative to its partner's, v_rel = dv - W x n,
    with dv = v_i - v_j and W = a_i w_i + a_j w_j (the levers a; 2-d: W = W2 e3).
    Returns v_rel and v_n = v_rel . n; the overlap grows at -v_n (eq. 4's delta dot)."""
    if DIM == 3:
        vr0 = dv0 - (W1 * nz - W2 * ny)
        vr1 = dv1 - (W2 * nx - W0 * nz)
        vr2 = dv2 - (W0 * ny - W1 * nx)
        return vr0, vr1, vr2, vr0 * nx + vr1 * ny + vr2 * nz
    vr0 = dv0 + W2 * ny
    vr1 = dv1 - W2 * nx
    return vr0, vr1, 0.0, vr0 * nx + vr1 * ny


@njit(cache=True, error_model="numpy", inline="always")
def contact_law(WALL, DIM, law, step, geometry, v_rel, mi, mass, j, wfr, w, k, state, xi, diss,
                fdp, work):
    """The law of one contact, pair or wall (WALL, a literal): the normal force (eq. 4, or
    the restitution model), the dashpot work and, with friction, the tangential spring and
    its return map (eqs. 5-7), with the history of slot k of the flat arrays state, xi,
    diss, fdp updated. step = (dt, update, damping); geometry = (r*, delta, n);
    v_rel = (v_rel, v_n) of contact_point_velocity; m* = m_i m_j/(m_i + m_j) with
    m_j = mass[j] (a wall: m_i); the friction coefficients wfr[w] x (mu0, mu) at a wall;
    work = the particle's (frictional, dashpot) work sums. Returns (f_n, f_t, work sums).
    The operations keep the order the fast-math build was tuned and checked in with: its
    re-association follows the order of the loads, and so do the bits."""
    E_n, E_t, D_n, mu0, mu, D_t, tsuji, c_damp, friction = law
    dt, update, damping = step
    rstar, delta, nx, ny, nz = geometry
    vr0, vr1, vr2, vn = v_rel
    wfric, wdamp = work
    g_t = D_t
    if tsuji:
        if WALL:
            mstar = mi
        else:
            mj = mass[j]
            mstar = mi * mj / (mi + mj)
        f_n, f_s = tsuji_normal_force(E_n, c_damp, rstar, mstar, delta, -vn)
        g_t = c_damp * math.sqrt(E_t * mstar)
    else:
        f_n, f_s = hertz_normal_force(E_n, D_n, rstar, delta, -vn)
    if damping and update:
        # dashpot work with the trapezoid of the forces at both ends of the drift, which is
        # exactly the work velocity Verlet does
        fd = f_n - f_s
        wdamp += 0.5 * (fdp[k] + fd) * (-vn) * dt
        fdp[k] = fd
    ft0 = 0.0
    ft1 = 0.0
    ft2 = 0.0
    st = 1
    fw = wfr[w] if WALL else 1.0  # the wall's factor on mu0, mu; 0: smooth, no tangential
    if friction and fw > 0.0:
        x2 = xi[DIM * k + 2] if DIM == 3 else 0.0
        x0, x1, x2, ft0, ft1, ft2, st, wk, wd = tangential_spring_force(
            xi[DIM * k], xi[DIM * k + 1], x2, nx, ny, nz, vr0 - vn * nx, vr1 - vn * ny,
            vr2 - vn * nz, f_n, E_t, g_t, fw * mu0, fw * mu, dt, update, state[k])
        if update:
            xi[DIM * k] = x0
            xi[DIM * k + 1] = x1
            if DIM == 3:
                xi[DIM * k + 2] = x2
            if wk != 0.0:
                diss[k] += wk
                wfric += wk
            wdamp += wd
    state[k] = st
    return f_n, ft0, ft1, ft2, wfric, wdamp


@njit(cache=True, error_model="numpy", inline="always")
def end_contact(DIM, k, state, xi, diss, fdp, damping, friction):
    """A contact that opens loses its history (the particle's work sums keep its work)."""
    if state[k] != 0:
        state[k] = 0
        diss[k] = 0.0
        if damping:
            fdp[k] = 0.0
        if friction:
            for d in range(DIM):
                xi[DIM * k + d] = 0.0


@njit(cache=True, error_model="numpy", inline="always")
def n_cross(DIM, nx, ny, nz, ft0, ft1, ft2):
    """n x f_t, the moment of f_t about the centre per unit lever (l = -a n)."""
    if DIM == 3:
        return ny * ft2 - nz * ft1, nz * ft0 - nx * ft2, nx * ft1 - ny * ft0
    return 0.0, 0.0, nx * ft1 - ny * ft0


@njit(cache=True, error_model="numpy", inline="always")
def chunk_contact_forces(DIM, PERIODIC, c, p, law, fp, nl, hist, walls, whist, out, chunk_wf,
                         period):
    """Forces and moments of the particles i of chunk c from their own slots (pairs
    (i, j > i) of the half list) and walls, plus gravity, into out.force/torque[i]; the
    work of those contacts into out.work[i] (frictional, dashpot), the chunk's wall forces
    into chunk_wf[c]. The second particle's share waits in the slot (fj, tqj) for the
    gather. Flat arrays (flat()): element (i, d) at D i + d. DIM and PERIODIC are literals:
    each dimension is compiled on its own, 2-d code carries no third component, and only a
    periodic box (period: its lengths, 0 along open axes) takes nearest images. The arrays
    are unpacked once per chunk: unpacking them per particle made the kernel 4x slower."""
    x, v, om, radius, mass = p.x, p.v, p.omega, p.radius, p.mass
    force, torque, work = out.force, out.torque, out.work
    friction = law.friction
    row, nbr, wrow, wnbr, incoming = nl.row, nl.nbr, nl.wrow, nl.wnbr, nl.incoming
    state, xi, diss, fdp, fj, tqj = (hist.state, hist.xi, hist.diss, hist.fdp, hist.fj,
                                     hist.tqj)
    wstate, wxi, wdiss, wfdp, wf = whist.state, whist.xi, whist.diss, whist.fdp, whist.f
    wp, wn, wv, wfr = walls.point, walls.normal, walls.velocity, walls.friction
    gravity, has_gravity, dt, update = fp
    damping = law.D_n > 0.0 or law.tsuji
    step = (dt, update, damping)
    R = 1 if DIM == 2 else 3
    n = radius.shape[0]
    nw = chunk_wf.shape[1]
    for w in range(nw):
        for d in range(DIM):
            chunk_wf[c, w, d] = 0.0
    for k_ in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
        i = np.uint32(k_)  # unsigned: no negative-index wraparound
        ri = radius[i]
        mi = mass[i]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        tx = 0.0
        ty = 0.0
        tz = 0.0
        wfric = 0.0
        wdamp = 0.0
        if has_gravity:
            fx = mi * gravity[0]
            fy = mi * gravity[1]
            if DIM == 3:
                fz = mi * gravity[2]
        xi0 = x[DIM * i]
        xi1 = x[DIM * i + 1]
        xi2 = x[DIM * i + 2] if DIM == 3 else 0.0
        # --- particle pairs (i, j), j > i, in this row of the half list
        for s in range(row[i], row[i + 1]):
            j = nbr[s]
            rj = radius[j]
            # overlap and normal, eq. (2)
            dx = xi0 - x[DIM * j]
            dy = xi1 - x[DIM * j + 1]
            if PERIODIC:
                dx = nearest_image(dx, period[0])
                dy = nearest_image(dy, period[1])
            d2 = dx * dx + dy * dy
            dz = 0.0
            if DIM == 3:
                dz = xi2 - x[DIM * j + 2]
                if PERIODIC:
                    dz = nearest_image(dz, period[2])
                d2 += dz * dz
            rsum = ri + rj
            if d2 >= rsum * rsum:
                end_contact(DIM, s, state, xi, diss, fdp, damping, friction)
                continue
            vi0, vi1, vi2, wi0, wi1, wi2 = particle_velocity(DIM, i, v, om)
            dist = math.sqrt(d2)
            inv = 1.0 / dist
            nx = dx * inv
            ny = dy * inv
            nz = dz * inv
            delta = rsum - dist
            ai = ri - 0.5 * delta  # levers to the middle of the overlap
            aj = rj - 0.5 * delta
            rstar = ri * rj / rsum
            if DIM == 3:
                W0 = ai * wi0 + aj * om[R * j]
                W1 = ai * wi1 + aj * om[R * j + 1]
                W2 = ai * wi2 + aj * om[R * j + 2]
            else:
                W0 = 0.0
                W1 = 0.0
                W2 = ai * wi0 + aj * om[R * j]
            v_rel = contact_point_velocity(
                DIM, vi0 - v[DIM * j], vi1 - v[DIM * j + 1],
                vi2 - v[DIM * j + 2] if DIM == 3 else 0.0, W0, W1, W2, nx, ny, nz)
            f_n, ft0, ft1, ft2, wfric, wdamp = contact_law(
                False, DIM, law, step, (rstar, delta, nx, ny, nz), v_rel, mi, mass, j, wfr, 0,
                s, state, xi, diss, fdp, (wfric, wdamp))
            incoming[j] = 1  # other threads may write the same 1 (benign)
            # force on i, its opposite on j; moments l x f_t with l_i = -ai n, l_j = +aj n
            f0 = f_n * nx + ft0
            f1 = f_n * ny + ft1
            fx += f0
            fy += f1
            fj[DIM * s] = -f0
            fj[DIM * s + 1] = -f1
            c0, c1, c2 = n_cross(DIM, nx, ny, nz, ft0, ft1, ft2)
            if DIM == 3:
                f2 = f_n * nz + ft2
                fz += f2
                fj[DIM * s + 2] = -f2
                tx -= ai * c0
                ty -= ai * c1
                tz -= ai * c2
                tqj[R * s] = -aj * c0
                tqj[R * s + 1] = -aj * c1
                tqj[R * s + 2] = -aj * c2
            else:
                tx -= ai * c2
                tqj[R * s] = -aj * c2
        # --- walls: spheres of infinite radius (r* = r_i, m* = m_i, lever r_i - delta/2)
        for q in range(wrow[i], wrow[i + 1]):
            w = wnbr[q]
            k = i * nw + w  # the (particle, wall) slot of the flat wall history
            h = (xi0 - wp[w, 0]) * wn[w, 0] + (xi1 - wp[w, 1]) * wn[w, 1]
            if DIM == 3:
                h += (xi2 - wp[w, 2]) * wn[w, 2]
            delta = ri - h
            if delta <= 0.0:
                end_contact(DIM, k, wstate, wxi, wdiss, wfdp, damping, friction)
                continue
            vi0, vi1, vi2, wi0, wi1, wi2 = particle_velocity(DIM, i, v, om)
            nx = wn[w, 0]
            ny = wn[w, 1]
            nz = wn[w, 2] if DIM == 3 else 0.0
            ai = ri - 0.5 * delta  # the middle of the overlap: a pair's lever as r_j -> inf
            if DIM == 3:
                W0 = ai * wi0
                W1 = ai * wi1
                W2 = ai * wi2
            else:
                W0 = 0.0
                W1 = 0.0
                W2 = ai * wi0
            v_rel = contact_point_velocity(
                DIM, vi0 - wv[w, 0], vi1 - wv[w, 1], vi2 - wv[w, 2] if DIM == 3 else 0.0, W0,
                W1, W2, nx, ny, nz)
            f_n, ft0, ft1, ft2, wfric, wdamp = contact_law(
                True, DIM, law, step, (ri, delta, nx, ny, nz), v_rel, mi, mass, i, wfr, w, k,
                wstate, wxi, wdiss, wfdp, (wfric, wdamp))
            f0 = f_n * nx + ft0
            f1 = f_n * ny + ft1
            fx += f0
            fy += f1
            wf[DIM * k] = f0
            wf[DIM * k + 1] = f1
            chunk_wf[c, w, 0] += f0
            chunk_wf[c, w, 1] += f1
            c0, c1, c2 = n_cross(DIM, nx, ny, nz, ft0, ft1, ft2)
            if DIM == 3:
                f2 = f_n * nz + ft2
                fz += f2
                wf[DIM * k + 2] = f2
                chunk_wf[c, w, 2] += f2
                tx -= ai * c0
                ty -= ai * c1
                tz -= ai * c2
            else:
                tx -= ai * c2
        force[DIM * i] = fx
        force[DIM * i + 1] = fy
        torque[R * i] = tx
        if DIM == 3:
            force[DIM * i + 2] = fz
            torque[R * i + 1] = ty
            torque[R * i + 2] = tz
        if update:
            work[2 * i] += wfric
            work[2 * i + 1] += wdamp


@njit(cache=True, error_model="numpy", inline="always")
def _contact_forces_all(DIM, PERIODIC, p, law, fp, nl, hist, walls, whist, out, chunk_wf,
                        period):
    """Threaded pass: every particle's own row; second-particle shares stay in the slots.
    The arrays of the chunks are flat views (flat()), made here, outside the loop."""
    pf = ParticleArrays(flat(p.x), flat(p.v), flat(p.omega), p.phi, p.quat, p.mass,
                        p.inertia, p.radius)
    hf = PairHistory(hist.state, flat(hist.xi), hist.diss, hist.fdp, flat(hist.fj),
                     flat(hist.tqj))
    whf = WallHistory(flat(whist.state), flat(whist.xi), flat(whist.diss), flat(whist.fdp),
                      flat(whist.f))
    of = Resultants(flat(out.force), flat(out.torque), flat(out.work))
    for c in prange(chunk_wf.shape[0]):
        chunk_contact_forces(DIM, PERIODIC, c, pf, law, fp, nl, hf, walls, whf, of, chunk_wf,
                             period)


# The periodic build compiles only where a box is given: `period is None` is decided when
# numba compiles (the branch for the other type is pruned), and the literal PERIODIC lets
# LLVM drop the nearest-image code of the open build (the same bits as without it).
_NO_PERIOD = np.zeros(3)


@njit(cache=True, error_model="numpy", parallel=True, fastmath=FASTMATH)
def _contact_forces_3d(p, law, fp, nl, hist, walls, whist, out, chunk_wf, period):
    if period is None:
        _contact_forces_all(3, False, p, law, fp, nl, hist, walls, whist, out, chunk_wf,
                            _NO_PERIOD)
    else:
        _contact_forces_all(3, True, p, law, fp, nl, hist, walls, whist, out, chunk_wf,
                            period)


@njit(cache=True, error_model="numpy", parallel=True, fastmath=FASTMATH)
def _contact_forces_2d(p, law, fp, nl, hist, walls, whist, out, chunk_wf, period):
    if period is None:
        _contact_forces_all(2, False, p, law, fp, nl, hist, walls, whist, out, chunk_wf,
                            _NO_PERIOD)
    else:
        _contact_forces_all(2, True, p, law, fp, nl, hist, walls, whist, out, chunk_wf,
                            period)


@njit(cache=True, error_model="numpy")
def particle_contact_forces(p, law, fp, nl, hist, walls, whist, out, chunk_wf, period):
    """Pass over all particles' own slots and walls: the forces of the particles p
    (ParticleArrays) from the law (LawParams) under fp (PassSettings), over the pair list nl
    (PairList) with its history and the walls (WallPlanes) with theirs, into out
    (Resultants) and the per-chunk wall forces chunk_wf; the second-particle shares go into
    the slots, gathered by integrator.gather_kicks. fp.update=False evaluates forces
    without advancing the contact history. period: the box lengths of a periodic box (0
    along open axes), or None."""
    if p.x.shape[1] == 3:
        _contact_forces_3d(p, law, fp, nl, hist, walls, whist, out, chunk_wf, period)
    else:
        _contact_forces_2d(p, law, fp, nl, hist, walls, whist, out, chunk_wf, period)


@njit(cache=True, error_model="numpy")
def wall_reactions(chunk_wf, wv, dt, wall_force):
    """Force BY the particles ON each wall from the per-chunk sums of the force kernel;
    returns the work the moving walls did on the particles this step."""
    nw = wall_force.shape[0]
    dim = wall_force.shape[1]
    wall_force[:] = 0.0
    for c in range(chunk_wf.shape[0]):
        for w in range(nw):
            for d in range(dim):
                wall_force[w, d] -= chunk_wf[c, w, d]
    work = 0.0
    for w in range(nw):
        for d in range(dim):
            work -= wall_force[w, d] * wv[w, d] * dt
    return work


@njit(cache=True, error_model="numpy")
def contact_elastic_energy(x, radius, first, nbr, hist, walls, whist, law, period):
    """Hertz energy of every open contact plus 0.5 E_t |xi|^2 of its tangential spring
    (period: the box lengths, 0 along open axes)."""
    e = 0.0
    dim = x.shape[1]
    state, xi = hist.state, hist.xi
    wstate, wxi = whist.state, whist.xi
    wp, wn = walls.point, walls.normal
    E_n, E_t, friction = law.E_n, law.E_t, law.friction
    for s in range(nbr.shape[0]):
        if state[s] == 0:
            continue
        i = first[s]
        j = nbr[s]
        d2 = 0.0
        for k in range(dim):
            d2 += nearest_image(x[i, k] - x[j, k], period[k]) ** 2
        delta = radius[i] + radius[j] - math.sqrt(d2)
        if delta > 0.0:
            e += hertz_energy(E_n, radius[i] * radius[j] / (radius[i] + radius[j]), delta)
        if friction:
            for k in range(dim):
                e += 0.5 * E_t * xi[s, k] ** 2
    n, nw = wstate.shape
    for i in range(n):
        for w in range(nw):
            if wstate[i, w] == 0:
                continue
            h = 0.0
            for k in range(dim):
                h += (x[i, k] - wp[w, k]) * wn[w, k]
            delta = radius[i] - h
            if delta > 0.0:
                e += hertz_energy(E_n, radius[i], delta)
            if friction:
                for k in range(dim):
                    e += 0.5 * E_t * wxi[i, w, k] ** 2
    return e


def empty_history(m: int, dim: int, friction: bool) -> PairHistory:
    """The history of m pair slots, all contacts closed (xi empty without friction)."""
    rdim = 1 if dim == 2 else 3
    return PairHistory(np.zeros(m, np.uint8), np.zeros((m if friction else 0, dim)),
                       np.zeros(m), np.zeros(m), np.zeros((m, dim)), np.zeros((m, rdim)))


def empty_wall_history(n: int, nw: int, dim: int, friction: bool) -> WallHistory:
    """The history of n particles at nw walls, all contacts closed."""
    return WallHistory(np.zeros((n, nw), np.uint8), np.zeros((n if friction else 0, nw, dim)),
                       np.zeros((n, nw)), np.zeros((n, nw)), np.zeros((n, nw, dim)))
