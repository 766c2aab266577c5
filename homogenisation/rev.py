"""REV construction (paper §3.2, docs/design.md §5): members, boundary particles, outer forces.

REV of centre c: every particle whose centre lies within d of x_c (a relative tolerance of
1e-9 d keeps lattice neighbours at exactly d inside), plus every particle in a particle
contact (kind 0) with c. Boundary particles: members with at least one *outer* contact:
a kind-0 contact to a non-member, or any wall/platen (1), membrane link (2) or pressure
load (3) row, which count as outside (the membrane and the confining pressure load the
specimen from outside). Eq. (11): f^(i) = sum of outer contact forces,
m̄^(i) = sum of l_c x f_c over them, l_c from the particle's centre to the contact point.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from common.periodic import nearest_image, wrap_into_box

from .demfile import KIND_PARTICLE
from .geometry import convex_hull_2d, laguerre_weights_2d, polygon_area_normals

D_TOL = 1e-9


def contact_csr(N: int, pair: np.ndarray, kind: np.ndarray):
    """Per-particle contact entries: (ptr, row, other, sign). `other` is the partner's
    index for particle contacts and -1 for rows that always count as outside; `sign` +1 on
    pair[:, 0] (the force acts on it) and -1 on pair[:, 1]."""
    a = pair[:, 0]
    if a.size and (a.min() < 0 or a.max() >= N or pair[:, 1].max() >= N):
        bad = pair[(a < 0) | (a >= N) | (pair[:, 1] >= N)][0].tolist()
        from common.config import ConfigError
        raise ConfigError("pair", bad, f"particle ids 0..{N - 1} (first column) or a "
                          "negative wall id (second column)")
    cnt = np.bincount(a, minlength=N) + np.bincount(pair[:, 1][pair[:, 1] >= 0], minlength=N)
    ptr = np.zeros(N + 1, np.int64)
    np.cumsum(cnt, out=ptr[1:])
    tot = int(ptr[-1])
    row = np.empty(tot, np.int64)
    other = np.empty(tot, np.int64)
    sign = np.empty(tot)
    _fill_contact_csr(pair, kind, ptr, row, other, sign)
    return ptr, row, other, sign


@njit(cache=True)
def _fill_contact_csr(pair, kind, ptr, row, other, sign):
    fill = ptr[:-1].copy()
    for k in range(pair.shape[0]):
        a = pair[k, 0]
        b = pair[k, 1]
        pp = kind[k] == KIND_PARTICLE and b >= 0
        q = fill[a]
        row[q] = k
        other[q] = b if pp else -1
        sign[q] = 1.0
        fill[a] += 1
        if b >= 0:
            q = fill[b]
            row[q] = k
            other[q] = a if pp else -1
            sign[q] = -1.0
            fill[b] += 1


def neighbour_csr(x: np.ndarray, d: float, queries=None, box=None):
    """CSR (ptr, idx) of the particles within d (relative tolerance D_TOL) of each query
    particle (default: all), the query itself excluded; O(N) cell list. box: (box_lo,
    period) of a periodic box (common.periodic.box_period; d < L/2 along the periodic axes),
    where the distances are those of the minimum images."""
    N, D = x.shape
    queries = np.arange(N) if queries is None else np.asarray(queries, np.int64)
    period = np.zeros(D) if box is None else np.asarray(box[1], np.float64)
    per = period > 0.0
    lo = x.min(0)
    span = x.max(0) - lo
    if per.any():
        x = wrap_into_box(x, box[0], period)
        lo = np.where(per, box[0], x.min(0))
        span = np.where(per, period, x.max(0) - lo)
    cs = max(d * (1.0 + D_TOL), 1e-12)
    while np.prod(np.floor(span / cs) + 1) > 8 * N + 64:   # sparse domains: coarser cells
        cs *= 2.0
    # a periodic axis holds a whole number of cells (each at least cs wide)
    ncell = np.where(per, np.maximum(np.floor(span / cs), 1), np.floor(span / cs) + 1)
    ncell = ncell.astype(np.int64)
    h = np.where(per, span / ncell, cs)
    cell = np.minimum(((x - lo) / h).astype(np.int64), ncell - 1)
    lin = cell[:, 0] + ncell[0] * cell[:, 1]
    if D == 3:
        lin = lin + ncell[0] * ncell[1] * cell[:, 2]
    order = np.argsort(lin, kind="stable")
    cstart = np.zeros(int(np.prod(ncell)) + 1, np.int64)
    np.cumsum(np.bincount(lin, minlength=cstart.size - 1), out=cstart[1:])
    cnt = np.zeros(queries.size, np.int64)
    d2 = (d * (1.0 + D_TOL)) ** 2
    _cell_pass(x, queries, cell, ncell, cstart, order, d2, period, cnt, cnt, False)
    ptr = np.zeros(queries.size + 1, np.int64)
    np.cumsum(cnt, out=ptr[1:])
    idx = np.empty(int(ptr[-1]), np.int64)
    _cell_pass(x, queries, cell, ncell, cstart, order, d2, period, ptr, idx, True)
    return ptr, idx


@njit(cache=True, inline="always")
def _cell_range(k, nc, L):
    """The cells next to cell k along an axis of nc cells: k-1..k+1, clipped, or modulo nc
    along a periodic axis (L > 0; each cell once when nc < 3)."""
    if L > 0.0:
        return k - 1 if nc >= 3 else k, k + 1 if nc >= 2 else k
    return max(k - 1, 0), min(k + 1, nc - 1)


@njit(cache=True)
def _cell_pass(x, queries, cell, ncell, cstart, order, d2, period, ptr_or_cnt, idx, fill):
    D = x.shape[1]
    for r in range(queries.size):
        i = queries[r]
        n = 0
        z_lo, z_hi = _cell_range(cell[i, 2], ncell[2], period[2]) if D == 3 else (0, 0)
        y_lo, y_hi = _cell_range(cell[i, 1], ncell[1], period[1])
        x_lo, x_hi = _cell_range(cell[i, 0], ncell[0], period[0])
        for z in range(z_lo, z_hi + 1):
            zz = z % ncell[2] if D == 3 else 0
            for y in range(y_lo, y_hi + 1):
                yy = y % ncell[1]
                for xc in range(x_lo, x_hi + 1):
                    lin = xc % ncell[0] + ncell[0] * yy
                    if D == 3:
                        lin += ncell[0] * ncell[1] * zz
                    for q in range(cstart[lin], cstart[lin + 1]):
                        j = order[q]
                        if j == i:
                            continue
                        dd = 0.0
                        for k in range(D):
                            dd += nearest_image(x[j, k] - x[i, k], period[k]) ** 2
                        if dd <= d2:
                            if fill:
                                idx[ptr_or_cnt[r] + n] = j
                            n += 1
        if not fill:
            ptr_or_cnt[r] = n


class Members(NamedTuple):
    """The members of every REV, a CSR by REV (slot q of REV r in start[r]..+count[r])."""

    start: np.ndarray  # (R + 1,) first slot of REV r (an upper bound of its members apart)
    count: np.ndarray  # (R,) members of REV r
    idx: np.ndarray  # particle of each slot
    bnd: np.ndarray  # bool: a boundary particle
    f: np.ndarray  # (., D) outer force f^(i), eq. (11)
    m: np.ndarray  # (., P) outer moment m̄^(i), eq. (11)
    rel: np.ndarray  # (., D) X = x^(i) - x_c, the minimum image in a periodic box


class ParticleContacts(NamedTuple):
    """Per-particle CSR of the contact rows (contact_csr)."""

    ptr: np.ndarray
    row: np.ndarray  # the contact row
    other: np.ndarray  # the partner particle, -1 for rows that always count as outside
    sign: np.ndarray  # +1 on pair[:, 0], -1 on pair[:, 1]


@njit(cache=True)
def rev_members(x, centres, nb_ptr, nb_idx, pc, force, point, lag_ptr, lag_idx, lag_vol,
                period, mem, tess_vol):
    """Members of every REV (its d-neighbours nb and contact partners), their positions
    from the centre, boundary flags and eq. (11) outer force and moment, into mem
    (Members, start given); tess_vol[r]: the Laguerre pair volumes inside the REV."""
    N, D = x.shape
    c_ptr, c_row, c_other, c_sign = pc
    mem_start, mem_count, mem_idx, mem_bnd, mem_f, mem_m, mem_rel = (
        mem.start, mem.count, mem.idx, mem.bnd, mem.f, mem.m, mem.rel)
    stamp = np.full(N, -1, np.int64)
    lv = np.empty(3)
    for r in range(centres.size):
        c = centres[r]
        s = mem_start[r]
        stamp[c] = r
        mem_idx[s] = c
        n = 1
        for q in range(nb_ptr[r], nb_ptr[r + 1]):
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
            for k in range(D):
                mem_rel[s + a, k] = nearest_image(x[i, k] - x[c, k], period[k])
            bnd = False
            for q in range(D):
                mem_f[s + a, q] = 0.0
            for q in range(mem_m.shape[1]):
                mem_m[s + a, q] = 0.0
            for q in range(c_ptr[i], c_ptr[i + 1]):
                j = c_other[q]
                k = c_row[q]
                if j >= 0 and stamp[j] == r:
                    continue
                bnd = True
                sg = c_sign[q]
                for e in range(D):   # lever from the centre to the contact point
                    lv[e] = nearest_image(point[k, e] - x[i, e], period[e])
                if D == 2:
                    fx = sg * force[k, 0]
                    fy = sg * force[k, 1]
                    mem_f[s + a, 0] += fx
                    mem_f[s + a, 1] += fy
                    mem_m[s + a, 0] += lv[0] * fy - lv[1] * fx
                else:
                    f0 = sg * force[k, 0]
                    f1 = sg * force[k, 1]
                    f2 = sg * force[k, 2]
                    mem_f[s + a, 0] += f0
                    mem_f[s + a, 1] += f1
                    mem_f[s + a, 2] += f2
                    mem_m[s + a, 0] += lv[1] * f2 - lv[2] * f1
                    mem_m[s + a, 1] += lv[2] * f0 - lv[0] * f2
                    mem_m[s + a, 2] += lv[0] * f1 - lv[1] * f0
            mem_bnd[s + a] = bnd
            if lag_ptr.size > i + 1:   # tessellation volume: Laguerre pairs inside the REV
                for q in range(lag_ptr[i], lag_ptr[i + 1]):
                    if stamp[lag_idx[q]] == r:
                        tv += lag_vol[q]
        tess_vol[r] = tv


@njit(cache=True)
def rev_geometry_2d(x, radius, centres, mem, mem_n, mem_v, area, centroid, n_bnd, ok):
    """Hull polygon through the boundary centres of the members mem (Members), its
    boundary-measure normals, area and centroid, and the clipped Laguerre weights (all in
    centre coordinates)."""
    mem_start, mem_count, mem_idx, mem_bnd, rel = (mem.start, mem.count, mem.idx, mem.bnd,
                                                   mem.rel)
    nmax = 1
    for r in range(centres.size):
        nmax = max(nmax, mem_count[r])
    P = np.empty((nmax, 2))
    rr = np.empty(nmax)
    B = np.empty((nmax, 2))
    bidx = np.empty(nmax, np.int64)
    hull = np.empty(nmax, np.int64)
    hullP = np.empty(nmax, np.int64)
    order = np.empty(nmax, np.int64)
    H = np.empty(2 * nmax + 1, np.int64)
    nrm = np.empty((nmax, 2))
    w = np.empty(nmax)
    cap = 2 * nmax + 4
    px = np.empty(cap)
    py = np.empty(cap)
    qx = np.empty(cap)
    qy = np.empty(cap)
    for r in range(centres.size):
        c = centres[r]
        s = mem_start[r]
        n = mem_count[r]
        nb = 0
        for a in range(n):
            i = mem_idx[s + a]
            P[a, 0] = rel[s + a, 0]
            P[a, 1] = rel[s + a, 1]
            rr[a] = radius[i]
            if mem_bnd[s + a]:
                B[nb, 0] = P[a, 0]
                B[nb, 1] = P[a, 1]
                bidx[nb] = a
                nrm[nb, 0] = 0.0
                nrm[nb, 1] = 0.0
                nb += 1
        n_bnd[r] = nb
        m = convex_hull_2d(B, nb, hull, order, H) if nb >= 3 else 0
        centroid[r, 0] = x[c, 0]
        centroid[r, 1] = x[c, 1]
        if m < 3:
            ok[r] = False
            area[r] = 0.0
            continue
        A, cx, cy = polygon_area_normals(B, hull, m, nrm)
        ok[r] = A > 0.0
        area[r] = A
        centroid[r, 0] += cx
        centroid[r, 1] += cy
        for q in range(nb):
            mem_n[s + bidx[q], 0] = nrm[q, 0]
            mem_n[s + bidx[q], 1] = nrm[q, 1]
        for k in range(m):
            hullP[k] = bidx[hull[k]]
        laguerre_weights_2d(P, rr, n, hullP, m, w, px, py, qx, qy)
        for a in range(n):
            mem_v[s + a] = w[a]


def build_revs(x, radius, pair, kind, force, point, centres, d, laguerre=None, box=None):
    """Stage A for all REVs: returns a dict of member arrays (CSR by REV: the fields of
    Members, tess_volume). box: (box_lo, period) of a periodic box, None for none."""
    N, D = x.shape
    centres = np.ascontiguousarray(centres, dtype=np.int64)
    period = np.zeros(D) if box is None else np.asarray(box[1], np.float64)
    nb_ptr, nb_idx = neighbour_csr(x, d, centres, box)
    pc = ParticleContacts(*contact_csr(N, pair, kind))
    # upper bound on the members: the centre, its d-neighbours, its contact partners
    ub = 1 + np.diff(nb_ptr) + (pc.ptr[centres + 1] - pc.ptr[centres])
    mem_start = np.zeros(centres.size + 1, np.int64)
    np.cumsum(ub, out=mem_start[1:])
    tot = int(mem_start[-1])
    P = 1 if D == 2 else 3
    mem = Members(mem_start, np.zeros(centres.size, np.int64), np.zeros(tot, np.int64),
                  np.zeros(tot, np.bool_), np.zeros((tot, D)), np.zeros((tot, P)),
                  np.zeros((tot, D)))
    tess = np.zeros(centres.size)
    if laguerre is None:   # (ptr, idx, vol) of tessellation.laguerre_pair_volumes
        laguerre = (np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros(0))
    rev_members(x, centres, nb_ptr, nb_idx, pc, force, point, *laguerre, period, mem, tess)
    return dict(mem._asdict(), tess_volume=tess)
