"""Velocity Verlet for translation and rotation of spheres (paper eq. 1).

For spheres the gyroscopic term of eq. (1) vanishes, so omega obeys I d(omega)/dt = M.
A step: half kick (v, omega), drift (x), accumulate phi += omega dt (the small-increment
rotation vector DESIGN.md §3 asks for), and in 3-d advance the orientation quaternion
q <- exp(omega dt/2) q (visualisation only); then new forces, then the second half kick.
The dashpot acts on the half-step velocities, as in LAMMPS/LIGGGHTS nve/sphere.
2-d: D = 2 translational and one rotational component (about e3); no 3-d work.
"""

from __future__ import annotations

import math

from numba import njit, prange


@njit(cache=True, parallel=True)
def kick_drift(x, v, om, phi, quat, force, torque, mass, inertia, dt):
    """First half kick and drift."""
    n, dim = x.shape
    rdim = om.shape[1]
    h = 0.5 * dt
    for i in prange(n):
        a = h / mass[i]
        for d in range(dim):
            v[i, d] += a * force[i, d]
            x[i, d] += dt * v[i, d]
        b = h / inertia[i]
        for d in range(rdim):
            om[i, d] += b * torque[i, d]
            phi[i, d] += dt * om[i, d]
        if rdim == 3:
            _rotate_quaternion(quat, i, om[i, 0], om[i, 1], om[i, 2], dt)


@njit(cache=True, inline="always")
def _rotate_quaternion(q, i, w0, w1, w2, dt):
    """q <- dq q with dq = (cos(|w|dt/2), sin(|w|dt/2) w/|w|), renormalised."""
    wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if wn == 0.0:
        return
    ang = 0.5 * wn * dt
    c = math.cos(ang)
    s = math.sin(ang) / wn
    a0, a1, a2, a3 = c, s * w0, s * w1, s * w2
    b0, b1, b2, b3 = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
    r0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    r1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    r2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    r3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    nrm = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
    q[i, 0] = r0 / nrm
    q[i, 1] = r1 / nrm
    q[i, 2] = r2 / nrm
    q[i, 3] = r3 / nrm


@njit(cache=True, parallel=True)
def kick(v, om, force, torque, mass, inertia, dt):
    """Second half kick with the new forces."""
    n, dim = v.shape
    rdim = om.shape[1]
    h = 0.5 * dt
    for i in prange(n):
        a = h / mass[i]
        for d in range(dim):
            v[i, d] += a * force[i, d]
        b = h / inertia[i]
        for d in range(rdim):
            om[i, d] += b * torque[i, d]


@njit(cache=True)
def move_walls(point, velocity, dt):
    for w in range(point.shape[0]):
        for d in range(point.shape[1]):
            point[w, d] += velocity[w, d] * dt
