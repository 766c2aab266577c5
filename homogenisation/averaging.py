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

import numpy as np
from numba import njit

from common.config import ConfigError

from .dissipation import particle_dissipation, rev_dissipation
from .geometry import hull_3d, laguerre_weights_3d
from .rev import build_revs, rev_geometry_2d
from .tessellation import laguerre_pair_volumes

VOLUMES = ("polygon", "tessellation")


@njit(cache=True)
def rev_averages(x, u, phi, centres, start, count, idx, bnd, mf, mm, mn, mv, Vk, Vs, ok,
                 T, M, Mb, eps, kap, phib, resf, resm):
    """Output arrays must come in zeroed."""
    D = x.shape[1]
    P = phi.shape[1]
    X = np.empty(D)
    xf = np.empty(P)
    sf = np.empty(D)
    sm = np.empty(P)
    for r in range(centres.size):
        if not ok[r]:
            for k in range(D):
                for j in range(D):
                    T[r, k, j] = np.nan
                    eps[r, k, j] = np.nan
            for k in range(P):
                phib[r, k] = np.nan
                for j in range(D):
                    M[r, k, j] = np.nan
                    Mb[r, k, j] = np.nan
                    kap[r, k, j] = np.nan
            resf[r] = np.nan
            resm[r] = np.nan
            continue
        c = centres[r]
        s = start[r]
        sf[:] = 0.0
        sm[:] = 0.0
        nf = 0.0
        nm = 0.0
        for a in range(count[r]):
            q = s + a
            i = idx[q]
            Xn = 0.0
            for k in range(D):
                X[k] = x[i, k] - x[c, k]
                Xn += X[k] * X[k]
            Xn = np.sqrt(Xn)
            if bnd[q]:
                if D == 2:
                    xf[0] = X[0] * mf[q, 1] - X[1] * mf[q, 0]
                else:
                    xf[0] = X[1] * mf[q, 2] - X[2] * mf[q, 1]
                    xf[1] = X[2] * mf[q, 0] - X[0] * mf[q, 2]
                    xf[2] = X[0] * mf[q, 1] - X[1] * mf[q, 0]
                fn = 0.0
                for k in range(D):
                    fn += mf[q, k] ** 2
                    sf[k] += mf[q, k]
                    for j in range(D):
                        T[r, k, j] += mf[q, k] * X[j]           # eq. (17)
                mn_ = 0.0
                for k in range(P):
                    sm[k] += xf[k] + mm[q, k]
                    mn_ += mm[q, k] ** 2
                    for j in range(D):
                        M[r, k, j] += xf[k] * X[j]
                        Mb[r, k, j] += mm[q, k] * X[j]
                nf += np.sqrt(fn)
                nm += Xn * np.sqrt(fn) + np.sqrt(mn_)
                for k in range(D):
                    for j in range(D):
                        eps[r, k, j] += u[i, k] * mn[q, j]      # eq. (19), boundary sum
                for k in range(P):
                    for j in range(D):
                        kap[r, k, j] += phi[i, k] * mn[q, j]
            for k in range(P):
                phib[r, k] += phi[i, k] * mv[q]
        iVs = 1.0 / Vs[r]
        iVk = 1.0 / Vk[r]
        for k in range(D):
            for j in range(D):
                T[r, k, j] *= iVs
                eps[r, k, j] *= iVk
        for k in range(P):
            phib[r, k] *= iVk
            for j in range(D):
                M[r, k, j] *= iVs
                Mb[r, k, j] *= iVs
                kap[r, k, j] *= iVk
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
        a2 = 0.0
        for k in range(D):
            a2 += sf[k] * sf[k]
        b2 = 0.0
        for k in range(P):
            b2 += sm[k] * sm[k]
        resf[r] = np.sqrt(a2) / nf if nf > 0.0 else 0.0   # eq. (9)
        resm[r] = np.sqrt(b2) / nm if nm > 0.0 else 0.0   # eq. (10)


def homogenise(x, radius, phi, pair, kind, force, point, *, u, phi_ref=None, d,
               centres=None, thickness=1.0, volume="polygon", dissipation=None):
    """Homogenise one frame given as arrays (the core of the API, see __init__).
    `dissipation` (C,): frictional work per contact row (since the reference state); if
    given, out["dissipation"] is the REV's density (dissipation.py)."""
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
    lag = laguerre_pair_volumes(x, radius, h) if volume == "tessellation" else None
    rev = build_revs(x, radius, pair, kind, force, point, centres, d, lag)
    R = centres.size
    tot = rev["idx"].size
    mn = np.zeros((tot, D))
    mv = np.zeros(tot)
    Vk = np.zeros(R)
    cen = np.zeros((R, D))
    nb = np.zeros(R, np.int64)
    ok = np.zeros(R, np.bool_)
    if D == 2:
        rev_geometry_2d(x, radius, centres, rev["start"], rev["count"], rev["idx"],
                        rev["bnd"], mn, mv, Vk, cen, nb, ok)
    else:
        _geometry_3d(x, radius, centres, rev, mn, mv, Vk, cen, nb, ok)
    Vpoly = Vk * h
    Vs = Vpoly if volume == "polygon" else rev["tess_volume"]
    ok &= Vs > 0.0
    P = phi2.shape[1]
    T = np.zeros((R, D, D))
    M = np.zeros((R, P, D))
    Mb = np.zeros((R, P, D))
    eps = np.zeros((R, D, D))
    kap = np.zeros((R, P, D))
    phib = np.zeros((R, P))
    resf = np.zeros(R)
    resm = np.zeros(R)
    Vk_safe = np.where(ok, Vk, 1.0)
    Vs_safe = np.where(ok, Vs, 1.0)
    rev_averages(x, u, phi2, centres, rev["start"], rev["count"], rev["idx"], rev["bnd"],
                 rev["f"], rev["m"], mn, mv, Vk_safe, Vs_safe, ok, T, M, Mb, eps, kap,
                 phib, resf, resm)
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


def _geometry_3d(x, radius, centres, rev, mn, mv, Vk, cen, nb, ok):
    for r, c in enumerate(centres):
        s, n = rev["start"][r], rev["count"][r]
        ids = rev["idx"][s:s + n]
        Pm = x[ids] - x[c]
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
