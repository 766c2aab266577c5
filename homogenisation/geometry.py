"""REV geometry: boundary polygon / surface, boundary-measure normals, Laguerre weights.

All kernels work in coordinates relative to the REV's centre particle (docs/design.md §5).

Boundary ∂R [choice]: the convex hull of the boundary particles' centres (2-d: a polygon,
3-d: a triangulated surface). Why the hull and not an angular ordering around the centre:
the hull is unique, never self-intersecting, defined for REVs cut by a wall (where the
centre itself is a boundary particle and an angle about it is meaningless), and convex, so
that the Laguerre cells can be clipped to it by half-planes. Boundary particles strictly
inside the hull (or on an edge between two hull vertices) get a zero normal.

Exactness of eq. (19) for the hull (the proof the sums rest on): let the hull vertices
x_k carry n_k = 1/2 (N_{k-1,k} + N_{k,k+1}) (2-d; N_e = outward edge normal x edge
length) or n_k = sum over incident triangles of a_f / 3 (3-d; a_f = outward area vector).
Any field linear in x is integrated exactly over a straight edge / flat triangle by the
vertex mean, so sum_k g(x_k) (x) n_k = oint g (x) n da for every affine g; with Gauss,
oint x (x) n da = V_R I. Hence sum_k u(x_k) (x) n_k = V_R H for u = H x + c, exactly,
for any convex (indeed any closed, consistently oriented) polygon or surface; together with
sum v_R = V_R (the clipped Laguerre cells partition the hull) eq. (19) returns H + E.phi
to round-off.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _lex_less(ax, ay, bx, by):
    return ax < bx or (ax == bx and ay < by)


@njit(cache=True)
def convex_hull_2d(P, n, out, order, H):
    """Indices (into P[:n]) of the strict convex hull, counter-clockwise, written to `out`.

    Andrew's monotone chain; collinear points are dropped. `order` (n) and `H` (2n + 1)
    are work buffers. Returns the vertex count (< 3 for degenerate input)."""
    for a in range(n):
        order[a] = a
    for a in range(1, n):  # insertion sort, n is small (REV boundary)
        j = a
        while j > 0 and _lex_less(P[order[j], 0], P[order[j], 1],
                                  P[order[j - 1], 0], P[order[j - 1], 1]):
            order[j], order[j - 1] = order[j - 1], order[j]
            j -= 1
    if n < 3:
        for a in range(n):
            out[a] = order[a]
        return n
    k = 0
    for a in range(n):
        p = order[a]
        while k >= 2 and _cross(P, H[k - 2], H[k - 1], p) <= 0.0:
            k -= 1
        H[k] = p
        k += 1
    lower = k + 1
    for a in range(n - 2, -1, -1):
        p = order[a]
        while k >= lower and _cross(P, H[k - 2], H[k - 1], p) <= 0.0:
            k -= 1
        H[k] = p
        k += 1
    m = k - 1
    for a in range(m):
        out[a] = H[a]
    return m


@njit(cache=True)
def _cross(P, o, a, b):
    return ((P[a, 0] - P[o, 0]) * (P[b, 1] - P[o, 1])
            - (P[a, 1] - P[o, 1]) * (P[b, 0] - P[o, 0]))


@njit(cache=True)
def polygon_area_normals(P, hull, m, normals):
    """Area, centroid of the CCW polygon P[hull[:m]] and the vertex normals carrying
    half of each adjacent edge's outward normal x length (added into normals[hull[k]])."""
    A = 0.0
    cx = 0.0
    cy = 0.0
    for k in range(m):
        a = hull[k]
        b = hull[(k + 1) % m]
        ax, ay = P[a, 0], P[a, 1]
        bx, by = P[b, 0], P[b, 1]
        cr = ax * by - bx * ay
        A += 0.5 * cr
        cx += (ax + bx) * cr
        cy += (ay + by) * cr
        # outward normal x length of a CCW edge: the edge vector rotated by -90 degrees
        nx = by - ay
        ny = -(bx - ax)
        normals[a, 0] += 0.5 * nx
        normals[a, 1] += 0.5 * ny
        normals[b, 0] += 0.5 * nx
        normals[b, 1] += 0.5 * ny
    if A != 0.0:
        cx /= 6.0 * A
        cy /= 6.0 * A
    return A, cx, cy


@njit(cache=True)
def clip_halfplane(px, py, n, ax, ay, b, qx, qy):
    """Sutherland-Hodgman: polygon (px, py)[:n] ∩ {a.x <= b} written to (qx, qy)."""
    m = 0
    if n == 0:
        return 0
    sx = px[n - 1]
    sy = py[n - 1]
    sin = ax * sx + ay * sy - b
    for k in range(n):
        ex = px[k]
        ey = py[k]
        ein = ax * ex + ay * ey - b
        if ein <= 0.0:
            if sin > 0.0:
                t = sin / (sin - ein)
                qx[m] = sx + t * (ex - sx)
                qy[m] = sy + t * (ey - sy)
                m += 1
            qx[m] = ex
            qy[m] = ey
            m += 1
        elif sin <= 0.0:
            t = sin / (sin - ein)
            qx[m] = sx + t * (ex - sx)
            qy[m] = sy + t * (ey - sy)
            m += 1
        sx, sy, sin = ex, ey, ein
    return m


@njit(cache=True)
def _area(px, py, n):
    A = 0.0
    for k in range(n):
        j = (k + 1) % n
        A += px[k] * py[j] - px[j] * py[k]
    return 0.5 * A


@njit(cache=True)
def laguerre_weights_2d(P, r, n, hull, m, weights, px, py, qx, qy):
    """Areas of the Laguerre (power) cells of the REV particles P[:n] (radii r) clipped to
    the convex polygon P[hull[:m]]; they partition it, so sum(weights) = polygon area.
    px, py, qx, qy: work buffers of length >= m + n + 4.

    The bisectors of cell i are applied nearest first; once one lies farther from x_i than
    every vertex of the clipped polygon, no later one can cut it (exact early exit)."""
    dist = np.empty(n)
    for i in range(n):
        k = 0
        for a in range(m):
            px[k] = P[hull[a], 0]
            py[k] = P[hull[a], 1]
            k += 1
        for j in range(n):
            if j == i:
                dist[j] = np.inf
                continue
            w = np.sqrt((P[j, 0] - P[i, 0]) ** 2 + (P[j, 1] - P[i, 1]) ** 2)
            dist[j] = (w * w + r[i] ** 2 - r[j] ** 2) / (2.0 * w) if w > 0.0 else -np.inf
        order = np.argsort(dist)
        src = True  # the current polygon lives in (px, py)
        for jj in range(n - 1):
            j = order[jj]
            if k == 0:
                break
            R2 = 0.0
            for a in range(k):
                if src:
                    R2 = max(R2, (px[a] - P[i, 0]) ** 2 + (py[a] - P[i, 1]) ** 2)
                else:
                    R2 = max(R2, (qx[a] - P[i, 0]) ** 2 + (qy[a] - P[i, 1]) ** 2)
            if dist[j] > 0.0 and dist[j] * dist[j] > R2:
                break
            # power(x, i) <= power(x, j): 2 (x_j - x_i).x <= |x_j|^2 - |x_i|^2 - r_j^2 + r_i^2
            ax = 2.0 * (P[j, 0] - P[i, 0])
            ay = 2.0 * (P[j, 1] - P[i, 1])
            b = (P[j, 0] ** 2 + P[j, 1] ** 2 - P[i, 0] ** 2 - P[i, 1] ** 2
                 - r[j] ** 2 + r[i] ** 2)
            if src:
                k = clip_halfplane(px, py, k, ax, ay, b, qx, qy)
            else:
                k = clip_halfplane(qx, qy, k, ax, ay, b, px, py)
            src = not src
        if k < 3:
            weights[i] = 0.0
        elif src:
            weights[i] = _area(px, py, k)
        else:
            weights[i] = _area(qx, qy, k)


@njit(cache=True)
def plane_facet_area(nk, ok, An, Ao, k, S, use, px, py, qx, qy):
    """Area of the facet {n_k.y = o_k} of the convex polytope {A_l.y <= o_l for the planes
    l with use[l]} (unit normals), and the largest squared distance of its vertices from
    the origin. Exact duplicates of plane k with a lower index own the facet.
    px, py, qx, qy: work buffers of length >= number of planes + 8."""
    # orthonormal basis (t1, t2) of the plane
    if abs(nk[0]) < 0.9:
        t10, t11, t12 = 0.0, -nk[2], nk[1]
    else:
        t10, t11, t12 = -nk[2], 0.0, nk[0]
    tn = np.sqrt(t10 * t10 + t11 * t11 + t12 * t12)
    t10 /= tn
    t11 /= tn
    t12 /= tn
    t20 = nk[1] * t12 - nk[2] * t11
    t21 = nk[2] * t10 - nk[0] * t12
    t22 = nk[0] * t11 - nk[1] * t10
    L = An.shape[0]
    px[0], py[0] = -S, -S
    px[1], py[1] = S, -S
    px[2], py[2] = S, S
    px[3], py[3] = -S, S
    m = 4
    tol = 1e-12 * S
    src = True
    for l in range(L):
        if l == k or not use[l]:
            continue
        nl = An[l]
        dot = nl[0] * nk[0] + nl[1] * nk[1] + nl[2] * nk[2]
        if dot > 1.0 - 1e-12:  # parallel, same orientation
            if Ao[l] < ok - tol or (abs(Ao[l] - ok) <= tol and l < k):
                return 0.0, 0.0
            continue
        if dot < -1.0 + 1e-12:  # antiparallel: a slab of thickness o_k + o_l
            if ok + Ao[l] <= tol:  # empty or flat: no facet (both sides agree)
                return 0.0, 0.0
            continue
        a1 = nl[0] * t10 + nl[1] * t11 + nl[2] * t12
        a2 = nl[0] * t20 + nl[1] * t21 + nl[2] * t22
        b = Ao[l] - ok * dot   # n_l . p0 with p0 = o_k n_k
        if src:
            m = clip_halfplane(px, py, m, a1, a2, b, qx, qy)
        else:
            m = clip_halfplane(qx, qy, m, a1, a2, b, px, py)
        src = not src
        if m == 0:
            return 0.0, 0.0
    if m < 3:
        return 0.0, 0.0
    R2 = 0.0
    if src:
        for a in range(m):   # |p0 + s t1 + t t2|^2 = o_k^2 + s^2 + t^2
            R2 = max(R2, ok * ok + px[a] ** 2 + py[a] ** 2)
        return _area(px, py, m), R2
    for a in range(m):
        R2 = max(R2, ok * ok + qx[a] ** 2 + qy[a] ** 2)
    return _area(qx, qy, m), R2


@njit(cache=True)
def polytope_volume(An, Ao, S, use, areas):
    """Volume of the bounded convex polytope {A_l.y <= o_l, use[l]} (unit normals, S
    bounds it): V = 1/3 sum_k o_k |F_k| (divergence theorem, valid for any origin), and
    the largest squared distance of a vertex from the origin; the facet areas |F_k| into
    areas (0 for the planes not used)."""
    V = 0.0
    R2 = 0.0
    cap = An.shape[0] + 8
    px = np.empty(cap)
    py = np.empty(cap)
    qx = np.empty(cap)
    qy = np.empty(cap)
    for k in range(An.shape[0]):
        areas[k] = 0.0
        if use[k]:
            a, r2 = plane_facet_area(An[k], Ao[k], An, Ao, k, S, use, px, py, qx, qy)
            areas[k] = a
            V += Ao[k] * a
            R2 = max(R2, r2)
    return V / 3.0, R2


@njit(cache=True)
def exact_cell_volume(An, Ao, S, tol_scale, use, areas):
    """polytope_volume of a Laguerre cell whose candidate planes `use` start as a subset:
    a plane farther from the centre than every vertex of the current polytope cannot cut
    it, so add the planes nearer than the farthest vertex and repeat until none is
    missing (exact; usually one pass). Returns the volume and the farthest vertex's
    squared distance."""
    while True:
        V, R2 = polytope_volume(An, Ao, S, use, areas)
        R = np.sqrt(R2) * (1.0 + 1e-9) + 1e-12 * tol_scale
        added = False
        for q in range(An.shape[0]):
            if not use[q] and Ao[q] <= R:
                use[q] = True
                added = True
        if not added:
            return V, R2


@njit(cache=True)
def laguerre_weights_3d(P, r, Hn, Ho, weights):
    """Volumes of the Laguerre cells of the REV particles P (radii r) clipped to the convex
    polytope {Hn.y <= Ho} (the hull's facet planes); they partition it.

    Per cell, in coordinates centred on particle i: start from the planes nearer than
    0.6 (r_i + r_max); a plane farther from x_i than every vertex of the current polytope
    cannot cut it, so add the planes nearer than the farthest vertex and repeat until
    none is missing (exact; usually one pass)."""
    n = P.shape[0]
    F = Hn.shape[0]
    L = F + n - 1
    An = np.empty((L, 3))
    Ao = np.empty(L)
    use = np.empty(L, np.bool_)
    areas = np.empty(L)
    S = 0.0
    rmax = 0.0
    for i in range(n):
        rmax = max(rmax, r[i])
        for c in range(3):
            S = max(S, 2.0 * abs(P[i, c]) + 2.0 * r[i])
    S *= 2.0
    for i in range(n):
        for f in range(F):   # hull planes shifted to the origin x_i
            An[f] = Hn[f]
            Ao[f] = Ho[f] - (Hn[f, 0] * P[i, 0] + Hn[f, 1] * P[i, 1] + Hn[f, 2] * P[i, 2])
        q = F
        for j in range(n):
            if j == i:
                continue
            w = 0.0
            for c in range(3):
                An[q, c] = P[j, c] - P[i, c]
                w += An[q, c] ** 2
            w = np.sqrt(w)
            for c in range(3):
                An[q, c] /= w
            # power bisector at distance (|y_j|^2 + r_i^2 - r_j^2) / (2 |y_j|) from x_i
            Ao[q] = (w * w + r[i] ** 2 - r[j] ** 2) / (2.0 * w)
            q += 1
        near = 0.6 * (r[i] + rmax)
        for l in range(L):
            use[l] = Ao[l] <= near
        weights[i] = exact_cell_volume(An, Ao, S, S, use, areas)[0]


@njit(cache=True)
def _hull_measures(P, tri, eq, normals):
    """Vertex normals (a_f / 3 of each incident triangle, outward by the facet equation),
    volume and centroid of the closed triangulated hull."""
    V = 0.0
    cx = np.zeros(3)
    for f in range(tri.shape[0]):
        a = P[tri[f, 0]]
        b = P[tri[f, 1]]
        c = P[tri[f, 2]]
        u0, u1, u2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
        v0, v1, v2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
        av0 = 0.5 * (u1 * v2 - u2 * v1)
        av1 = 0.5 * (u2 * v0 - u0 * v2)
        av2 = 0.5 * (u0 * v1 - u1 * v0)
        sg = 1.0 if av0 * eq[f, 0] + av1 * eq[f, 1] + av2 * eq[f, 2] >= 0.0 else -1.0
        av0 *= sg
        av1 *= sg
        av2 *= sg
        for k in range(3):
            v = tri[f, k]
            normals[v, 0] += av0 / 3.0
            normals[v, 1] += av1 / 3.0
            normals[v, 2] += av2 / 3.0
        # tetrahedron (origin, a, b, c), oriented outward
        vt = ((a[0] + b[0] + c[0]) * av0 + (a[1] + b[1] + c[1]) * av1
              + (a[2] + b[2] + c[2]) * av2) / 9.0
        V += vt
        for k in range(3):
            cx[k] += vt * (a[k] + b[k] + c[k]) / 4.0
    if V > 0.0:
        cx /= V
    return V, cx


def hull_3d(P):
    """Convex hull of the boundary centres P (B x 3): (vertex normals B x 3 carrying a_f/3
    of each incident triangle, volume, centroid, facet planes (normals, offsets)), or None
    when the points are degenerate (coplanar, < 4)."""
    from scipy.spatial import ConvexHull, QhullError

    if P.shape[0] < 4:
        return None
    try:
        hull = ConvexHull(P)
    except (QhullError, ValueError):
        return None
    eq = hull.equations
    normals = np.zeros_like(P)
    V, centroid = _hull_measures(P, hull.simplices.astype(np.int64), eq, normals)
    return normals, V, centroid, np.ascontiguousarray(eq[:, :3]), np.ascontiguousarray(-eq[:, 3])
