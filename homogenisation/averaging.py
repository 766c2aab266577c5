"""Eq. (17) stresses and eq. (19) strains and curvatures of every REV of one frame.

Conventions (docs/design.md §5): positions X = x^(i) - x_c from the centre particle's centre;
<T> = 1/V sum_B f (x) X (eq. 17); <M> = 1/V sum_B (X x f) (x) X; <M̄> = 1/V sum_B m̄ (x) X
[decision: eq. (16) and Cauchy m̄ = M̄ n give m̄ (x) X; eq. (17) prints X (x) m̄, its
transpose; in 2-d both are the same D-vector]; <eps> = 1/V_R (sum_B u (x) n + E.sum_R
phi v_R), eps_ij = u_i,j + e_ijk phi_k; <kappa> = 1/V_R sum_B phi (x) n; <phi> = sum_R phi
v_R / V_R. 2-d: M, M̄ and kappa are the D-vectors of their only non-zero row (index 3);
V includes the thickness h for the stresses (forces of an h-thick slab); the kinematic sums
use the polygon area and edge lengths (h cancels).

V for the stresses is selectable: `polygon` (the paper's V_R, the default) or
`tessellation` (the unbiased contact-associated volume, see tessellation.py). The kinematic
sums always use the polygon (the divergence theorem needs the boundary they sum over).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from common.config import ConfigError
from common.periodic import box_period, minimum_image

from .dissipation import particle_dissipation, rev_dissipation
from .geometry import hull_3d, laguerre_weights_3d
from .rev import Members, build_revs, rev_geometry_2d
from .tessellation import laguerre_pair_volumes

VOLUMES = ("polygon", "tessellation")


class RevFields(NamedTuple):
    """The averages of every REV (R rows; 2-d: P = 1, M, M̄, kappa as (R, 1, D))."""

    T: np.ndarray  # (R, D, D) eq. (17)
    M: np.ndarray  # (R, P, D)
    Mb: np.ndarray  # (R, P, D)
    eps: np.ndarray  # (R, D, D) eq. (19)
    kap: np.ndarray  # (R, P, D)
    phib: np.ndarray  # (R, P)
    resf: np.ndarray  # (R,) eq. (9)
    resm: np.ndarray  # (R,) eq. (10)


@njit(cache=True, inline="always")
def _branch(rel, q, X):
    """X = x^(i) - x_c of member slot q (its position from the centre particle); returns
    |X|."""
    Xn = 0.0
    for k in range(rel.shape[1]):
        X[k] = rel[q, k]
        Xn += X[k] * X[k]
    return np.sqrt(Xn)


@njit(cache=True, inline="always")
def _cross_Xf(X, f, q, xf):
    """xf = X x f[q] (2-d: its e3 component)."""
    if X.shape[0] == 2:
        xf[0] = X[0] * f[q, 1] - X[1] * f[q, 0]
    else:
        xf[0] = X[1] * f[q, 2] - X[2] * f[q, 1]
        xf[1] = X[2] * f[q, 0] - X[0] * f[q, 2]
        xf[2] = X[0] * f[q, 1] - X[1] * f[q, 0]


@njit(cache=True, inline="always")
def rev_stresses(r, mem, iV, T, M, Mb, X, xf):
    """Eq. (17) of REV r: <T> = 1/V sum_B f (x) X, <M> = 1/V sum_B (X x f) (x) X,
    <M̄> = 1/V sum_B m̄ (x) X over its boundary particles."""
    D = X.shape[0]
    P = M.shape[1]
    for q in range(mem.start[r], mem.start[r] + mem.count[r]):
        if not mem.bnd[q]:
            continue
        _branch(mem.rel, q, X)
        _cross_Xf(X, mem.f, q, xf)
        for k in range(D):
            for j in range(D):
                T[r, k, j] += mem.f[q, k] * X[j]
        for k in range(P):
            for j in range(D):
                M[r, k, j] += xf[k] * X[j]
                Mb[r, k, j] += mem.m[q, k] * X[j]
    for k in range(D):
        for j in range(D):
            T[r, k, j] *= iV
    for k in range(P):
        for j in range(D):
            M[r, k, j] *= iV
            Mb[r, k, j] *= iV


@njit(cache=True, inline="always")
def rev_residuals(r, mem, resf, resm, X, xf, sf, sm):
    """Eqs. (9)-(10) of REV r: |sum_B f| / sum_B |f| and |sum_B (X x f + m̄)| /
    sum_B (|X| |f| + |m̄|), the normalised imbalance of its outer forces and moments."""
    D = X.shape[0]
    P = sm.shape[0]
    sf[:] = 0.0
    sm[:] = 0.0
    nf = 0.0
    nm = 0.0
    for q in range(mem.start[r], mem.start[r] + mem.count[r]):
        if not mem.bnd[q]:
            continue
        Xn = _branch(mem.rel, q, X)
        _cross_Xf(X, mem.f, q, xf)
        fn = 0.0
        for k in range(D):
            fn += mem.f[q, k] ** 2
            sf[k] += mem.f[q, k]
        mn_ = 0.0
        for k in range(P):
            sm[k] += xf[k] + mem.m[q, k]
            mn_ += mem.m[q, k] ** 2
        nf += np.sqrt(fn)
        nm += Xn * np.sqrt(fn) + np.sqrt(mn_)
    a2 = 0.0
    for k in range(D):
        a2 += sf[k] * sf[k]
    b2 = 0.0
    for k in range(P):
        b2 += sm[k] * sm[k]
    resf[r] = np.sqrt(a2) / nf if nf > 0.0 else 0.0
    resm[r] = np.sqrt(b2) / nm if nm > 0.0 else 0.0


@njit(cache=True, inline="always")
def rev_kinematics(r, u, phi, mem, normal, weight, iV, eps, kap, phib):
    """Eq. (19) of REV r: <eps> = 1/V_R (sum_B u (x) n + E.sum_R phi v_R), eps_ij =
    u_i,j + e_ijk phi_k; <kappa> = 1/V_R sum_B phi (x) n; <phi> = sum_R phi v_R / V_R."""
    D = u.shape[1]
    P = phi.shape[1]
    for q in range(mem.start[r], mem.start[r] + mem.count[r]):
        i = mem.idx[q]
        if mem.bnd[q]:
            for k in range(D):
                for j in range(D):
                    eps[r, k, j] += u[i, k] * normal[q, j]
            for k in range(P):
                for j in range(D):
                    kap[r, k, j] += phi[i, k] * normal[q, j]
        for k in range(P):
            phib[r, k] += phi[i, k] * weight[q]
    for k in range(D):
        for j in range(D):
            eps[r, k, j] *= iV
    for k in range(P):
        phib[r, k] *= iV
        for j in range(D):
            kap[r, k, j] *= iV
    # + E.<phi>: eps_ij += e_ijk phi_k
    if D == 2:
        eps[r, 0, 1] += phib[r, 0]
        eps[r, 1, 0] -= phib[r, 0]
    else:
        eps[r, 0, 1] += phib[r, 2]
        eps[r, 1, 0] -= phib[r, 2]
        eps[r, 1, 2] += phib[r, 0]
        eps[r, 2, 1] -= phib[r, 0]
        eps[r, 2, 0] += phib[r, 1]
        eps[r, 0, 2] -= phib[r, 1]


@njit(cache=True)
def rev_averages(u, phi, mem, normal, weight, V_stress, V_kin, ok, out):
    """The fields of every REV r of the members mem (rev.Members; their boundary-measure
    normals and Laguerre weights) into out (RevFields, zeroed on entry): stresses with the
    volume V_stress[r], kinematics with V_kin[r] (the polygon/hull measure); NaN where not
    ok[r]."""
    D = u.shape[1]
    P = phi.shape[1]
    X = np.empty(D)
    xf = np.empty(P)
    sf = np.empty(D)
    sm = np.empty(P)
    T, M, Mb, eps, kap, phib, resf, resm = out
    for r in range(ok.size):
        if not ok[r]:
            for a in (T, eps):
                a[r] = np.nan
            for a in (M, Mb, kap):
                a[r] = np.nan
            phib[r] = np.nan
            resf[r] = np.nan
            resm[r] = np.nan
            continue
        rev_stresses(r, mem, 1.0 / V_stress[r], T, M, Mb, X, xf)
        rev_kinematics(r, u, phi, mem, normal, weight, 1.0 / V_kin[r], eps, kap, phib)
        rev_residuals(r, mem, resf, resm, X, xf, sf, sm)


def homogenise(x, radius, phi, pair, kind, force, point, *, u, phi_ref=None, d,
               centres=None, thickness=1.0, volume="polygon", dissipation=None, box=None):
    """Homogenise one frame given as arrays (the core of the API, see __init__).
    `dissipation` (C,): frictional work per contact row (since the reference state); if
    given, out["dissipation"] is the REV's density (dissipation.py). `box`: (box_lo,
    box_hi, periodic) of a periodic box (the dem.h5 root attributes): positions, levers,
    displacements and the tessellation take minimum images along the periodic axes."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    N, D = x.shape
    if volume not in VOLUMES:
        raise ConfigError("volume", volume, "one of " + ", ".join(VOLUMES))
    radius = np.ascontiguousarray(radius, dtype=np.float64)
    phi2 = np.ascontiguousarray(np.asarray(phi, dtype=np.float64).reshape(N, -1))
    if phi_ref is not None:
        phi2 = phi2 - np.asarray(phi_ref, dtype=np.float64).reshape(N, -1)
    u = np.ascontiguousarray(u, dtype=np.float64).reshape(N, D)
    pair = np.ascontiguousarray(pair, dtype=np.int64).reshape(-1, 2)
    kind = np.ascontiguousarray(kind, dtype=np.uint8)
    force = np.ascontiguousarray(force, dtype=np.float64).reshape(-1, D)
    point = np.ascontiguousarray(point, dtype=np.float64).reshape(-1, D)
    centres = np.arange(N) if centres is None else np.ascontiguousarray(centres, np.int64)
    h = float(thickness) if D == 2 else 1.0
    pbox = periodic_box(box, D, d)
    if pbox is not None:
        u = minimum_image(u, pbox[1])
    lag = laguerre_pair_volumes(x, radius, h, pbox) if volume == "tessellation" else None
    rev = build_revs(x, radius, pair, kind, force, point, centres, d, lag, pbox)
    mem = Members(*(rev[k] for k in Members._fields))
    R = centres.size
    tot = rev["idx"].size
    mn = np.zeros((tot, D))
    mv = np.zeros(tot)
    Vk = np.zeros(R)
    cen = np.zeros((R, D))
    nb = np.zeros(R, np.int64)
    ok = np.zeros(R, np.bool_)
    if D == 2:
        rev_geometry_2d(x, radius, centres, mem, mn, mv, Vk, cen, nb, ok)
    else:
        _geometry_3d(x, radius, centres, rev, mn, mv, Vk, cen, nb, ok)
    Vpoly = Vk * h
    Vs = Vpoly if volume == "polygon" else rev["tess_volume"]
    ok &= Vs > 0.0
    P = phi2.shape[1]
    fields = RevFields(np.zeros((R, D, D)), np.zeros((R, P, D)), np.zeros((R, P, D)),
                       np.zeros((R, D, D)), np.zeros((R, P, D)), np.zeros((R, P)),
                       np.zeros(R), np.zeros(R))
    rev_averages(u, phi2, mem, mn, mv, np.where(ok, Vs, 1.0), np.where(ok, Vk, 1.0), ok,
                 fields)
    T, M, Mb, eps, kap, phib, resf, resm = fields
    if D == 2:
        M, Mb, kap = M[:, 0, :], Mb[:, 0, :], kap[:, 0, :]
    out = dict(centre=centres, x=cen, x_centre=x[centres].copy(),
               volume=np.where(ok, Vs, np.nan), volume_polygon=Vpoly,
               n_particles=rev["count"].copy(), n_boundary=nb, T=T, M=M, Mbar=Mb, eps=eps,
               kappa=kap, phi=phib, residual_force=resf, residual_moment=resm, valid=ok)
    if volume == "tessellation":
        out["volume_tessellation"] = rev["tess_volume"]
    if dissipation is not None:
        d_p = particle_dissipation(N, pair, kind, np.asarray(dissipation, float).reshape(-1))
        out["dissipation"] = rev_dissipation(d_p, rev, out["volume"])
    # per-member arrays for diagnostics and tests (not written to homog.h5)
    out["_members"] = dict(rev, normal=mn, weight=mv)
    return out


def periodic_box(box, D: int, d: float):
    """(box_lo, period) of a box (box_lo, box_hi, periodic) with a periodic axis, else None;
    refused when an REV of radius d would hold a particle twice (d >= L/2)."""
    if box is None:
        return None
    lo, hi, per = box
    period = box_period(lo, hi, per)
    if period.shape != (D,):
        raise ConfigError("box", period.shape, f"box_lo, box_hi, periodic of length {D}")
    if not np.any(period > 0):
        return None
    if np.any(period[period > 0] <= 2.0 * d):
        raise ConfigError("rev_size", f"d = {d:.4g} mm", "an REV radius below half the "
                          f"periodic box ({0.5 * period[period > 0].min():.4g} mm)")
    return np.asarray(lo, np.float64).reshape(D), period


def _geometry_3d(x, radius, centres, rev, mn, mv, Vk, cen, nb, ok):
    for r, c in enumerate(centres):
        s, n = rev["start"][r], rev["count"][r]
        ids = rev["idx"][s:s + n]
        Pm = rev["rel"][s:s + n]
        bnd = rev["bnd"][s:s + n]
        nb[r] = int(bnd.sum())
        cen[r] = x[c]
        if nb[r] < 4:
            continue
        res = hull_3d(Pm[bnd])
        if res is None:
            continue
        normals, V, centroid, Hn, Ho = res
        if not V > 0.0:
            continue
        mn[s:s + n][bnd] = normals
        w = np.zeros(n)
        laguerre_weights_3d(np.ascontiguousarray(Pm), radius[ids], Hn, Ho, w)
        mv[s:s + n] = w
        Vk[r] = V
        cen[r] = x[c] + centroid
        ok[r] = True
