"""Rubber membrane and confining pressure on the free sides of the biaxial specimen (paper §2.2).

The outermost layer of grains on each side is a membrane: chain (2-d) or surface-network
(3-d) neighbours are linked by the tension-only spring of eq. (8),

    f_m = E_m <|x_i - x_j| - l_ij> n,   l_ij = max(r_i + r_j, initial distance),

which for touching neighbours (every lattice chain) is eq. (8) with l_ij = r_i + r_j; for
neighbours that start apart (polydisperse chains, the 3-d net's diagonals) the rest length is
their initial distance, so the membrane is not pre-tensioned (eq. (8) taken literally would
pull them into contact with E_m x gap). The normal repulsive contact between membrane grains
is the engine's ordinary contact law.

Confining pressure p acts on the chain grains' centres. 2-d, chain i-1, i, i+1 ordered from
the bottom platen to the top one, R the 90° rotation towards the specimen's inside:

    F_i = (p h / 2) [R(x_{i+1} - x_i) + R(x_i - x_{i-1})]

and the two chain ends also carry the strip between their centre and their foot point on the
platen, so the pressures sum to p h x (the chord from platen to platen) exactly and the
membrane covers the whole height between the platens. These F_i are p h times the gradient
of the polygon's area, so the pressure is a conservative load (work -p dV).

3-d: the outer layer's (y, z) Delaunay net, extended to the face rectangle between the
platens and the e3 walls by strips from its hull edges to the planes and corner patches;
the loads are p times the gradient of the volume this surface encloses (pressure_forces_3d).
At a vertex inside the net that is the classic p x (area vector / 3) of its triangles; at the
hull it differs from sharing the strips' area vectors between their ends, which is not a
gradient (its stiffness is not symmetric). Being a gradient, the loads do work -p dV and
their virial is exactly -p V, so the Love-Weber lateral stress equals p in equilibrium (but
for the walls' friction). The loads sum to p x the face area H T.

Topology: the membrane is identified again from the current positions when a link opens
wider than gap_factor x the smallest diameter beyond its rest length (grains can leak), and in
2-d also when the outer layer changes (a grain pushed out through the chain, or a chain grain
pushed inward behind its neighbours); links that persist keep their rest length.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import Delaunay

LEFT, RIGHT = 0, 1


# --------------------------------------------------------------------------- njit kernels
@njit(cache=True)
def membrane_spring_forces(x, links, rest, E_m, force, link_force):
    """Tension-only links of eq. (8): adds into force, writes the force on links[k, 0] into
    link_force[k], returns the stored elastic energy sum E_m/2 <stretch>^2."""
    energy = 0.0
    dim = x.shape[1]
    for k in range(links.shape[0]):
        i = links[k, 0]
        j = links[k, 1]
        dist2 = 0.0
        for a in range(dim):
            dist2 += (x[i, a] - x[j, a]) ** 2
        dist = np.sqrt(dist2)
        stretch = dist - rest[k]
        if stretch <= 0.0 or dist == 0.0:   # <.>: the membrane never pushes
            for a in range(dim):
                link_force[k, a] = 0.0
            continue
        fmag = E_m * stretch
        energy += 0.5 * E_m * stretch * stretch
        for a in range(dim):
            f = -fmag * (x[i, a] - x[j, a]) / dist   # on i, towards j
            link_force[k, a] = f
            force[i, a] += f
            force[j, a] -= f
    return energy


@njit(cache=True)
def pressure_forces_2d(x, chain, inward, p, h, y_bottom, y_top, force, load):
    """F_i = (p h/2)[R(x_{i+1}-x_i) + R(x_i-x_{i-1})] on a chain ordered bottom -> top;
    inward = +1 rotates a tangent (tx, ty) to (ty, -tx) (left side, inside at +x), -1 to
    (-ty, tx) (right side). The ends add the strip to their platen foot point. Adds into
    force and writes each chain grain's load into load[k]."""
    n = chain.shape[0]
    s = 0.5 * p * h
    for k in range(n):
        load[k, 0] = 0.0
        load[k, 1] = 0.0
    for k in range(n - 1):
        i = chain[k]
        j = chain[k + 1]
        tx = x[j, 0] - x[i, 0]
        ty = x[j, 1] - x[i, 1]
        fx = s * inward * ty
        fy = -s * inward * tx
        load[k, 0] += fx
        load[k, 1] += fy
        load[k + 1, 0] += fx
        load[k + 1, 1] += fy
    # strips from the end centres to the platens (vertical segments, platens normal to e2)
    i0 = chain[0]
    load[0, 0] += 2.0 * s * inward * (x[i0, 1] - y_bottom)
    i1 = chain[n - 1]
    load[n - 1, 0] += 2.0 * s * inward * (y_top - x[i1, 1])
    for k in range(n):
        force[chain[k], 0] += load[k, 0]
        force[chain[k], 1] += load[k, 1]


@njit(cache=True)
def pressure_forces_3d(x, members, tri, strips, corners, plane_axis, plane_coord, sgn, p,
                       force, load):
    """Confining pressure on one side's net as the gradient of the enclosed volume:
    load_i = sgn p dI/dx_i with I = integral of (x1 - x1_ref) over the face (y, z) rectangle
    between the platens and the e3 walls, tiled by the net's triangles (x1 linear), the
    strips from the hull edges to their planes (x1 constant across the strip) and the
    corner patches (x1 of the corner grain). sgn = +1 left side, -1 right side. The load is
    conservative (work = -p dV), so the dashpots can settle the specimen; it sums to
    sgn p (H T, ., .) and, at a net vertex whose triangle fan is closed, it equals the
    classic p x (area vector / 3) of the adjacent triangles. plane_axis[w] (1: normal e2,
    2: normal e3) and plane_coord[w] locate the bounding planes; strips[k] = (a, b, w),
    corners[k] = (v, w1, w2) index `members`. Adds into force, writes load (rows = members),
    returns the face integral of x1 (the volume between the surface and the plane x1 = 0)."""
    n = members.shape[0]
    for k in range(n):
        for a in range(3):
            load[k, a] = 0.0
    xref = x[members[0], 0]   # any constant: it shifts I by a node-independent amount
    integral = 0.0
    area_sum = 0.0
    for t in range(tri.shape[0]):
        ia = tri[t, 0]
        ib = tri[t, 1]
        ic = tri[t, 2]
        ya, za = x[members[ia], 1], x[members[ia], 2]
        yb, zb = x[members[ib], 1], x[members[ib], 2]
        yc, zc = x[members[ic], 1], x[members[ic], 2]
        area = 0.5 * ((yb - ya) * (zc - za) - (zb - za) * (yc - ya))
        s = 1.0 if area >= 0.0 else -1.0
        xm = (x[members[ia], 0] + x[members[ib], 0] + x[members[ic], 0]) / 3.0 - xref
        g = s * xm * 0.5
        third = abs(area) / 3.0
        integral += abs(area) * xm
        area_sum += abs(area)
        load[ia, 0] += third
        load[ib, 0] += third
        load[ic, 0] += third
        load[ia, 1] += g * (zb - zc)
        load[ib, 1] += g * (zc - za)
        load[ic, 1] += g * (za - zb)
        load[ia, 2] += g * (yc - yb)
        load[ib, 2] += g * (ya - yc)
        load[ic, 2] += g * (yb - ya)
    for k in range(strips.shape[0]):
        a = strips[k, 0]
        b = strips[k, 1]
        q = plane_axis[strips[k, 2]]         # the strip runs along e_q to its plane
        r = 3 - q                            # and spans the edge along e_r
        P = plane_coord[strips[k, 2]]
        xa = x[members[a], 0] - xref
        xb = x[members[b], 0] - xref
        ga = P - x[members[a], q]
        gb = P - x[members[b], q]
        L = x[members[b], r] - x[members[a], r]
        w = 2.0 * xa * ga + 2.0 * xb * gb + xa * gb + xb * ga
        s = 1.0 if L * (ga + gb) >= 0.0 else -1.0
        integral += s * L * w / 6.0
        area_sum += s * L * (ga + gb) / 2.0
        load[a, 0] += s * L * (2.0 * ga + gb) / 6.0
        load[b, 0] += s * L * (2.0 * gb + ga) / 6.0
        load[a, q] -= s * L * (2.0 * xa + xb) / 6.0
        load[b, q] -= s * L * (2.0 * xb + xa) / 6.0
        load[a, r] -= s * w / 6.0
        load[b, r] += s * w / 6.0
    for k in range(corners.shape[0]):
        v = corners[k, 0]
        q1 = plane_axis[corners[k, 1]]
        q2 = plane_axis[corners[k, 2]]
        g1 = plane_coord[corners[k, 1]] - x[members[v], q1]
        g2 = plane_coord[corners[k, 2]] - x[members[v], q2]
        s = 1.0 if g1 * g2 >= 0.0 else -1.0
        xv = x[members[v], 0] - xref
        integral += s * g1 * g2 * xv
        area_sum += s * g1 * g2
        load[v, 0] += s * g1 * g2
        load[v, q1] -= s * g2 * xv
        load[v, q2] -= s * g1 * xv
    for k in range(n):
        for a in range(3):
            load[k, a] *= sgn * p
            force[members[k], a] += load[k, a]
    return integral + xref * area_sum


@njit(cache=True)
def max_link_opening(x, rest, links):
    """Largest opening |x_i - x_j| - l_ij of a link beyond its rest length (for touching
    neighbours, l_ij = r_i + r_j, the surface gap), and the link's index."""
    worst = -1e300
    where = -1
    for k in range(links.shape[0]):
        i = links[k, 0]
        j = links[k, 1]
        d2 = 0.0
        for a in range(x.shape[1]):
            d2 += (x[i, a] - x[j, a]) ** 2
        g = np.sqrt(d2) - rest[k]
        if g > worst:
            worst = g
            where = k
    return worst, where


# --------------------------------------------------------------------------- chain geometry
def side_layer_2d(x: np.ndarray, radius: np.ndarray, y_bottom: float, y_top: float,
                  side: int, r_min: float | None = None) -> list[int]:
    """The outermost grains of one side in order of height: horizontal rays from outside
    (spaced a quarter of the smallest radius, r_min if given: a subset of the grains must
    be searched with the rays of the whole specimen) each hit one grain first; consecutive
    hits are the chain."""
    sgn = -1.0 if side == LEFT else 1.0
    dy = 0.25 * float(radius.min() if r_min is None else r_min)
    ys = np.arange(y_bottom + 0.5 * dy, y_top, dy)
    dyi = ys[None, :] - x[:, 1:2]                         # (N, rays)
    half = np.sqrt(np.maximum(radius[:, None] ** 2 - dyi**2, 0.0))
    reach = np.where(np.abs(dyi) < radius[:, None], sgn * x[:, 0:1] + half, -np.inf)
    hit = np.argmax(reach, axis=0)                        # farthest-out surface per ray
    hit = hit[np.isfinite(reach[hit, np.arange(len(ys))])]
    chain = [int(hit[0])] if len(hit) else []
    for i in hit[1:]:
        if i != chain[-1]:
            chain.append(int(i))
    seen: set[int] = set()
    return [i for i in chain if not (i in seen or seen.add(i))]   # a grain appears once


def chains_2d(x: np.ndarray, radius: np.ndarray, y_bottom: float, y_top: float,
              r_min: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Left and right membrane chains, each ordered from the bottom platen to the top one:
    the outermost grains of each side in order of height (`side_layer_2d`), plus any grain
    whose centre would lie outside the polygon through the chain centres (a small grain
    nestled between two large ones), inserted at its nearest link. The chain ends are the
    lowest and highest outer grains, the ones touching the platens."""
    left_chain = side_layer_2d(x, radius, y_bottom, y_top, LEFT, r_min)
    right_chain = side_layer_2d(x, radius, y_bottom, y_top, RIGHT, r_min)
    if len(left_chain) < 2 or len(right_chain) < 2:
        raise ValueError("fewer than two grains on a side")
    if set(left_chain) & set(right_chain):
        raise ValueError("the left and right membranes share grains (specimen too narrow)")
    for _ in range(len(x)):
        poly = specimen_polygon_2d(x, left_chain, right_chain, y_bottom, y_top)
        out = points_outside_polygon(x, poly, 0.0)
        out = [int(i) for i in out if i not in left_chain and i not in right_chain]
        if not out:
            break
        for i in out:
            chain = left_chain if x[i, 0] < 0.5 * (x[left_chain, 0].mean()
                                                   + x[right_chain, 0].mean()) else right_chain
            seg = np.array([_segment_distance(x[i], x[chain[k]], x[chain[k + 1]])
                            for k in range(len(chain) - 1)])
            chain.insert(int(np.argmin(seg)) + 1, i)
    return np.asarray(left_chain, dtype=np.int64), np.asarray(right_chain, dtype=np.int64)


def _polygon_distance(p, poly) -> float:
    n = len(poly)
    return min(_segment_distance(p, poly[k], poly[(k + 1) % n]) for k in range(n))


def _segment_distance(p, a, b) -> float:
    e = b - a
    t = 0.0 if e @ e == 0 else float(np.clip((p - a) @ e / (e @ e), 0.0, 1.0))
    return float(np.linalg.norm(p - a - t * e))


def outer_layer_3d(x: np.ndarray, radius: np.ndarray, side: int) -> np.ndarray:
    """Grains of the left (side 0, smallest x) or right outer layer: no other grain lies
    further out within half the contact distance in the (y, z) projection."""
    sgn = -1.0 if side == LEFT else 1.0
    out = []
    yz = x[:, 1:]
    for i in range(x.shape[0]):
        d = np.linalg.norm(yz - yz[i], axis=1)
        shadow = (d < 0.5 * (radius + radius[i])) & (sgn * (x[:, 0] - x[i, 0]) > 0.1 * radius[i])
        if not shadow.any():
            out.append(i)
    return np.asarray(out, dtype=np.int64)


def surface_network_3d(x: np.ndarray, members: np.ndarray):
    """(y, z) Delaunay triangles of the outer layer (indices into members) and its edges.
    Slivers (area below 1e-3 of the median, from collinear grains of a lattice row along
    a wall) are dropped: their long edges would be membrane links across the whole
    specimen, and their area, of either sign as the grains move, would break the tiling of
    the face that the pressure integrates over."""
    yz = x[members][:, 1:]
    tri = Delaunay(yz).simplices.astype(np.int64)
    a = yz[tri[:, 1]] - yz[tri[:, 0]]
    b = yz[tri[:, 2]] - yz[tri[:, 0]]
    area = 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    tri = tri[area > 1e-3 * np.median(area)]
    edges = set()
    for a, b, c in tri:
        for i, j in ((a, b), (b, c), (c, a)):
            edges.add((min(i, j), max(i, j)))
    e = np.array(sorted(edges), dtype=np.int64).reshape(-1, 2)
    return tri, members[e]


def boundary_strips_3d(x: np.ndarray, members: np.ndarray, tri: np.ndarray,
                       plane_point: np.ndarray, plane_normal: np.ndarray):
    """The net's hull edges (a, b) (indices into members) with the bounding plane each faces
    (platens and e3 walls), and the hull corners (v, plane1, plane2) where consecutive edges
    face different planes. Their strips to the planes carry pressure too."""
    count: dict[tuple[int, int], int] = {}
    for t in tri:
        for i, j in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            key = (min(i, j), max(i, j))
            count[key] = count.get(key, 0) + 1
    hull = [k for k, c in count.items() if c == 1]
    xm = x[members]
    strips = []
    for a, b in hull:
        dist = [max(abs((xm[a] - plane_point[w]) @ plane_normal[w]),
                    abs((xm[b] - plane_point[w]) @ plane_normal[w]))
                for w in range(len(plane_point))]
        strips.append((a, b, int(np.argmin(dist))))
    by_vertex: dict[int, set[int]] = {}
    for a, b, w in strips:
        by_vertex.setdefault(a, set()).add(w)
        by_vertex.setdefault(b, set()).add(w)
    corners = [(v, *sorted(ws)[:2]) for v, ws in by_vertex.items() if len(ws) >= 2]
    return (np.array(strips, dtype=np.int64).reshape(-1, 3),
            np.array(corners, dtype=np.int64).reshape(-1, 3))


def plane_axes(point: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(axis, coordinate) of bounding planes normal to e2 or e3 (the platens and the plane
    strain walls), as pressure_forces_3d wants them; other planes are refused."""
    axis = np.argmax(np.abs(normal), axis=1).astype(np.int64)
    if np.any(axis == 0) or np.any(np.abs(normal[np.arange(len(axis)), axis]) != 1.0):
        raise ValueError("the 3-d membrane's bounding planes must be normal to e2 or e3")
    return axis, np.ascontiguousarray(point[np.arange(len(axis)), axis])


def rest_lengths(x: np.ndarray, radius: np.ndarray, links: np.ndarray) -> np.ndarray:
    dist = np.linalg.norm(x[links[:, 0]] - x[links[:, 1]], axis=1)
    return np.maximum(radius[links[:, 0]] + radius[links[:, 1]], dist)


def chain_links(chain: np.ndarray) -> np.ndarray:
    return np.column_stack([chain[:-1], chain[1:]]).astype(np.int64)


def polygon_area(p: np.ndarray) -> float:
    """Signed shoelace area (positive counter-clockwise)."""
    return 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))


def specimen_polygon_2d(x: np.ndarray, left: np.ndarray, right: np.ndarray, y_bottom: float,
                        y_top: float) -> np.ndarray:
    """Counter-clockwise polygon through the membrane centres closed by the platens (the
    chain ends' foot points): the specimen the pressure acts on."""
    pts = [(x[right[0], 0], y_bottom)]
    pts += [tuple(x[i]) for i in right]
    pts += [(x[right[-1], 0], y_top), (x[left[-1], 0], y_top)]
    pts += [tuple(x[i]) for i in left[::-1]]
    pts += [(x[left[0], 0], y_bottom)]
    return np.array(pts)


@njit(cache=True)
def points_outside_polygon(px, poly, margin):
    """Indices of points farther than margin outside a closed polygon (crossing rule)."""
    n = poly.shape[0]
    out = []
    for k in range(px.shape[0]):
        x0 = px[k, 0]
        y0 = px[k, 1]
        inside = False
        dmin = 1e300
        for e in range(n):
            ax, ay = poly[e, 0], poly[e, 1]
            bx, by = poly[(e + 1) % n, 0], poly[(e + 1) % n, 1]
            if (ay > y0) != (by > y0):
                xc = ax + (y0 - ay) * (bx - ax) / (by - ay)
                if x0 < xc:
                    inside = not inside
            ex, ey = bx - ax, by - ay
            L2 = ex * ex + ey * ey
            t = 0.0 if L2 == 0.0 else ((x0 - ax) * ex + (y0 - ay) * ey) / L2
            t = min(1.0, max(0.0, t))
            dx, dy = x0 - ax - t * ex, y0 - ay - t * ey
            dmin = min(dmin, np.sqrt(dx * dx + dy * dy))
        if not inside and dmin > margin:
            out.append(k)
    return np.array(out, dtype=np.int64)


# --------------------------------------------------------------------------- engine hook
class MembraneError(RuntimeError):
    """The membrane broke: a chain cannot be identified, or a grain left the specimen."""

    def __init__(self, step: int, particle: int, cause: str):
        self.step, self.particle, self.cause = step, particle, cause
        super().__init__(f"membrane failure at step {step}, particle {particle}: {cause}")


class Membrane:
    """Engine hook: membrane springs (eq. 8) and confining pressure on both free sides.

    The platens are walls `platens = (bottom, top)` of the simulation (normals +-e2);
    `pressure_ids` are the negative ids the pressure loads carry in the contact rows.
    """

    def __init__(self, x, radius, *, pressure, E_m, thickness, platens, y_bottom, y_top,
                 gap_factor=1.0, pressure_ids=(-100, -101), check_every=50, walls=None):
        self.dim = x.shape[1]
        self.p, self.E_m, self.h = float(pressure), float(E_m), float(thickness or 1.0)
        self.platens = tuple(int(w) for w in platens)
        self.pressure_ids = tuple(int(i) for i in pressure_ids)
        self.gap = gap_factor * 2.0 * float(radius.min())
        self.check_every = int(check_every)
        self.events: list[tuple[int, str]] = []   # (step, what): gaps flagged, re-identified
        self.energy = 0.0
        self.enabled_pressure = True
        self.bounds = None if walls is None else (walls.point.copy(), walls.normal.copy())
        self.links = None
        self.identify(x, radius, y_bottom, y_top)

    # -- topology
    def identify(self, x, radius, y_bottom, y_top):
        """(Re-)build the chains / nets and their links from the current positions; a link
        that was already there keeps its rest length (only new links start unstretched)."""
        if self.dim == 2:
            left, right = chains_2d(x, radius, y_bottom, y_top)
            self.sides = [left, right]
            links = np.vstack([chain_links(left), chain_links(right)])
            self.tri = None
        else:
            self.sides, self.tri, self.strips, self.corners, parts = [], [], [], [], []
            for side in (LEFT, RIGHT):
                members = outer_layer_3d(x, radius, side)
                tri, edges = surface_network_3d(x, members)
                self.sides.append(members)
                self.tri.append(tri)
                st, co = boundary_strips_3d(x, members, tri, *self.bounds)
                self.strips.append(st)
                self.corners.append(co)
                parts.append(edges)
            links = np.vstack(parts)
        links = np.ascontiguousarray(links, dtype=np.int64)
        rest = rest_lengths(x, radius, links)
        if getattr(self, "links", None) is not None:   # links that persist keep their rest
            old = {(int(i), int(j)): r for (i, j), r in zip(self.links, self.rest, strict=True)}
            for k, (i, j) in enumerate(links):
                rest[k] = old.get((int(i), int(j)), old.get((int(j), int(i)), rest[k]))
        self.links, self.rest = links, rest
        self.link_force = np.zeros((len(self.links), self.dim))
        self.loads = [np.zeros((len(s), self.dim)) for s in self.sides]

    def _pressure_3d(self, x, walls, force, loads) -> list[float]:
        axis, coord = plane_axes(walls.point, walls.normal)
        return [pressure_forces_3d(x, self.sides[side], self.tri[side], self.strips[side],
                                   self.corners[side], axis, coord, sgn, self.p, force,
                                   loads[side])
                for side, sgn in ((LEFT, 1.0), (RIGHT, -1.0))]

    def enclosed_volume_3d(self, x, walls) -> float:
        """Volume between the two membrane surfaces (the nets through the grain centres,
        extended to the platens and e3 walls): the volume the pressure acts on."""
        scratch = [np.zeros((len(s), 3)) for s in self.sides]
        left, right = self._pressure_3d(x, walls, np.zeros_like(x), scratch)
        return float(right - left)

    def members(self) -> np.ndarray:
        return np.unique(np.concatenate(self.sides))

    # -- the hook
    def __call__(self, sim) -> None:
        if self.check_every and (sim.step_count + 1) % self.check_every == 0:
            self.check_topology(sim)   # first: the loads below are then the new topology's
        x = sim.particles.x
        self.energy = membrane_spring_forces(x, self.links, self.rest, self.E_m, sim.force,
                                             self.link_force)
        if self.dim == 2:
            yb = sim.walls.point[self.platens[0], 1]
            yt = sim.walls.point[self.platens[1], 1]
            for side, inward in ((LEFT, 1.0), (RIGHT, -1.0)):
                pressure_forces_2d(x, self.sides[side], inward, self.p, self.h, yb, yt,
                                   sim.force, self.loads[side])
        else:
            self._pressure_3d(x, sim.walls, sim.force, self.loads)

    def check_topology(self, sim) -> None:
        """Re-identify the membrane when it no longer wraps the outer layer: a link opened
        wider than the gap limit beyond its rest length (grains can leak through), or, in
        2-d, the outermost layer changed (a grain pushed out through the chain, or a chain
        grain pushed inward behind its neighbours). A change counts when it is clear of the
        rays' resolution: a new outer grain whose centre lies outside the chain polygon, or
        a dropped chain grain lying inside the new polygon by more than a quarter of the
        smallest radius. The outer layer is searched at every 4th check (it costs ~20 ms
        for 3680 grains); 3-d nets are checked for openings only (their outer-layer search
        is O(N^2))."""
        x, r = sim.particles.x, sim.particles.radius
        yb = sim.walls.point[self.platens[0], 1]
        yt = sim.walls.point[self.platens[1], 1]
        opening, k = max_link_opening(x, self.rest, self.links)
        cause = None
        if opening > self.gap:
            i, j = self.links[k]
            cause = f"gap {opening:.4g} mm between {i} and {j}"
        elif self.dim == 2 and (sim.step_count + 1) % (4 * self.check_every) == 0:
            cause = self._outer_layer_change(x, r, yb, yt)   # every 4th check: ~20 ms at 3680
        if cause is None:
            return
        self.events.append((int(sim.step_count), cause))
        try:
            self.identify(x, r, yb, yt)
        except ValueError as err:
            raise MembraneError(sim.step_count, -1, f"chain broken ({err})") from err
        self.events.append((int(sim.step_count), "membrane re-identified"))

    def _outer_layer_change(self, x, r, yb, yt) -> str | None:
        """Why the 2-d outer layer differs from the chains (None if it does not), searched
        among the grains within 3 r_max of either chain."""
        left, right = self.sides
        band = 3.0 * float(r.max())
        near = np.flatnonzero((x[:, 0] < x[left, 0].max() + band)
                              | (x[:, 0] > x[right, 0].min() - band))
        try:
            new = [near[c] for c in chains_2d(x[near], r[near], yb, yt, float(r.min()))]
        except ValueError:
            return None   # the opening check or the escape check will report it
        if all(np.array_equal(a, b) for a, b in zip(new, self.sides, strict=True)):
            return None
        old_poly = specimen_polygon_2d(x, left, right, yb, yt)
        new_poly = specimen_polygon_2d(x, new[0], new[1], yb, yt)
        old_m, new_m = set(np.concatenate(self.sides).tolist()), set(np.concatenate(new).tolist())
        joined = np.array(sorted(new_m - old_m), dtype=np.int64)
        dropped = np.array(sorted(old_m - new_m), dtype=np.int64)
        if len(points_outside_polygon(x[joined], old_poly, 2.0 * float(r.max()))):
            return None   # a grain escaped: the run's escape check stops on it
        out = joined[points_outside_polygon(x[joined], old_poly, 0.0)]
        hidden = [int(i) for i in dropped
                  if not len(points_outside_polygon(x[i:i + 1], new_poly, 0.0))
                  and _polygon_distance(x[i], new_poly) > 0.25 * float(r.min())]
        if not len(out) and not hidden:
            return None
        return (f"outer layer changed: {out.tolist()} pushed out, {hidden} covered by "
                "their neighbours")

    # -- output rows (docs/design.md §4: kind 2 membrane links, kind 3 pressure loads)
    def contact_rows(self, x) -> dict:
        links = self.links
        mid = 0.5 * (x[links[:, 0]] + x[links[:, 1]])
        on = np.linalg.norm(self.link_force, axis=1) > 0.0   # slack links carry no force
        pair = [links[on]]
        force = [self.link_force[on]]
        point = [mid[on]]
        kind = [np.full(on.sum(), 2, np.uint8)]
        for side in (LEFT, RIGHT):
            s = self.sides[side]
            pair.append(np.column_stack([s, np.full(len(s), self.pressure_ids[side])]))
            force.append(self.loads[side])
            point.append(x[s])
            kind.append(np.full(len(s), 3, np.uint8))
        pair = np.vstack(pair).astype(np.int64)
        c = len(pair)
        return {"pair": pair, "force": np.vstack(force), "point": np.vstack(point),
                "state": np.zeros(c, np.uint8), "dissipation": np.zeros(c),
                "kind": np.concatenate(kind)}

    # -- checkpoint
    def state(self) -> dict:
        d = {"links": self.links, "rest": self.rest, "n_sides": len(self.sides)}
        for k, s in enumerate(self.sides):
            d[f"side{k}"] = s
            if self.tri is not None:
                d[f"tri{k}"] = self.tri[k]
                d[f"strips{k}"] = self.strips[k]
                d[f"corners{k}"] = self.corners[k]
        return d

    def checkpoint(self) -> tuple[dict, dict]:
        """(JSON-able settings, arrays) from which `restore` rebuilds this membrane."""
        meta = {"dim": self.dim, "p": self.p, "E_m": self.E_m, "h": self.h,
                "platens": self.platens, "pressure_ids": self.pressure_ids, "gap": self.gap,
                "check_every": self.check_every, "events": self.events,
                "enabled_pressure": self.enabled_pressure}
        arrays = self.state()
        if self.bounds is not None:  # the walls a 3-d re-identification clips the net to
            arrays["bounds_point"], arrays["bounds_normal"] = self.bounds
        return meta, arrays

    @classmethod
    def restore(cls, meta: dict, arrays: dict) -> Membrane:
        """The membrane of a checkpoint, in the state it was saved (no re-identification)."""
        m = cls.__new__(cls)
        m.dim, m.p, m.E_m, m.h = int(meta["dim"]), meta["p"], meta["E_m"], meta["h"]
        m.platens, m.pressure_ids = tuple(meta["platens"]), tuple(meta["pressure_ids"])
        m.gap, m.check_every = meta["gap"], meta["check_every"]
        m.events = [tuple(e) for e in meta["events"]]
        m.enabled_pressure = meta.get("enabled_pressure", True)
        m.energy = 0.0
        m.bounds = ((np.asarray(arrays["bounds_point"]), np.asarray(arrays["bounds_normal"]))
                    if "bounds_point" in arrays else None)
        m.load_state(arrays)
        return m

    def load_state(self, d: dict) -> None:
        self.links = np.ascontiguousarray(d["links"], dtype=np.int64)
        self.rest = np.asarray(d["rest"], dtype=float).copy()
        self.sides = [np.asarray(d[f"side{k}"], dtype=np.int64) for k in range(int(d["n_sides"]))]
        self.tri = ([np.asarray(d[f"tri{k}"], dtype=np.int64) for k in range(len(self.sides))]
                    if self.dim == 3 else None)
        if self.dim == 3:
            self.strips = [np.asarray(d[f"strips{k}"], dtype=np.int64).reshape(-1, 3)
                           for k in range(len(self.sides))]
            self.corners = [np.asarray(d[f"corners{k}"], dtype=np.int64).reshape(-1, 3)
                            for k in range(len(self.sides))]
        self.link_force = np.zeros((len(self.links), self.dim))
        self.loads = [np.zeros((len(s), self.dim)) for s in self.sides]
