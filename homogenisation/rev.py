"""REV construction (paper §3.2, DESIGN.md §5): members, boundary particles, outer forces.

REV of centre c: every particle whose centre lies within d of x_c (a relative tolerance of
1e-9 d keeps lattice neighbours at exactly d inside), plus every particle in a particle
contact (kind 0) with c. Boundary particles: members with at least one *outer* contact:
a kind-0 contact to a non-member, or any wall/platen (1), membrane link (2) or pressure
load (3) row, which count as outside (the membrane and the confining pressure load the
specimen from outside). Eq. (11): f^(i) = sum of outer contact forces,
m̄^(i) = sum of l_c x f_c over them, l_c from the particle's centre to the contact point.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from .demfile import KIND_PARTICLE
from .geometry import convex_hull_2d, laguerre_weights_2d, polygon_area_normals

D_TOL = 1e-9


def contact_csr(N: int, pair: np.ndarray, kind: np.ndarray):
    """Per-particle contact entries: (ptr, row, other, sign). `other` is the partner's
    index for particle contacts and -1 for rows that always count as outside; `sign` +1 on
    pair[:, 0] (the force acts on it) and -1 on pair[:, 1]."""
    C = pair.shape[0]
    a, b = pair[:, 0], pair[:, 1]
    is_pp = (kind == KIND_PARTICLE) & (b >= 0)
    second = b >= 0
    owner = np.concatenate([a, b[second]])
    row = np.concatenate([np.arange(C), np.nonzero(second)[0]])
    other = np.concatenate([np.where(is_pp, b, -1), np.where(is_pp, a, -1)[second]])
    sign = np.concatenate([np.ones(C), -np.ones(int(second.sum()))])
    if owner.size and (owner.min() < 0 or owner.max() >= N):
        bad = owner[(owner < 0) | (owner >= N)][0]
        from common.config import ConfigError
        raise ConfigError("pair", int(bad), f"particle ids 0..{N - 1} (first column) or a "
                          "negative wall id (second column)")
    order = np.argsort(owner, kind="stable")
    ptr = np.zeros(N + 1, np.int64)
    np.cumsum(np.bincount(owner, minlength=N), out=ptr[1:])
    return (ptr, row[order].astype(np.int64), other[order].astype(np.int64),
            sign[order].astype(np.float64))


def neighbour_csr(x: np.ndarray, d: float):
    """CSR of all particle pairs closer than d (both directions)."""
    N = x.shape[0]
    pairs = cKDTree(x).query_pairs(d * (1.0 + D_TOL), output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    order = np.argsort(i, kind="stable")
    ptr = np.zeros(N + 1, np.int64)
    np.cumsum(np.bincount(i, minlength=N), out=ptr[1:])
    return ptr, j[order].astype(np.int64)


@njit(cache=True)
def rev_members(x, centres, nb_ptr, nb_idx, c_ptr, c_row, c_other, c_sign, kind,
                force, point, contact_vol, mem_start, mem_idx, mem_count, mem_bnd,
                mem_f, mem_m, tess_vol):
    """Members of every REV, their boundary flags and eq. (11) outer force and moment."""
    N, D = x.shape
    stamp = np.full(N, -1, np.int64)
    for r in range(centres.size):
        c = centres[r]
        s = mem_start[r]
        stamp[c] = r
        mem_idx[s] = c
        n = 1
        for q in range(nb_ptr[c], nb_ptr[c + 1]):
            j = nb_idx[q]
            if stamp[j] != r:
                stamp[j] = r
                mem_idx[s + n] = j
                n += 1
        for q in range(c_ptr[c], c_ptr[c + 1]):
            j = c_other[q]
            if j >= 0 and stamp[j] != r:
                stamp[j] = r
                mem_idx[s + n] = j
                n += 1
        mem_count[r] = n
        tv = 0.0
        for a in range(n):
            i = mem_idx[s + a]
            bnd = False
            for q in range(D):
                mem_f[s + a, q] = 0.0
            for q in range(mem_m.shape[1]):
                mem_m[s + a, q] = 0.0
            for q in range(c_ptr[i], c_ptr[i + 1]):
                j = c_other[q]
                k = c_row[q]
                if j >= 0 and stamp[j] == r:
                    if c_sign[q] > 0.0:
                        tv += contact_vol[k]
                    continue
                bnd = True
                sg = c_sign[q]
                if D == 2:
                    fx = sg * force[k, 0]
                    fy = sg * force[k, 1]
                    lx = point[k, 0] - x[i, 0]
                    ly = point[k, 1] - x[i, 1]
                    mem_f[s + a, 0] += fx
                    mem_f[s + a, 1] += fy
                    mem_m[s + a, 0] += lx * fy - ly * fx
                else:
                    f0 = sg * force[k, 0]
                    f1 = sg * force[k, 1]
                    f2 = sg * force[k, 2]
                    l0 = point[k, 0] - x[i, 0]
                    l1 = point[k, 1] - x[i, 1]
                    l2 = point[k, 2] - x[i, 2]
                    mem_f[s + a, 0] += f0
                    mem_f[s + a, 1] += f1
                    mem_f[s + a, 2] += f2
                    mem_m[s + a, 0] += l1 * f2 - l2 * f1
                    mem_m[s + a, 1] += l2 * f0 - l0 * f2
                    mem_m[s + a, 2] += l0 * f1 - l1 * f0
            mem_bnd[s + a] = bnd
        tess_vol[r] = tv


@njit(cache=True)
def rev_geometry_2d(x, radius, centres, mem_start, mem_count, mem_idx, mem_bnd,
                    mem_n, mem_v, area, centroid, n_bnd, ok):
    """Hull polygon through the boundary centres, its boundary-measure normals, area and
    centroid, and the clipped Laguerre weights (all in centre coordinates)."""
    for r in range(centres.size):
        c = centres[r]
        s = mem_start[r]
        n = mem_count[r]
        P = np.empty((n, 2))
        rr = np.empty(n)
        nb = 0
        for a in range(n):
            i = mem_idx[s + a]
            P[a, 0] = x[i, 0] - x[c, 0]
            P[a, 1] = x[i, 1] - x[c, 1]
            rr[a] = radius[i]
            mem_n[s + a, 0] = 0.0
            mem_n[s + a, 1] = 0.0
            mem_v[s + a] = 0.0
            if mem_bnd[s + a]:
                nb += 1
        n_bnd[r] = nb
        B = np.empty((nb, 2))
        bidx = np.empty(nb, np.int64)
        q = 0
        for a in range(n):
            if mem_bnd[s + a]:
                B[q] = P[a]
                bidx[q] = a
                q += 1
        hull = np.empty(max(nb, 1), np.int64)
        m = convex_hull_2d(B, hull) if nb >= 3 else 0
        if m < 3:
            ok[r] = False
            area[r] = 0.0
            centroid[r, 0] = x[c, 0]
            centroid[r, 1] = x[c, 1]
            continue
        nrm = np.zeros((nb, 2))
        A, cx, cy = polygon_area_normals(B, hull, m, nrm)
        ok[r] = A > 0.0
        area[r] = A
        centroid[r, 0] = x[c, 0] + cx
        centroid[r, 1] = x[c, 1] + cy
        for q in range(nb):
            mem_n[s + bidx[q], 0] = nrm[q, 0]
            mem_n[s + bidx[q], 1] = nrm[q, 1]
        # hull vertices as indices into P for the clipping
        hullP = np.empty(m, np.int64)
        for k in range(m):
            hullP[k] = bidx[hull[k]]
        w = np.empty(n)
        laguerre_weights_2d(P, rr, hullP, m, w)
        for a in range(n):
            mem_v[s + a] = w[a]


def build_revs(x, radius, pair, kind, force, point, centres, d, contact_vol=None):
    """Stage A for all REVs: returns a dict of member arrays (CSR by REV)."""
    N, D = x.shape
    centres = np.ascontiguousarray(centres, dtype=np.int64)
    nb_ptr, nb_idx = neighbour_csr(x, d)
    c_ptr, c_row, c_other, c_sign = contact_csr(N, pair, kind)
    # upper bound on the members: the centre, its d-neighbours, its contact partners
    ub = 1 + (nb_ptr[centres + 1] - nb_ptr[centres]) + (c_ptr[centres + 1] - c_ptr[centres])
    mem_start = np.zeros(centres.size + 1, np.int64)
    np.cumsum(ub, out=mem_start[1:])
    tot = int(mem_start[-1])
    P = 1 if D == 2 else 3
    mem_idx = np.zeros(tot, np.int64)
    mem_count = np.zeros(centres.size, np.int64)
    mem_bnd = np.zeros(tot, np.bool_)
    mem_f = np.zeros((tot, D))
    mem_m = np.zeros((tot, P))
    tess = np.zeros(centres.size)
    cv = np.zeros(pair.shape[0]) if contact_vol is None else contact_vol
    rev_members(x, centres, nb_ptr, nb_idx, c_ptr, c_row, c_other, c_sign,
                kind, force, point, cv, mem_start, mem_idx, mem_count, mem_bnd,
                mem_f, mem_m, tess)
    return dict(start=mem_start, count=mem_count, idx=mem_idx, bnd=mem_bnd, f=mem_f,
                m=mem_m, tess_volume=tess)
