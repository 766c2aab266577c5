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
<T> by ~15 % in a polydisperse packing).

The domain: the bounding box of the spheres (walls and platens are planes there) and,
along the axes of a periodic box, the box itself (minimum images, no bounding planes).

The cells are exact. Cell a is cut from the domain by the power bisectors of the
candidates within a cutoff c (first 2.5 r_max), nearest first (2-d: until the next one
lies beyond the cell's farthest vertex rho; 3-d: those within rho, grown until none is
missing). A particle beyond c has its bisector at least s_c = (c^2 + r_a^2 - r_max^2)/(2c)
from x_a, so it cannot cut the cell when rho < s_c. Where rho >= s_c (a cell in a void of
a loose packing, a rattler), the cell is computed again with the cutoff
c' = rho + sqrt(rho^2 - r_a^2 + r_max^2), for which rho < s_c' holds (more candidates only
shrink the cell), at most twice the previous cutoff per round. In a periodic box the
candidates are the nearest images within L/2.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from common.config import ConfigError
from common.periodic import nearest_image

from .geometry import exact_cell_volume
from .rev import neighbour_csr

FIRST_CUTOFF = 2.5  # x r_max: enough for every cell of a dense packing


@njit(cache=True, inline="always")
def _clip_labelled(px, py, lab, n, ax, ay, b, label, qx, qy, qlab):
    """Polygon (px, py)[:n] ∩ {a.x <= b} into (qx, qy); lab[k]: the plane of the edge
    from vertex k to k + 1 (the new edge on the clip line gets `label`)."""
    m = 0
    if n == 0:
        return 0
    for k in range(n):
        e = (k + 1) % n
        sin = ax * px[k] + ay * py[k] - b
        ein = ax * px[e] + ay * py[e] - b
        if sin <= 0.0:
            qx[m] = px[k]
            qy[m] = py[k]
            qlab[m] = lab[k]
            m += 1
            if ein > 0.0:  # leaves: the edge then runs along the clip line
                t = sin / (sin - ein)
                qx[m] = px[k] + t * (px[e] - px[k])
                qy[m] = py[k] + t * (py[e] - py[k])
                qlab[m] = label
                m += 1
        elif ein <= 0.0:  # enters: the rest of edge k
            t = sin / (sin - ein)
            qx[m] = px[k] + t * (px[e] - px[k])
            qy[m] = py[k] + t * (py[e] - py[k])
            qlab[m] = lab[k]
            m += 1
    return m


@njit(cache=True)
def _cells(x, radius, queries, nb_ptr, nb_idx, cutoff, lo, hi, period, S, rmax, out_idx,
           out_vol, out_cnt, cell_vol, need):
    """The Laguerre cell of every query particle a from its candidates nb (CSR by query):
    V_ab of its neighbours b > a at out_*[nb_ptr[r]:][:out_cnt[r]], its measure in
    cell_vol[r], and need[r] > 0 (the cutoff that makes it exact) where it is not yet."""
    N, D = x.shape
    mmax = 1
    for r in range(queries.size):
        mmax = max(mmax, nb_ptr[r + 1] - nb_ptr[r])
    y = np.empty((mmax, D))
    L = np.empty(mmax)
    off = np.empty(mmax)
    cap = mmax + 2 * D + 8
    px = np.empty(cap)
    py = np.empty(cap)
    qx = np.empty(cap)
    qy = np.empty(cap)
    lab = np.empty(cap, np.int64)
    qlab = np.empty(cap, np.int64)
    An = np.empty((mmax + 2 * D, 3))
    Ao = np.empty(mmax + 2 * D)
    use = np.empty(mmax + 2 * D, np.bool_)
    areas = np.empty(mmax + 2 * D)
    for r in range(queries.size):
        a = queries[r]
        s0 = nb_ptr[r]
        m = nb_ptr[r + 1] - s0
        for q in range(m):   # candidates from x_a, their power bisectors' offsets
            b = nb_idx[s0 + q]
            w2 = 0.0
            for k in range(D):
                y[q, k] = nearest_image(x[b, k] - x[a, k], period[k])
                w2 += y[q, k] ** 2
            L[q] = np.sqrt(w2)
            # a coincident centre has no bisector: never used
            off[q] = (w2 + radius[a] ** 2 - radius[b] ** 2) / (2.0 * L[q]) if w2 > 0.0 \
                else np.inf
        order = np.argsort(off[:m])
        n = 0
        if D == 2:
            # the domain's rectangle, then the bisectors nearest first (exact early exit)
            bx0 = -S if period[0] > 0.0 else lo[0] - x[a, 0]
            bx1 = S if period[0] > 0.0 else hi[0] - x[a, 0]
            by0 = -S if period[1] > 0.0 else lo[1] - x[a, 1]
            by1 = S if period[1] > 0.0 else hi[1] - x[a, 1]
            px[0], py[0], px[1], py[1] = bx0, by0, bx1, by0
            px[2], py[2], px[3], py[3] = bx1, by1, bx0, by1
            lab[:4] = -1
            k_ = 4
            src = True
            for jj in range(m):
                q = order[jj]
                R2 = 0.0
                for v in range(k_):
                    R2 = max(R2, px[v] ** 2 + py[v] ** 2 if src else qx[v] ** 2 + qy[v] ** 2)
                if off[q] > 0.0 and off[q] * off[q] > R2:
                    break
                rhs = 2.0 * off[q] * L[q]
                if src:
                    k_ = _clip_labelled(px, py, lab, k_, 2.0 * y[q, 0], 2.0 * y[q, 1], rhs, q,
                                        qx, qy, qlab)
                else:
                    k_ = _clip_labelled(qx, qy, qlab, k_, 2.0 * y[q, 0], 2.0 * y[q, 1], rhs,
                                        q, px, py, lab)
                src = not src
            if not src:
                px[:k_], py[:k_], lab[:k_] = qx[:k_], qy[:k_], qlab[:k_]
            area = 0.0
            R2 = 0.0
            for v in range(k_):
                e = (v + 1) % k_
                area += 0.5 * (px[v] * py[e] - px[e] * py[v])
                R2 = max(R2, px[v] ** 2 + py[v] ** 2)
                q = lab[v]
                edge = np.sqrt((px[e] - px[v]) ** 2 + (py[e] - py[v]) ** 2)
                if q >= 0 and nb_idx[s0 + q] > a and edge > 0.0:
                    out_idx[s0 + n] = nb_idx[s0 + q]
                    out_vol[s0 + n] = 0.5 * L[q] * edge
                    n += 1
            cell_vol[r] = area
        else:
            for q in range(m):
                for k in range(3):
                    An[q, k] = y[q, k] / L[q] if L[q] > 0.0 else 0.0
                Ao[q] = off[q]
            for k in range(3):   # the domain's box (far planes along periodic axes)
                for sgn in (1.0, -1.0):
                    q = m + 2 * k + (0 if sgn > 0 else 1)
                    An[q] = 0.0
                    An[q, k] = sgn
                    if period[k] > 0.0:
                        Ao[q] = S
                    else:
                        Ao[q] = hi[k] - x[a, k] if sgn > 0 else x[a, k] - lo[k]
            P = m + 6
            near = 0.6 * (radius[a] + rmax)
            for q in range(P):
                use[q] = Ao[q] <= near
            V, R2 = exact_cell_volume(An[:P], Ao[:P], 4.0 * S, S, use[:P], areas[:P])
            for q in range(m):
                if areas[q] > 0.0 and nb_idx[s0 + q] > a:
                    out_idx[s0 + n] = nb_idx[s0 + q]
                    out_vol[s0 + n] = L[q] * areas[q] / 3.0
                    n += 1
            cell_vol[r] = V
        out_cnt[r] = n
        rho2 = R2
        s_c = (cutoff * cutoff + radius[a] ** 2 - rmax * rmax) / (2.0 * cutoff)
        need[r] = 0.0
        if rho2 >= s_c * s_c:
            need[r] = np.sqrt(rho2) + np.sqrt(max(rho2 - radius[a] ** 2 + rmax * rmax, 0.0))


def laguerre_cells(x, radius, box=None):
    """The exact Laguerre tessellation of the packing: (ptr, idx, vol, cell), CSR over the
    particles a of their neighbours b > a with V_ab (2-d: an area), and each cell's
    measure; the cells partition the domain (module docstring). box: (box_lo, period) of a
    periodic box (averaging.periodic_box)."""
    N, D = x.shape
    rmax = float(radius.max())
    period = np.zeros(D) if box is None else np.asarray(box[1], np.float64)
    per = period > 0.0
    lo = (x - radius[:, None]).min(0)
    hi = (x + radius[:, None]).max(0)
    span = np.where(per, period, hi - lo)
    S = 4.0 * float(span.max())
    diag = float(np.sqrt(np.sum(span ** 2)))
    owner, nbr, vol = [], [], []
    cell = np.zeros(N)
    queries = np.arange(N)
    # along a periodic axis the candidates must be single images: within L/2
    half = 0.5 * float(period[per].min()) * (1.0 - 1e-9) if per.any() else np.inf
    cutoff = min(FIRST_CUTOFF * rmax, half)
    while queries.size:
        ptr, idx = neighbour_csr(x, cutoff, queries, box)
        out_idx = np.zeros(idx.size, np.int64)
        out_vol = np.zeros(idx.size)
        cnt = np.zeros(queries.size, np.int64)
        cv = np.zeros(queries.size)
        need = np.zeros(queries.size)
        _cells(x, radius, queries, ptr, idx, cutoff, lo, hi, period, S, rmax, out_idx,
               out_vol, cnt, cv, need)
        if cutoff >= diag:   # every particle was a candidate: exact
            need[:] = 0.0
        done = need == 0.0
        rows = np.repeat(np.nonzero(done)[0], cnt[done])
        first = np.repeat(ptr[:-1][done], cnt[done])
        within = np.arange(rows.size) - np.repeat(np.cumsum(cnt[done]) - cnt[done], cnt[done])
        owner.append(queries[rows])
        nbr.append(out_idx[first + within])
        vol.append(out_vol[first + within])
        cell[queries[done]] = cv[done]
        queries = queries[~done]
        if queries.size and cutoff >= half:
            raise ConfigError("box", f"period {period[per].min():.4g} mm", "a periodic box "
                              "more than twice as wide as the largest Laguerre cell")
        # the cutoff that makes them exact, at most doubled per round (a cell still open
        # to the far bounds of the first round asks for the domain)
        cutoff = min(float(need.max()) * (1.0 + 1e-9), 2.0 * cutoff, half)
    owner, nbr, vol = (np.concatenate(a) for a in (owner, nbr, vol))
    order = np.argsort(owner, kind="stable")
    ptr = np.zeros(N + 1, np.int64)
    np.cumsum(np.bincount(owner, minlength=N), out=ptr[1:])
    return ptr, nbr[order], vol[order], cell


def laguerre_pair_volumes(x, radius, thickness=1.0, box=None):
    """CSR (ptr, idx, vol) over particles a of their Laguerre neighbours b > a and V_ab
    (2-d: area x thickness)."""
    ptr, idx, vol, _ = laguerre_cells(x, radius, box)
    if x.shape[1] == 2:
        vol = vol * thickness
    return ptr, idx, vol
