"""Tessellation volumes of REVs (the `--volume tessellation` option).

Why: eq. (17) with the paper's V_R (the polygon through the boundary centres) is biased.
For a REV whose particles are each in force equilibrium, sum_B f^(i) (x) x^(i) equals the
Love-Weber sum over the REV's *internal* contacts, sum_c f_c (x) (x_b - x_a). Under a
uniform stress sigma that sum is sigma times the volume the internal contact network spans,
but the hull through the boundary centres is smaller (a hexagonal lattice at d = one
diameter: 4 particle cells of contacts in 3 cells of hull area, so <T> = 4/3 sigma).

The volume spanned: decompose space by the Laguerre (power) tessellation of the whole
packing; the pair (a, b) of Laguerre neighbours owns the double pyramid over their shared
facet F_ab, of volume V_ab = |x_a - x_b| |F_ab| / D (the facet is normal to the branch; the
V_ab of a cell's neighbours add up to the cell's volume). V_tess of a REV is the sum of V_ab
over the pairs with both particles in the REV: touching pairs and also non-touching
Laguerre neighbours, whose pyramids are the REV's voids (leaving them out overestimates
<T> by ~15 % in a polydisperse packing). The cells are bounded by the specimen's bounding box
(walls and platens are planes there); candidate neighbours lie within 2.5 and clipping
neighbours within 4 largest radii (dense packings; a looser one would need a regular
triangulation).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .geometry import plane_facet_area
from .rev import neighbour_csr


@njit(cache=True, inline="always")
def _clip(al, be, tlo, thi):
    """Clip the segment parameter range [tlo, thi] by the half-line al * t <= be."""
    if abs(al) < 1e-300:
        if be < 0.0:
            thi = tlo
    elif al > 0.0:
        thi = min(thi, be / al)
    else:
        tlo = max(tlo, be / al)
    return tlo, thi


@njit(cache=True)
def _pair_volumes(x, radius, nb_ptr, nb_idx, rc_pair, lo, hi, S, lag_cnt, lag_idx, lag_vol,
                  fill):
    """For every particle a and candidate neighbour b > a: V_ab (0 if not Laguerre
    neighbours). fill=False counts the candidates into lag_cnt; fill=True writes them."""
    N, D = x.shape
    mmax = 1
    for a in range(N):
        mmax = max(mmax, nb_ptr[a + 1] - nb_ptr[a] + 1 + 2 * D)
    use = np.ones(mmax, np.bool_)
    px = np.empty(mmax + 8)
    py = np.empty(mmax + 8)
    qx = np.empty(mmax + 8)
    qy = np.empty(mmax + 8)
    An = np.empty((mmax, 3))
    Ao = np.empty(mmax)
    for a in range(N):
        n = 0
        for q0 in range(nb_ptr[a], nb_ptr[a + 1]):
            b = nb_idx[q0]
            if b <= a:
                continue
            yb = x[b] - x[a]
            L = np.sqrt(np.sum(yb * yb))
            if L > rc_pair or L == 0.0:
                continue
            if not fill:
                n += 1
                continue
            e = yb / L
            # the power bisector lies at s* from x_a along the branch
            s_star = (L * L + radius[a] ** 2 - radius[b] ** 2) / (2.0 * L)
            vol = 0.0
            if D == 2:
                tx, ty = -e[1], e[0]
                y0x, y0y = s_star * e[0], s_star * e[1]
                tlo, thi = -S, S
                for q in range(nb_ptr[a], nb_ptr[a + 1]):
                    j = nb_idx[q]
                    if j == b:
                        continue
                    ykx = x[j, 0] - x[a, 0]
                    yky = x[j, 1] - x[a, 1]
                    rhs = ykx * ykx + yky * yky - radius[j] ** 2 + radius[a] ** 2
                    tlo, thi = _clip(2.0 * (ykx * tx + yky * ty),
                                     rhs - 2.0 * (ykx * y0x + yky * y0y), tlo, thi)
                for k in range(2):  # bounding box: lo_k <= x_k <= hi_k
                    tk = tx if k == 0 else ty
                    yk = y0x if k == 0 else y0y
                    for bound, sgn in ((hi[k] - x[a, k], 1.0), (lo[k] - x[a, k], -1.0)):
                        tlo, thi = _clip(sgn * tk, sgn * (bound - yk), tlo, thi)
                vol = 0.5 * L * max(thi - tlo, 0.0)
            else:
                An[0] = e
                Ao[0] = s_star
                m = 1
                for q in range(nb_ptr[a], nb_ptr[a + 1]):
                    j = nb_idx[q]
                    if j == b:
                        continue
                    yk = x[j] - x[a]
                    nk = np.sqrt(np.sum(yk * yk))
                    An[m] = yk / nk
                    Ao[m] = (nk * nk - radius[j] ** 2 + radius[a] ** 2) / (2.0 * nk)
                    m += 1
                for k in range(3):
                    An[m] = 0.0
                    An[m, k] = 1.0
                    Ao[m] = hi[k] - x[a, k]
                    m += 1
                    An[m] = 0.0
                    An[m, k] = -1.0
                    Ao[m] = x[a, k] - lo[k]
                    m += 1
                vol = L * plane_facet_area(An[0], Ao[0], An[:m], Ao[:m], 0, S, use[:m],
                                           px, py, qx, qy)[0] / 3.0
            lag_idx[lag_cnt[a] + n] = b
            lag_vol[lag_cnt[a] + n] = vol
            n += 1
        if not fill:
            lag_cnt[a] = n


def laguerre_pair_volumes(x, radius, thickness=1.0):
    """CSR (ptr, idx, vol) over particles a of the candidate neighbours b > a and V_ab
    (2-d: area x thickness; 0 for candidates that are not Laguerre neighbours)."""
    N, D = x.shape
    rmax = float(radius.max())
    nb_ptr, nb_idx = neighbour_csr(x, 4.0 * rmax)
    lo = (x - radius[:, None]).min(0)
    hi = (x + radius[:, None]).max(0)
    S = 4.0 * float(np.max(hi - lo))
    cnt = np.zeros(N, np.int64)
    dummy_i = np.zeros(1, np.int64)
    dummy_v = np.zeros(1)
    _pair_volumes(x, radius, nb_ptr, nb_idx, 2.5 * rmax, lo, hi, S, cnt, dummy_i, dummy_v,
                  False)
    ptr = np.zeros(N + 1, np.int64)
    np.cumsum(cnt, out=ptr[1:])
    idx = np.zeros(int(ptr[-1]), np.int64)
    vol = np.zeros(int(ptr[-1]))
    _pair_volumes(x, radius, nb_ptr, nb_idx, 2.5 * rmax, lo, hi, S, ptr[:-1].copy(), idx,
                  vol, True)
    if D == 2:
        vol *= thickness
    return ptr, idx, vol
