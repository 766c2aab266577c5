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

Storage (struct of arrays, one slot per neighbour-list pair, see neighbours.py):
  state (M,) uint8   0 no contact, 1 stick, 2 slip (1 for a frictionless contact)
  xi (M, D)          tangential spring (empty when friction is off)
  diss (M,)          frictional work of the current contact
  fdp (M,)           dashpot part of the normal force at the last step (for its work)
  fj (M, D), tqj (M, R)   force and moment on the second particle, last step
and per particle and wall the same arrays with shape (N, W, ...). The frictional and dashpot
work of all contacts is accumulated per particle (the row owner), work (N, 2), so a list
rebuild has nothing to carry for the energy balance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .integrator import CHUNK, flat

# LLVM fast-math flags of the contact pass only: fused multiply-adds, reciprocals,
# reassociation, approximate functions, no signed zeros; NaN and inf keep their IEEE
# meaning (nnan/ninf are not set, so check_state still sees a diverged run). Every path
# (fused, hooks, any thread count) runs this one kernel: the bitwise tests still hold.
FASTMATH = {"contract", "arcp", "reassoc", "afn", "nsz"}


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

    def as_tuple(self):
        """Kernel parameters (E_n, E_t, D_n, mu0, mu, D_t, tsuji, c_damp)."""
        tsuji = self.damping == "restitution"
        return (float(self.E_n), float(self.E_t), 0.0 if tsuji else float(self.D_n),
                float(self.mu0), float(self.mu), 0.0 if tsuji else float(self.D_t),
                tsuji, self.damping_coefficient)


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
def chunk_contact_forces(DIM, c, x, v, om, radius, mass, gravity, has_gravity, prm, friction,
                         dt, update, nl, hist, walls, whist, force, torque, work, chunk_wf):
    """Forces and moments of the particles i of chunk c from their own slots (pairs
    (i, j > i) of the half list) and walls, plus gravity, into force/torque[i]; the work of
    those contacts into work[i] (frictional, dashpot), the chunk's wall forces into
    chunk_wf[c]. The second particle's share waits in the slot (fj, tqj) for the gather.
    DIM is a literal: each dimension is compiled on its own and 2-d code carries no third
    component. The arrays are unpacked once per chunk: unpacking the tuples per particle
    made the kernel 4x slower."""
    E_n, E_t, D_n, mu0, mu, D_t, tsuji, c_damp = prm
    row, nbr, wrow, wnbr, incoming = nl[0], nl[1], nl[4], nl[5], nl[6]
    state, xi, diss, fdp, fj, tqj = hist
    wp, wn, wv, wfr = walls
    wstate, wxi, wdiss, wfdp, wf = whist
    damping = D_n > 0.0 or tsuji
    R = 1 if DIM == 2 else 3
    n = radius.shape[0]
    for w in range(chunk_wf.shape[1]):
        for d in range(DIM):
            chunk_wf[c, w, d] = 0.0
    for k_ in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
        i = np.uint32(k_)  # unsigned: no negative-index wraparound
        g_t = D_t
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
            dx = xi0 - x[DIM * j]
            dy = xi1 - x[DIM * j + 1]
            d2 = dx * dx + dy * dy
            dz = 0.0
            if DIM == 3:
                dz = xi2 - x[DIM * j + 2]
                d2 += dz * dz
            rsum = ri + rj
            if d2 >= rsum * rsum:
                if state[s] != 0:  # contact lost: its history ends
                    state[s] = 0
                    diss[s] = 0.0
                    if damping:
                        fdp[s] = 0.0
                    if friction:
                        for k in range(DIM):
                            xi[DIM * s + k] = 0.0
                continue
            vi0, vi1, vi2, wi0, wi1, wi2 = particle_velocity(DIM, i, v, om)
            dist = math.sqrt(d2)
            inv = 1.0 / dist
            nx = dx * inv
            ny = dy * inv
            nz = dz * inv
            delta = rsum - dist
            ai = ri - 0.5 * delta  # branch lengths to the middle of the overlap
            aj = rj - 0.5 * delta
            rstar = ri * rj / rsum
            # relative velocity of the contact point, v_rel = dv - (ai w_i + aj w_j) x n
            if DIM == 3:
                W0 = ai * wi0 + aj * om[R * j]
                W1 = ai * wi1 + aj * om[R * j + 1]
                W2 = ai * wi2 + aj * om[R * j + 2]
                vr0 = vi0 - v[DIM * j] - (W1 * nz - W2 * ny)
                vr1 = vi1 - v[DIM * j + 1] - (W2 * nx - W0 * nz)
                vr2 = vi2 - v[DIM * j + 2] - (W0 * ny - W1 * nx)
                vn = vr0 * nx + vr1 * ny + vr2 * nz
            else:
                W2 = ai * wi0 + aj * om[R * j]
                vr0 = vi0 - v[DIM * j] + W2 * ny
                vr1 = vi1 - v[DIM * j + 1] - W2 * nx
                vr2 = 0.0
                vn = vr0 * nx + vr1 * ny
            if tsuji:
                mj = mass[j]
                mstar = mi * mj / (mi + mj)
                f_n, f_s = tsuji_normal_force(E_n, c_damp, rstar, mstar, delta, -vn)
                g_t = c_damp * math.sqrt(E_t * mstar)
            else:
                f_n, f_s = hertz_normal_force(E_n, D_n, rstar, delta, -vn)
            if damping and update:
                # dashpot work with the trapezoid of the forces at both ends of the drift,
                # which is exactly the work velocity Verlet does
                fd = f_n - f_s
                wdamp += 0.5 * (fdp[s] + fd) * (-vn) * dt
                fdp[s] = fd
            ft0 = 0.0
            ft1 = 0.0
            ft2 = 0.0
            st = 1
            if friction:
                x2 = xi[DIM * s + 2] if DIM == 3 else 0.0
                x0, x1, x2, ft0, ft1, ft2, st, wk, wd = tangential_spring_force(
                    xi[DIM * s], xi[DIM * s + 1], x2, nx, ny, nz, vr0 - vn * nx, vr1 - vn * ny,
                    vr2 - vn * nz, f_n, E_t, g_t, mu0, mu, dt, update, state[s])
                if update:
                    xi[DIM * s] = x0
                    xi[DIM * s + 1] = x1
                    if DIM == 3:
                        xi[DIM * s + 2] = x2
                    if wk != 0.0:
                        diss[s] += wk
                        wfric += wk
                    wdamp += wd
            state[s] = st
            incoming[j] = 1  # other threads may write the same 1 (benign)
            f0 = f_n * nx + ft0
            f1 = f_n * ny + ft1
            fx += f0
            fy += f1
            fj[DIM * s] = -f0
            fj[DIM * s + 1] = -f1
            if DIM == 3:
                f2 = f_n * nz + ft2
                fz += f2
                fj[DIM * s + 2] = -f2
                c0 = ny * ft2 - nz * ft1  # n x f_t; l_i = -ai n, l_j = +aj n
                c1 = nz * ft0 - nx * ft2
                c2 = nx * ft1 - ny * ft0
                tx -= ai * c0
                ty -= ai * c1
                tz -= ai * c2
                tqj[R * s] = -aj * c0
                tqj[R * s + 1] = -aj * c1
                tqj[R * s + 2] = -aj * c2
            else:
                c2 = nx * ft1 - ny * ft0
                tx -= ai * c2
                tqj[R * s] = -aj * c2
        # --- walls: a sphere of infinite radius (r* = r_i, m* = m_i, lever r_i - delta/2)
        for q in range(wrow[i], wrow[i + 1]):
            w = wnbr[q]
            h = (xi0 - wp[w, 0]) * wn[w, 0] + (xi1 - wp[w, 1]) * wn[w, 1]
            if DIM == 3:
                h += (xi2 - wp[w, 2]) * wn[w, 2]
            delta = ri - h
            if delta <= 0.0:
                if wstate[i, w] != 0:
                    wstate[i, w] = 0
                    wdiss[i, w] = 0.0
                    if damping:
                        wfdp[i, w] = 0.0
                    if friction:
                        for k in range(DIM):
                            wxi[i, w, k] = 0.0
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
                vr0 = vi0 - wv[w, 0] - (W1 * nz - W2 * ny)
                vr1 = vi1 - wv[w, 1] - (W2 * nx - W0 * nz)
                vr2 = vi2 - wv[w, 2] - (W0 * ny - W1 * nx)
                vn = vr0 * nx + vr1 * ny + vr2 * nz
            else:
                W2 = ai * wi0
                vr0 = vi0 - wv[w, 0] + W2 * ny
                vr1 = vi1 - wv[w, 1] - W2 * nx
                vr2 = 0.0
                vn = vr0 * nx + vr1 * ny
            if tsuji:
                f_n, f_s = tsuji_normal_force(E_n, c_damp, ri, mi, delta, -vn)
                g_t = c_damp * math.sqrt(E_t * mi)
            else:
                f_n, f_s = hertz_normal_force(E_n, D_n, ri, delta, -vn)
            if damping and update:
                fd = f_n - f_s
                wdamp += 0.5 * (wfdp[i, w] + fd) * (-vn) * dt
                wfdp[i, w] = fd
            ft0 = 0.0
            ft1 = 0.0
            ft2 = 0.0
            st = 1
            fw = wfr[w]  # the wall's factor on mu0, mu; 0: smooth, no tangential force
            if friction and fw > 0.0:
                x2 = wxi[i, w, 2] if DIM == 3 else 0.0
                x0, x1, x2, ft0, ft1, ft2, st, wk, wd = tangential_spring_force(
                    wxi[i, w, 0], wxi[i, w, 1], x2, nx, ny, nz, vr0 - vn * nx, vr1 - vn * ny,
                    vr2 - vn * nz, f_n, E_t, g_t, fw * mu0, fw * mu, dt, update,
                    wstate[i, w])
                if update:
                    wxi[i, w, 0] = x0
                    wxi[i, w, 1] = x1
                    if DIM == 3:
                        wxi[i, w, 2] = x2
                    if wk != 0.0:
                        wdiss[i, w] += wk
                        wfric += wk
                    wdamp += wd
            wstate[i, w] = st
            f0 = f_n * nx + ft0
            f1 = f_n * ny + ft1
            fx += f0
            fy += f1
            wf[i, w, 0] = f0
            wf[i, w, 1] = f1
            chunk_wf[c, w, 0] += f0
            chunk_wf[c, w, 1] += f1
            if DIM == 3:
                f2 = f_n * nz + ft2
                fz += f2
                wf[i, w, 2] = f2
                chunk_wf[c, w, 2] += f2
                c0 = ny * ft2 - nz * ft1  # n x f_t; l_i = -ai n
                c1 = nz * ft0 - nx * ft2
                c2 = nx * ft1 - ny * ft0
                tx -= ai * c0
                ty -= ai * c1
                tz -= ai * c2
            else:
                c2 = nx * ft1 - ny * ft0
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
def _contact_forces_all(DIM, x, v, om, radius, mass, gravity, has_gravity, prm, friction, dt,
                        update, nl, hist, walls, whist, force, torque, work, chunk_wf):
    """Threaded pass: every particle's own row; second-particle shares stay in the slots.
    The (N, D) arrays are passed on as flat views (flat())."""
    state, xi, diss, fdp, fj, tqj = hist
    flat_hist = (state, flat(xi), diss, fdp, flat(fj), flat(tqj))
    xf, vf, omf, ff, tf, wkf = flat(x), flat(v), flat(om), flat(force), flat(torque), flat(work)
    for c in prange(chunk_wf.shape[0]):
        chunk_contact_forces(DIM, c, xf, vf, omf, radius, mass, gravity, has_gravity, prm,
                             friction, dt, update, nl, flat_hist, walls, whist, ff, tf, wkf,
                             chunk_wf)


@njit(cache=True, error_model="numpy", parallel=True, fastmath=FASTMATH)
def _contact_forces_3d(x, v, om, radius, mass, gravity, has_gravity, prm, friction, dt,
                       update, nl, hist, walls, whist, force, torque, work, chunk_wf):
    _contact_forces_all(3, x, v, om, radius, mass, gravity, has_gravity, prm, friction, dt,
                        update, nl, hist, walls, whist, force, torque, work, chunk_wf)


@njit(cache=True, error_model="numpy", parallel=True, fastmath=FASTMATH)
def _contact_forces_2d(x, v, om, radius, mass, gravity, has_gravity, prm, friction, dt,
                       update, nl, hist, walls, whist, force, torque, work, chunk_wf):
    _contact_forces_all(2, x, v, om, radius, mass, gravity, has_gravity, prm, friction, dt,
                        update, nl, hist, walls, whist, force, torque, work, chunk_wf)


@njit(cache=True, error_model="numpy")
def particle_contact_forces(x, v, om, radius, mass, gravity, has_gravity, prm, friction,
                            dt, update, nl, hist, walls, whist, force, torque, work,
                            chunk_wf):
    """Pass over all particles' own slots and walls (second-particle shares into the slots,
    gathered by integrator.gather_kicks). update=False evaluates forces without advancing
    the contact history."""
    a = (x, v, om, radius, mass, gravity, has_gravity, prm, friction, dt, update, nl, hist,
         walls, whist, force, torque, work, chunk_wf)
    if x.shape[1] == 3:
        _contact_forces_3d(*a)
    else:
        _contact_forces_2d(*a)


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
def contact_elastic_energy(x, radius, nbr_first, nbr, state, xi, wp, wn, wstate, wxi, E_n,
                           E_t, friction):
    """Hertz energy of every open contact plus 0.5 E_t |xi|^2 of its tangential spring."""
    e = 0.0
    dim = x.shape[1]
    for s in range(nbr.shape[0]):
        if state[s] == 0:
            continue
        i = nbr_first[s]
        j = nbr[s]
        d2 = 0.0
        for k in range(dim):
            d2 += (x[i, k] - x[j, k]) ** 2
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


def empty_history(m: int, dim: int, friction: bool):
    """Slot arrays of m pair slots (tuple order used by the kernels): state, xi, diss,
    fdp, fj, tqj."""
    rdim = 1 if dim == 2 else 3
    return (np.zeros(m, np.uint8), np.zeros((m if friction else 0, dim)), np.zeros(m),
            np.zeros(m), np.zeros((m, dim)), np.zeros((m, rdim)))


def empty_wall_history(n: int, nw: int, dim: int, friction: bool):
    """Per particle and wall: state, xi, diss, fdp, f."""
    return (np.zeros((n, nw), np.uint8), np.zeros((n if friction else 0, nw, dim)),
            np.zeros((n, nw)), np.zeros((n, nw)), np.zeros((n, nw, dim)))
