"""Velocity Verlet for translation and rotation of spheres (paper eq. 1).

For spheres the gyroscopic term of eq. (1) vanishes, so omega obeys I d(omega)/dt = M.
A step: half kick (v, omega), drift (x), accumulate phi += omega dt (the small-increment
rotation vector docs/design.md §3 asks for), and in 3-d advance the orientation quaternion
q <- exp(omega dt/2) q where Particles.quat is tracked (visualisation only; a quarter of a
loose packing's step); then new forces, then the second half kick.
The dashpot acts on the half-step velocities, as in LAMMPS/LIGGGHTS nve/sphere.
The first half kick of a step (kick_drift) stores the kick factors hm = dt/2m and
hi = dt/2I of every particle, once per component ((N, D) and (N, R) arrays), and the
step's other kicks use them: two divisions per particle and step fewer, the same bits (a
step uses the masses it started with).
2-d: D = 2 translational and one rotational component (about e3); no 3-d work.

Loops run over fixed chunks of CHUNK particles so that every reduction (largest travel
since the last neighbour build, wall reactions) has an order independent of the number
of threads. The gather kernel collects the second-particle shares of the contact forces
(contact_laws.py) of a chunk, then kicks and drifts that chunk while it is in cache. The
kicks and the drift are loops over the chunk's flat elements (v += a f, x += dt v for
every component at once), which LLVM vectorises; element by element they are the same
operations as a loop over particles, so the bits are those of the scalar code.
There is one (parallel) build of each kernel; the engine runs it on one thread for small
scenes. A non-parallel build of the same loops compiled 1.5-3x slower with numba 0.68
(measured on the peer scene), so it was removed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

CHUNK = 256


class ParticleArrays(NamedTuple):
    """The particle state the kernels read and advance (dem.particles.Particles' arrays)."""

    x: np.ndarray  # (N, D)
    v: np.ndarray  # (N, D)
    omega: np.ndarray  # (N, R)
    phi: np.ndarray  # (N, R) accumulated rotation
    quat: np.ndarray  # (N, 4) orientation where tracked, else (0, 4)
    mass: np.ndarray  # (N,)
    inertia: np.ndarray  # (N,)
    radius: np.ndarray  # (N,)


class Resultants(NamedTuple):
    """What a force pass sums per particle."""

    force: np.ndarray  # (N, D) contacts + gravity (+ hooks)
    torque: np.ndarray  # (N, R)
    work: np.ndarray  # (N, 2) frictional and dashpot work of the particle's own contacts


class Kicks(NamedTuple):
    """The half-step kick factors of a step, per component (kick_drift stores them)."""

    hm: np.ndarray  # (N, D) dt / 2m
    hi: np.ndarray  # (N, R) dt / 2I


class Travel(NamedTuple):
    """Displacement since the last neighbour-list build, for the rebuild test."""

    x_build: np.ndarray  # (N, D) positions at the build
    r_build: np.ndarray  # (N,) radii at the build; empty when no radius grew since
    chunk_max: np.ndarray  # (chunks,) largest squared travel in each chunk


def n_chunks(n: int) -> int:
    return max(1, (n + CHUNK - 1) // CHUNK)


@njit(cache=True, error_model="numpy", inline="always")
def _rotate_quaternion(q, i, w0, w1, w2, dt):
    """q <- dq q, dq = (cos(|w|dt/2), sin(|w|dt/2) w/|w|); series for the small angles of a
    DEM step (exact to round-off below 1e-3 rad), then a Newton renormalisation."""
    a2 = 0.25 * dt * dt * (w0 * w0 + w1 * w1 + w2 * w2)
    if a2 == 0.0:
        return
    if a2 < 1e-6:
        c = 1.0 - a2 * (0.5 - a2 * (1.0 / 24.0 - a2 / 720.0))
        s = 0.5 * dt * (1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0 - a2 / 5040.0)))
    else:
        ang = math.sqrt(a2)
        c = math.cos(ang)
        s = 0.5 * dt * math.sin(ang) / ang
    a0, a1, a2_, a3 = c, s * w0, s * w1, s * w2
    b0, b1, b2, b3 = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
    r0 = a0 * b0 - a1 * b1 - a2_ * b2 - a3 * b3
    r1 = a0 * b1 + a1 * b0 + a2_ * b3 - a3 * b2
    r2 = a0 * b2 - a1 * b3 + a2_ * b0 + a3 * b1
    r3 = a0 * b3 + a1 * b2 - a2_ * b1 + a3 * b0
    f = 0.5 * (3.0 - (r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3))
    q[i, 0] = r0 * f
    q[i, 1] = r1 * f
    q[i, 2] = r2 * f
    q[i, 3] = r3 * f


@njit(cache=True, error_model="numpy", inline="always")
def flat(a):
    """The C-contiguous array a as a 1-d view: element (i, d) of an (N, D) array at D i + d.
    Numba addresses a 2-d element with a multiplication by the run-time row length (held
    on the stack in a large kernel); with a literal D it is an address shift, and a loop
    over a range of flat elements is one that LLVM vectorises."""
    return a.reshape(a.size)


@njit(cache=True, error_model="numpy", inline="always")
def kick_range(v, a, f, lo, up):
    """Half kick v += a f of the flat elements lo..up-1 (a: the kick factor per element).
    Unsigned loop index: no negative-index wraparound, so the loop vectorises."""
    for k in range(np.uint64(lo), np.uint64(up)):
        v[k] += a[k] * f[k]


@njit(cache=True, error_model="numpy", inline="always")
def kick_drift_range(v, x, a, f, dt, lo, up):
    """Half kick, then drift x += dt v, of the flat elements lo..up-1 (also omega, phi)."""
    for k in range(np.uint64(lo), np.uint64(up)):
        vk = v[k] + a[k] * f[k]
        v[k] = vk
        x[k] += dt * vk


@njit(cache=True, error_model="numpy", inline="always")
def travel_max(DIM, lo, up, x, om, quat, x_build, r_build, radius, dt):
    """Largest squared travel since the last build (radius growth added) of particles
    lo..up-1 after their drift (flat x, om, x_build); advances the orientation quaternion
    where it is tracked. r_build is empty when no radius grew since the build: the
    growth test, which LLVM compiles into a square root for every particle, is skipped."""
    m = 0.0
    for k_ in range(lo, up):
        i = np.uint32(k_)  # unsigned: no negative-index wraparound
        d2 = 0.0
        for d in range(DIM):
            e = x[DIM * i + d] - x_build[DIM * i + d]
            d2 += e * e
        if DIM == 3 and quat.shape[0] > 0:  # the orientation is tracked (Particles.quat)
            _rotate_quaternion(quat, i, om[3 * i], om[3 * i + 1], om[3 * i + 2], dt)
        if r_build.shape[0] > 0:
            g = radius[i] - r_build[i]
            if g > 0.0:
                t = math.sqrt(d2) + g
                d2 = t * t
        if d2 > m:
            m = d2
    return m


@njit(cache=True, error_model="numpy", inline="always")
def chunk_kicks(DIM, lo, up, second, drift, x, v, om, phi, quat, force, torque, hm, hi, dt,
                x_build, r_build, radius):
    """Particles lo..up-1 (flat views): with second, the second half kick of a step; with
    drift, the next step's first half kick and drift. Returns their largest squared travel
    (0 without drift). Loops over flat elements: vectorised, and element by element the
    same operations as one particle at a time (the same bits)."""
    R = 1 if DIM == 2 else 3
    if second:
        kick_range(v, hm, force, DIM * lo, DIM * up)
        kick_range(om, hi, torque, R * lo, R * up)
    if not drift:
        return 0.0
    kick_drift_range(v, x, hm, force, dt, DIM * lo, DIM * up)
    kick_drift_range(om, phi, hi, torque, dt, R * lo, R * up)
    return travel_max(DIM, lo, up, x, om, quat, x_build, r_build, radius, dt)


@njit(cache=True, error_model="numpy", inline="always")
def _gather_one(DIM, j, tr_row, tr_slot, incoming, state, fj, tqj, force, torque):
    """Add the shares of the slots where j is the second particle: first their sum in slot
    order (increasing first particle), then onto j's own row sum; nothing to add unless
    the force pass flagged j (NeighbourList.kernel_view), and the flag is cleared."""
    if incoming[j] == 0:  # no open contact has j as its second particle
        return
    incoming[j] = 0
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    t0 = 0.0
    t1 = 0.0
    t2 = 0.0
    for k in range(tr_row[j], tr_row[j + 1]):
        s = tr_slot[k]
        if state[s] != 0:
            f0 += fj[s, 0]
            f1 += fj[s, 1]
            t0 += tqj[s, 0]
            if DIM == 3:
                f2 += fj[s, 2]
                t1 += tqj[s, 1]
                t2 += tqj[s, 2]
    force[j, 0] += f0
    force[j, 1] += f1
    torque[j, 0] += t0
    if DIM == 3:
        force[j, 2] += f2
        torque[j, 1] += t1
        torque[j, 2] += t2


@njit(cache=True, error_model="numpy", inline="always")
def _kick_drift_all(DIM, p, out, kicks, travel, dt):
    x, v, om, phi, quat, mass, inertia, radius = p
    hm, hi = kicks
    chunk_max = travel.chunk_max
    n = x.shape[0]
    h = 0.5 * dt
    R = 1 if DIM == 2 else 3
    xf, vf, omf, phif = flat(x), flat(v), flat(om), flat(phi)
    ff, tf = flat(out.force), flat(out.torque)
    hmf, hif, xbf, r_build = flat(hm), flat(hi), flat(travel.x_build), travel.r_build
    for c in prange(chunk_max.shape[0]):
        lo, up = c * CHUNK, min(n, (c + 1) * CHUNK)
        for k_ in range(lo, up):
            i = np.uint32(k_)
            a = h / mass[i]
            b = h / inertia[i]
            for d in range(DIM):
                hm[i, d] = a
            for d in range(R):
                hi[i, d] = b
        chunk_max[c] = chunk_kicks(DIM, lo, up, False, True, xf, vf, omf, phif, quat, ff, tf,
                                   hmf, hif, dt, xbf, r_build, radius)


@njit(cache=True, error_model="numpy", inline="always")
def _gather_kicks_all(DIM, integrate, drift, nl, hist, p, out, kicks, travel, dt):
    """Threaded gather; with integrate the second half kick, with drift also the next
    step's first half kick and drift (chunk_max as in kick_drift)."""
    x, v, om, phi, quat, mass, inertia, radius = p
    force, torque = out.force, out.torque
    tr_row, tr_slot, incoming = nl.tr_row, nl.tr_slot, nl.incoming
    state, fj, tqj = hist.state, hist.fj, hist.tqj
    chunk_max, r_build = travel.chunk_max, travel.r_build
    n = x.shape[0]
    xf, vf, omf, phif, ff, tf = flat(x), flat(v), flat(om), flat(phi), flat(force), flat(torque)
    hmf, hif, xbf = flat(kicks.hm), flat(kicks.hi), flat(travel.x_build)
    for c in prange(chunk_max.shape[0]):
        lo, up = c * CHUNK, min(n, (c + 1) * CHUNK)
        for k_ in range(lo, up):
            j = np.uint32(k_)  # unsigned: no negative-index wraparound
            _gather_one(DIM, j, tr_row, tr_slot, incoming, state, fj, tqj, force, torque)
        if integrate:
            m = chunk_kicks(DIM, lo, up, True, drift, xf, vf, omf, phif, quat, ff, tf, hmf,
                            hif, dt, xbf, r_build, radius)
            if drift:
                chunk_max[c] = m


@njit(cache=True, error_model="numpy", parallel=True)
def _kick_drift_2(p, out, kicks, travel, dt):
    _kick_drift_all(2, p, out, kicks, travel, dt)


@njit(cache=True, error_model="numpy", parallel=True)
def _kick_drift_3(p, out, kicks, travel, dt):
    _kick_drift_all(3, p, out, kicks, travel, dt)


@njit(cache=True, error_model="numpy")
def kick_drift(p, out, kicks, travel, dt):
    """First half kick and drift of the particles p (ParticleArrays) with the forces out
    (Resultants); stores the kick factors dt/2m, dt/2I in kicks for the step's second half
    kick, and in travel.chunk_max the largest squared travel of each chunk."""
    if p.x.shape[1] == 3:
        _kick_drift_3(p, out, kicks, travel, dt)
    else:
        _kick_drift_2(p, out, kicks, travel, dt)


@njit(cache=True, error_model="numpy")
def kick(p, out, kicks):
    """Second half kick with the new forces (the kicks of the step's kick_drift); on one
    thread (it runs only in steps with hooks, which are Python-bound anyway)."""
    kick_range(flat(p.v), flat(kicks.hm), flat(out.force), 0, p.v.size)
    kick_range(flat(p.omega), flat(kicks.hi), flat(out.torque), 0, p.omega.size)


@njit(cache=True, error_model="numpy", parallel=True)
def _gather_kicks_2(integrate, drift, nl, hist, p, out, kicks, travel, dt):
    _gather_kicks_all(2, integrate, drift, nl, hist, p, out, kicks, travel, dt)


@njit(cache=True, error_model="numpy", parallel=True)
def _gather_kicks_3(integrate, drift, nl, hist, p, out, kicks, travel, dt):
    _gather_kicks_all(3, integrate, drift, nl, hist, p, out, kicks, travel, dt)


@njit(cache=True, error_model="numpy")
def gather_kicks(integrate, drift, nl, hist, p, out, kicks, travel, dt):
    """Threaded end of a step: gather the second-particle shares that the force pass left
    in the slots of hist (PairHistory) of the list nl (PairList); integrate: second half
    kick; drift: also the next step's first half kick and drift, in the same order of
    operations as the separate kernels."""
    if p.x.shape[1] == 3:
        _gather_kicks_3(integrate, drift, nl, hist, p, out, kicks, travel, dt)
    else:
        _gather_kicks_2(integrate, drift, nl, hist, p, out, kicks, travel, dt)


@njit(cache=True, error_model="numpy")
def move_walls(point, velocity, dt):
    for w in range(point.shape[0]):
        for d in range(point.shape[1]):
            point[w, d] += velocity[w, d] * dt
