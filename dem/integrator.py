"""Velocity Verlet for translation and rotation of spheres (paper eq. 1).

For spheres the gyroscopic term of eq. (1) vanishes, so omega obeys I d(omega)/dt = M.
A step: half kick (v, omega), drift (x), accumulate phi += omega dt (the small-increment
rotation vector DESIGN.md §3 asks for), and in 3-d advance the orientation quaternion
q <- exp(omega dt/2) q where Particles.quat is tracked (visualisation only; a quarter of a
loose packing's step); then new forces, then the second half kick.
The dashpot acts on the half-step velocities, as in LAMMPS/LIGGGHTS nve/sphere.
The first half kick of a step (kick_drift) stores the kick factors hm = dt/2m and
hi = dt/2I of every particle, and the step's other kicks use them: two divisions per
particle and step fewer, the same bits (a step uses the masses it started with).
2-d: D = 2 translational and one rotational component (about e3); no 3-d work.

Loops run over fixed chunks of CHUNK particles so that every reduction (largest travel
since the last neighbour build, wall reactions) has an order independent of the number
of threads. The gather kernel collects the second-particle shares of the contact forces
(contact_laws.py) and applies the kicks in the same pass over memory.
There is one (parallel) build of each kernel; the engine runs it on one thread for small
scenes. A non-parallel build of the same loops compiled 1.5-3x slower with numba 0.68
(measured on the peer scene), so it was removed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

CHUNK = 256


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
def kick_drift_particle(DIM, i, x, v, om, phi, quat, force, torque, hm, hi, dt, x_build,
                        r_build, radius):
    """Half kick + drift of particle i; returns its squared travel since the last build
    (radius growth added). DIM is a literal (2 or 3): the small loops unroll."""
    dim = DIM
    rdim = 1 if DIM == 2 else 3
    a = hm[i]
    d2 = 0.0
    for d in range(dim):
        v[i, d] += a * force[i, d]
        x[i, d] += dt * v[i, d]
        e = x[i, d] - x_build[i, d]
        d2 += e * e
    b = hi[i]
    for d in range(rdim):
        om[i, d] += b * torque[i, d]
        phi[i, d] += dt * om[i, d]
    if rdim == 3 and quat.shape[0] > 0:  # the orientation is tracked (Particles.quat)
        _rotate_quaternion(quat, i, om[i, 0], om[i, 1], om[i, 2], dt)
    g = radius[i] - r_build[i]
    if g > 0.0:
        t = math.sqrt(d2) + g
        return t * t
    return d2


@njit(cache=True, error_model="numpy", inline="always")
def kick_particle(DIM, i, v, om, force, torque, hm, hi):
    a = hm[i]
    for d in range(DIM):
        v[i, d] += a * force[i, d]
    b = hi[i]
    for d in range(1 if DIM == 2 else 3):
        om[i, d] += b * torque[i, d]


@njit(cache=True, error_model="numpy", inline="always")
def finish_particle(DIM, integrate, drift, i, x, v, om, phi, quat, force, torque, hm, hi, dt,
                    x_build, r_build, radius):
    """Once particle i's force is complete: its second half kick (integrate) and the next
    step's first half kick and drift (drift). Returns its squared travel (0 without)."""
    if integrate:
        kick_particle(DIM, i, v, om, force, torque, hm, hi)
        if drift:
            return kick_drift_particle(DIM, i, x, v, om, phi, quat, force, torque, hm, hi, dt,
                                       x_build, r_build, radius)
    return 0.0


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
def _kick_drift_all(DIM, x, v, om, phi, quat, force, torque, mass, inertia, hm, hi, dt, x_build,
                    r_build, radius, chunk_max):
    n = x.shape[0]
    h = 0.5 * dt
    for c in prange(chunk_max.shape[0]):
        m = 0.0
        for k_ in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            i = np.uint32(k_)  # unsigned: no negative-index wraparound
            hm[i] = h / mass[i]
            hi[i] = h / inertia[i]
            t2 = kick_drift_particle(DIM, i, x, v, om, phi, quat, force, torque, hm, hi, dt,
                                 x_build, r_build, radius)
            if t2 > m:
                m = t2
        chunk_max[c] = m


@njit(cache=True, error_model="numpy", inline="always")
def _gather_kicks_all(DIM, integrate, drift, tr_row, tr_slot, incoming, state, fj, tqj, x, v,
                      om, phi, quat, force, torque, hm, hi, dt, x_build, r_build, radius,
                      chunk_max):
    """Threaded gather; with integrate the second half kick, with drift also the next
    step's first half kick and drift (chunk_max as in kick_drift)."""
    n = x.shape[0]
    for c in prange(chunk_max.shape[0]):
        m = 0.0
        for k_ in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            j = np.uint32(k_)  # unsigned: no negative-index wraparound
            _gather_one(DIM, j, tr_row, tr_slot, incoming, state, fj, tqj, force, torque)
            t2 = finish_particle(DIM, integrate, drift, j, x, v, om, phi, quat, force, torque,
                                 hm, hi, dt, x_build, r_build, radius)
            if t2 > m:
                m = t2
        if drift:
            chunk_max[c] = m


@njit(cache=True, error_model="numpy", parallel=True)
def _kick_drift_2(x, v, om, phi, quat, force, torque, mass, inertia, hm, hi, dt, x_build, r_build,
                  radius, chunk_max):
    _kick_drift_all(2, x, v, om, phi, quat, force, torque, mass, inertia, hm, hi, dt, x_build,
                    r_build, radius, chunk_max)


@njit(cache=True, error_model="numpy", parallel=True)
def _kick_drift_3(x, v, om, phi, quat, force, torque, mass, inertia, hm, hi, dt, x_build, r_build,
                  radius, chunk_max):
    _kick_drift_all(3, x, v, om, phi, quat, force, torque, mass, inertia, hm, hi, dt, x_build,
                    r_build, radius, chunk_max)


@njit(cache=True, error_model="numpy")
def kick_drift(x, v, om, phi, quat, force, torque, mass, inertia, hm, hi, dt, x_build, r_build,
               radius, chunk_max):
    """First half kick and drift; stores hm = dt/2m, hi = dt/2I for the step's second half
    kick; chunk_max[c] = largest squared travel in chunk c."""
    a = (x, v, om, phi, quat, force, torque, mass, inertia, hm, hi, dt, x_build, r_build, radius,
         chunk_max)
    if x.shape[1] == 3:
        _kick_drift_3(*a)
    else:
        _kick_drift_2(*a)


@njit(cache=True, error_model="numpy", parallel=True)
def _kick_2(v, om, force, torque, hm, hi):
    for k_ in prange(v.shape[0]):
        i = np.uint32(k_)
        kick_particle(2, i, v, om, force, torque, hm, hi)


@njit(cache=True, error_model="numpy", parallel=True)
def _kick_3(v, om, force, torque, hm, hi):
    for k_ in prange(v.shape[0]):
        i = np.uint32(k_)
        kick_particle(3, i, v, om, force, torque, hm, hi)


@njit(cache=True, error_model="numpy")
def kick(v, om, force, torque, hm, hi):
    """Second half kick with the new forces (hm, hi of the step's kick_drift)."""
    if v.shape[1] == 3:
        _kick_3(v, om, force, torque, hm, hi)
    else:
        _kick_2(v, om, force, torque, hm, hi)


@njit(cache=True, error_model="numpy", parallel=True)
def _gather_kicks_2(integrate, drift, tr_row, tr_slot, incoming, state, fj, tqj, x, v, om,
                    phi, quat, force, torque, hm, hi, dt, x_build, r_build, radius,
                    chunk_max):
    _gather_kicks_all(2, integrate, drift, tr_row, tr_slot, incoming, state, fj, tqj, x, v,
                      om, phi, quat, force, torque, hm, hi, dt, x_build, r_build,
                      radius, chunk_max)


@njit(cache=True, error_model="numpy", parallel=True)
def _gather_kicks_3(integrate, drift, tr_row, tr_slot, incoming, state, fj, tqj, x, v, om,
                    phi, quat, force, torque, hm, hi, dt, x_build, r_build, radius,
                    chunk_max):
    _gather_kicks_all(3, integrate, drift, tr_row, tr_slot, incoming, state, fj, tqj, x, v,
                      om, phi, quat, force, torque, hm, hi, dt, x_build, r_build,
                      radius, chunk_max)


@njit(cache=True, error_model="numpy")
def gather_kicks(integrate, drift, tr_row, tr_slot, incoming, state, fj, tqj, x, v, om, phi,
                 quat, force, torque, hm, hi, dt, x_build, r_build, radius, chunk_max):
    """Threaded end of a step: gather the slots' second-particle shares; integrate: second
    half kick; drift: also the next step's first half kick and drift, in the same order of
    operations as the separate kernels."""
    a = (integrate, drift, tr_row, tr_slot, incoming, state, fj, tqj, x, v, om, phi, quat,
         force, torque, hm, hi, dt, x_build, r_build, radius, chunk_max)
    if x.shape[1] == 3:
        _gather_kicks_3(*a)
    else:
        _gather_kicks_2(*a)


@njit(cache=True, error_model="numpy")
def move_walls(point, velocity, dt):
    for w in range(point.shape[0]):
        for d in range(point.shape[1]):
            point[w, d] += velocity[w, d] * dt
