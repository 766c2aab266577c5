"""Contact-associated tessellation volumes (the `--volume tessellation` option).

Why: eq. (17) with the paper's V_R (the polygon through the boundary centres) is biased.
For a REV whose particles are each in force equilibrium, sum_B f^(i) (x) x^(i) equals the
Love-Weber sum over the REV's *internal* contacts, sum_c f_c (x) (x_b - x_a); a uniform
stress sigma puts sigma V_c into each contact, with V_c the contact's share of space, but the
hull through the boundary centres is smaller than the sum of those shares (a hexagonal
lattice at d = one diameter: 4 particle cells of contacts in 3 cells of hull area, so
<T> = 4/3 sigma). The unbiased volume is V_tess = sum over internal contacts of
V_c = |x_a - x_b| |F_ab| / D, with F_ab the facet shared by the Laguerre (power) cells of
a and b in the whole packing (the double pyramid over the facet; the facet is normal to the
branch, and the V_c of all Laguerre neighbours add up to the cells' volume). Non-touching
Laguerre neighbours carry no force and no volume. A facet on the specimen's free surface
is unbounded; it is cut at the neighbour search radius (2 largest diameters).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .geometry import plane_facet_area
from .rev import neighbour_csr


@njit(cache=True)
def _facet_volumes(x, radius, pair, kind, nb_ptr, nb_idx, S, h, out):
    C = pair.shape[0]
    D = x.shape[1]
    mmax = 1
    for a in range(nb_ptr.size - 1):
        mmax = max(mmax, nb_ptr[a + 1] - nb_ptr[a] + 1)
    use = np.ones(mmax, np.bool_)
    px = np.empty(mmax + 8)
    py = np.empty(mmax + 8)
    qx = np.empty(mmax + 8)
    qy = np.empty(mmax + 8)
    for k in range(C):
        out[k] = 0.0
        a = pair[k, 0]
        b = pair[k, 1]
        if kind[k] != 0 or b < 0:
            continue
        yb = x[b] - x[a]
        L = np.sqrt(np.sum(yb * yb))
        if L == 0.0:
            continue
        e = yb / L
        s_star = (L * L + radius[a] ** 2 - radius[b] ** 2) / (2.0 * L)
        if D == 2:
            tx, ty = -e[1], e[0]
            y0x, y0y = s_star * e[0], s_star * e[1]
            lo, hi = -S, S
            for q in range(nb_ptr[a], nb_ptr[a + 1]):
                j = nb_idx[q]
                if j == b:
                    continue
                ykx = x[j, 0] - x[a, 0]
                yky = x[j, 1] - x[a, 1]
                rhs = ykx * ykx + yky * yky - radius[j] ** 2 + radius[a] ** 2
                al = 2.0 * (ykx * tx + yky * ty)
                be = rhs - 2.0 * (ykx * y0x + yky * y0y)
                if abs(al) < 1e-300:
                    if be < 0.0:
                        hi = lo
                elif al > 0.0:
                    hi = min(hi, be / al)
                else:
                    lo = max(lo, be / al)
            out[k] = 0.5 * L * max(hi - lo, 0.0) * h
        else:
            m = nb_ptr[a + 1] - nb_ptr[a]
            An = np.empty((m + 1, 3))
            Ao = np.empty(m + 1)
            An[0] = e
            Ao[0] = s_star
            q2 = 1
            for q in range(nb_ptr[a], nb_ptr[a + 1]):
                j = nb_idx[q]
                if j == b:
                    continue
                yk = x[j] - x[a]
                nk = np.sqrt(np.sum(yk * yk))
                An[q2] = yk / nk
                Ao[q2] = (nk * nk - radius[j] ** 2 + radius[a] ** 2) / (2.0 * nk)
                q2 += 1
            out[k] = L * plane_facet_area(An[0], Ao[0], An[:q2], Ao[:q2], 0, S, use[:q2],
                                          px, py, qx, qy)[0] / 3.0


def contact_volumes(x, radius, pair, kind, thickness=1.0):
    """V_c per contact row (0 for rows that are not particle contacts); 2-d volumes are
    areas times the thickness."""
    rc = 4.0 * float(radius.max())
    nb_ptr, nb_idx = neighbour_csr(x, rc)
    out = np.zeros(pair.shape[0])
    h = thickness if x.shape[1] == 2 else 1.0
    _facet_volumes(x, radius, np.ascontiguousarray(pair, dtype=np.int64), kind,
                   nb_ptr, nb_idx, rc, h, out)
    return out
