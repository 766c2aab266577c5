"""O(N) Verlet neighbour list with a skin, built from a cell list (docs/design.md §3).

A pair (i, j) enters the list when |x_i - x_j| < r_i + r_j + skin. The list is rebuilt only
when some particle has moved (plus grown) by more than skin/2 since the last build, which
guarantees no contact is missed in between.

Walls: each particle keeps the walls closer than r_i + skin; a wall that travels more than
skin/2 (a platen) also triggers a rebuild.

Periodic boxes (walls.PeriodicBox): along a periodic axis the grid holds a whole number of
cells over the box, particles are binned by their position wrapped into the box and
distances are those of the nearest images; the positions themselves are never wrapped (the
force kernel takes nearest images too). A box must be longer than 2 (2 r_max + skin), so
that a neighbour has one image within reach.

Polydispersity (size ratio 10 and more): the cell size comes from the mean diameter, and
each pair is searched for by its LARGER particle only, over the cells within its own reach
2 r_i + skin (ties broken by index). A small grain therefore scans only nearby cells while
the few large grains scan wider boxes; the work stays O(N) for any size ratio, and the
result is exactly the brute-force pair set (tests/dem/test_dem_neighbours.py).

The list is a half list in CSR form, rows by the smaller index: nbr[row[i]:row[i+1]] are the
j > i of particle i. The transposed index (tr_row, tr_slot) lists for each j the slots where
it is the second particle, so forces can be gathered without write conflicts. Contact
history lives in the slots and is carried over a rebuild by pair id (transfer_history).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from common.periodic import minimum_image, nearest_image, wrap_into_box


class PairList(NamedTuple):
    """The neighbour list as the force and gather kernels read it (INDEX entries)."""

    row: np.ndarray  # (N + 1,) CSR rows by the smaller index: nbr[row[i]:row[i+1]] > i
    nbr: np.ndarray  # (M,) second particle of each slot
    tr_row: np.ndarray  # (N + 1,) transpose: the slots where j is the second particle
    tr_slot: np.ndarray  # (M,)
    wrow: np.ndarray  # (N + 1,) CSR of each particle's wall candidates
    wnbr: np.ndarray  # wall ids
    incoming: np.ndarray  # (N,) uint8: j may be the second particle of an open contact


@njit(cache=True, error_model="numpy")
def _cell_grid(x, h, n_max_cells, box_lo, period):
    """Origin, cell counts and widths of the grid: cells of width h over the cloud, or a
    whole number of cells of width >= h over the box along a periodic axis (period > 0)."""
    n, dim = x.shape
    lo = np.empty(dim)
    nc = np.empty(dim, np.int64)
    hc = np.empty(dim)
    for d in range(dim):
        lo[d] = box_lo[d] if period[d] > 0.0 else x[:, d].min()
    while True:
        total = 1
        for d in range(dim):
            if period[d] > 0.0:
                nc[d] = max(int(period[d] / h), 1)
                hc[d] = period[d] / nc[d]
            else:
                nc[d] = int((x[:, d].max() - lo[d]) / h) + 1
                hc[d] = h
            total *= nc[d]
        if total <= n_max_cells:
            break
        h *= 1.26  # a sparse cloud: coarser cells keep the grid O(N)
    return lo, nc, hc


@njit(cache=True, error_model="numpy")
def _bin_particles(x, lo, nc, hc):
    """Counting sort of particles into cells (particles in index order within a cell)."""
    n, dim = x.shape
    total = 1
    for d in range(dim):
        total *= nc[d]
    cell = np.empty(n, np.int64)
    for i in range(n):
        c = 0
        for d in range(dim - 1, -1, -1):
            k = min(max(int((x[i, d] - lo[d]) / hc[d]), 0), nc[d] - 1)
            c = c * nc[d] + k
        cell[i] = c
    start = np.zeros(total + 1, np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(total):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return start, order


@njit(cache=True, error_model="numpy", inline="always")
def _cell_span(xd, reach, lo, nc, hc, L):
    """The cells within reach of the coordinate xd along an axis: clipped to the grid, or
    (periodic, L > 0) unclipped, to be taken modulo nc, and at most nc of them."""
    k_lo = int(math.floor((xd - reach - lo) / hc))
    k_hi = int(math.floor((xd + reach - lo) / hc))
    if L > 0.0:
        return k_lo, min(k_hi, k_lo + nc - 1)
    return min(max(k_lo, 0), nc - 1), min(max(k_hi, 0), nc - 1)


@njit(cache=True, error_model="numpy", parallel=True)
def _search(x, radius, skin, lo, nc, hc, period, start, order, count, out_first, out_j,
            fill):
    """For every particle i, the partners j it owns (r_j < r_i, or equal radii and j > i)
    within r_i + r_j + skin (nearest images along periodic axes). Pass 1 (fill=False)
    counts, pass 2 writes at out_first[i]."""
    n, dim = x.shape
    for i in prange(n):
        ri = radius[i]
        reach = 2.0 * ri + skin
        lo_k = np.zeros(3, np.int64)
        hi_k = np.zeros(3, np.int64)
        for d in range(dim):
            lo_k[d], hi_k[d] = _cell_span(x[i, d], reach, lo[d], nc[d], hc[d], period[d])
        cnt = 0
        pos = out_first[i] if fill else 0
        k2_hi = hi_k[2] if dim == 3 else 0
        for k2_ in range(lo_k[2] if dim == 3 else 0, k2_hi + 1):
            k2 = k2_ % nc[2] if dim == 3 else 0
            for k1_ in range(lo_k[1], hi_k[1] + 1):
                k1 = k1_ % nc[1]
                for k0_ in range(lo_k[0], hi_k[0] + 1):
                    k0 = k0_ % nc[0]
                    c = (k2 * nc[1] + k1) * nc[0] + k0 if dim == 3 else k1 * nc[0] + k0
                    for p in range(start[c], start[c + 1]):
                        j = order[p]
                        rj = radius[j]
                        if rj > ri or (rj == ri and j <= i):
                            continue
                        d2 = 0.0
                        for d in range(dim):
                            d2 += nearest_image(x[i, d] - x[j, d], period[d]) ** 2
                        cut = ri + rj + skin
                        if d2 < cut * cut:
                            if fill:
                                out_j[pos] = j
                                pos += 1
                            cnt += 1
        count[i] = cnt


@njit(cache=True, error_model="numpy")
def _canonical_rows(n, own_first, own_j):
    """Owner rows -> rows by the smaller index (i < j), deterministic order."""
    row = np.zeros(n + 1, np.int64)
    for o in range(n):
        for p in range(own_first[o], own_first[o + 1]):
            row[min(o, own_j[p]) + 1] += 1
    for i in range(n):
        row[i + 1] += row[i]
    fill = row[:-1].copy()
    nbr = np.empty(row[n], np.int64)
    for o in range(n):
        for p in range(own_first[o], own_first[o + 1]):
            j = own_j[p]
            a, b = (o, j) if o < j else (j, o)
            nbr[fill[a]] = b
            fill[a] += 1
    # sort each row by j: a canonical list independent of the cell grid. Insertion sort for
    # the short rows of a packing (numpy's sort costs ~0.25 us per call, half a build);
    # long rows (a large grain among small ones) by numpy's
    for i in range(n):
        if row[i + 1] - row[i] > 16:
            nbr[row[i]:row[i + 1]].sort()
            continue
        for a in range(row[i] + 1, row[i + 1]):
            j = nbr[a]
            b = a - 1
            while b >= row[i] and nbr[b] > j:
                nbr[b + 1] = nbr[b]
                b -= 1
            nbr[b + 1] = j
    return row, nbr


@njit(cache=True, error_model="numpy")
def transpose(n, row, nbr):
    """For each particle j, the slots (i, j) in which it is the second particle."""
    tr_row = np.zeros(n + 1, np.int64)
    for s in range(nbr.shape[0]):
        tr_row[nbr[s] + 1] += 1
    for j in range(n):
        tr_row[j + 1] += tr_row[j]
    fill = tr_row[:-1].copy()
    tr_slot = np.empty(nbr.shape[0], np.int64)
    for i in range(n):
        for s in range(row[i], row[i + 1]):
            j = nbr[s]
            tr_slot[fill[j]] = s
            fill[j] += 1
    return tr_row, tr_slot


def build_pairs(x, radius, skin, box=None):
    """Half neighbour list (row, nbr) of all pairs closer than r_i + r_j + skin; box:
    (box_lo, period) of a periodic box (nearest images; positions need not lie in it)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    n, dim = x.shape
    if n == 0:
        return np.zeros(1, np.int64), np.zeros(0, np.int64)
    period = np.zeros(dim) if box is None else np.asarray(box[1], np.float64)
    box_lo = np.zeros(dim) if box is None else np.asarray(box[0], np.float64)
    if np.any(period > 0.0):
        x = wrap_into_box(x, box_lo, period)  # binned in the box
    h = 2.0 * float(np.mean(radius)) + skin
    lo, nc, hc = _cell_grid(x, h, 4 * n + 64, box_lo, period)
    start, order = _bin_particles(x, lo, nc, hc)
    count = np.zeros(n, np.int64)
    _search(x, radius, skin, lo, nc, hc, period, start, order, count, count, count, False)
    own_first = np.zeros(n + 1, np.int64)
    np.cumsum(count, out=own_first[1:])
    own_j = np.empty(own_first[n], np.int64)
    _search(x, radius, skin, lo, nc, hc, period, start, order, count, own_first, own_j, True)
    return _canonical_rows(n, own_first, own_j)


@njit(cache=True, error_model="numpy")
def transfer_history(old_row, old_nbr, new_row, new_nbr, old, new, friction):
    """Copy each pair's history (state, xi, diss, fdp of the PairHistory old) to its slot in
    new, matched by pair id (rows are sorted by j). The work done by the contacts is kept
    per particle, so dropped slots lose nothing the energy balance needs."""
    ostate, oxi, odiss, ofdp = old.state, old.xi, old.diss, old.fdp
    nstate, nxi, ndiss, nfdp = new.state, new.xi, new.diss, new.fdp
    n = new_row.shape[0] - 1
    dim = nxi.shape[1]
    for i in range(n):
        p = old_row[i]
        pe = old_row[i + 1]
        for s in range(new_row[i], new_row[i + 1]):
            j = new_nbr[s]
            while p < pe and old_nbr[p] < j:
                p += 1
            if p < pe and old_nbr[p] == j:
                nstate[s] = ostate[p]
                ndiss[s] = odiss[p]
                nfdp[s] = ofdp[p]
                if friction:
                    for d in range(dim):
                        nxi[s, d] = oxi[p, d]
                p += 1


@njit(cache=True, error_model="numpy")
def max_travel(x, x_build, radius, r_build):
    """Largest displacement plus radius growth since the last build."""
    n, dim = x.shape
    m = 0.0
    for i in range(n):
        d2 = 0.0
        for d in range(dim):
            d2 += (x[i, d] - x_build[i, d]) ** 2
        t = math.sqrt(d2) + (radius[i] - r_build[i])
        if t > m:
            m = t
    return m


@njit(cache=True, error_model="numpy")
def wall_candidates(x, radius, wp, wn, skin):
    """For each particle the walls closer than its radius + skin (CSR), so the force
    kernel skips the walls a particle cannot touch before the next build."""
    n, dim = x.shape
    nw = wp.shape[0]
    wrow = np.zeros(n + 1, np.int64)
    for i in range(n):
        for w in range(nw):
            h = 0.0
            for d in range(dim):
                h += (x[i, d] - wp[w, d]) * wn[w, d]
            if h < radius[i] + skin:
                wrow[i + 1] += 1
    for i in range(n):
        wrow[i + 1] += wrow[i]
    wnbr = np.empty(wrow[n], np.int64)
    for i in range(n):
        k = wrow[i]
        for w in range(nw):
            h = 0.0
            for d in range(dim):
                h += (x[i, d] - wp[w, d]) * wn[w, d]
            if h < radius[i] + skin:
                wnbr[k] = w
                k += 1
    return wrow, wnbr


@njit(cache=True, error_model="numpy")
def wall_travel2(wp, wp_build):
    """Largest squared displacement of a wall since the last build."""
    m = 0.0
    for w in range(wp.shape[0]):
        d2 = 0.0
        for d in range(wp.shape[1]):
            d2 += (wp[w, d] - wp_build[w, d]) ** 2
        if d2 > m:
            m = d2
    return m


def brute_force_pairs(x, radius, skin, period=None):
    """Reference O(N^2) pair set (P, 2), i < j, sorted (nearest images along the axes of
    period > 0): for tests only."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[0]
    period = np.zeros(x.shape[1]) if period is None else period
    out = []
    for i in range(n - 1):
        d = np.linalg.norm(minimum_image(x[i + 1:] - x[i], period), axis=1)
        j = np.nonzero(d < radius[i] + radius[i + 1:] + skin)[0] + i + 1
        out.append(np.stack([np.full(j.size, i), j], axis=1))
    if not out:
        return np.zeros((0, 2), np.int64)
    return np.concatenate(out).astype(np.int64)


# Index type of the lists the force and gather kernels read: unsigned, so that Numba emits
# no negative-index wraparound for the particles and slots they address (-10 % dense,
# -20 % loose per particle-step on the peer scene, one thread); 2^32 slots are plenty.
INDEX = np.uint32


class NeighbourList:
    """Half Verlet list with skin; rebuilt when max travel > skin/2. box: (box_lo, period)
    of a periodic box (nearest images), None for none."""

    def __init__(self, skin: float, box=None):
        if not skin > 0:
            raise ValueError(f"skin = {skin!r}; allowed: > 0")
        self.skin = float(skin)
        self.box = box
        self.n_builds = 0
        self.row = np.zeros(1, INDEX)
        self.nbr = np.zeros(0, INDEX)
        self.first = np.zeros(0, np.int64)
        self.tr_row = np.zeros(1, INDEX)
        self.tr_slot = np.zeros(0, INDEX)
        self.incoming = np.zeros(0, np.uint8)
        self.x_build = np.zeros((0, 0))
        self.r_build = np.zeros(0)
        self.wrow = np.zeros(1, INDEX)
        self.wnbr = np.zeros(0, INDEX)
        self.wp_build = np.zeros((0, 0))

    def build(self, x, radius, wall_point=None, wall_normal=None):
        n, dim = x.shape
        if wall_point is None:
            wall_point = wall_normal = np.zeros((0, dim))
        wrow, wnbr = wall_candidates(x, radius, wall_point, wall_normal, self.skin)
        self.wp_build = wall_point.copy()
        if self.box is not None:
            L = self.box[1][self.box[1] > 0.0].min()
            reach = 2.0 * float(radius.max()) + self.skin
            if not L > 2.0 * reach:
                raise ValueError(f"periodic box length {L:.6g} mm; allowed: > 2 (2 r_max + "
                                 f"skin) = {2.0 * reach:.6g} mm (one image per neighbour)")
        self.set_pairs(*build_pairs(x, radius, self.skin, self.box), wrow, wnbr)
        self.x_build = x.copy()
        self.r_build = radius.copy()
        self.n_builds += 1

    def set_pairs(self, row, nbr, wrow, wnbr):
        """Install the CSR rows of the pairs (row, nbr) and wall candidates (wrow, wnbr)
        with INDEX entries, and derive the pairs' first particles and the transpose."""
        n = row.shape[0] - 1
        self.row, self.nbr, self.wrow, self.wnbr = (np.asarray(a, INDEX)
                                                    for a in (row, nbr, wrow, wnbr))
        self.first = np.repeat(np.arange(n, dtype=np.int64), np.diff(self.row))
        self.tr_row, self.tr_slot = (a.astype(INDEX) for a in transpose(n, self.row,
                                                                        self.nbr))
        self.incoming = np.ones(n, np.uint8)

    def needs_rebuild(self, x, radius, wall_point=None) -> bool:
        """Some particle or wall travelled more than skin/2 since the build."""
        if wall_point is not None and wall_travel2(wall_point, self.wp_build) > (
                0.5 * self.skin) ** 2:
            return True
        return max_travel(x, self.x_build, radius, self.r_build) > 0.5 * self.skin

    def pairs(self) -> np.ndarray:
        return np.stack([self.first, self.nbr], axis=1)

    @property
    def kernel_view(self) -> PairList:
        """incoming[j] = 1: j may be the second particle of an open contact. The force
        pass sets it, the gather clears it after use (1 is always safe: the gather then
        tests the slots; in a loose packing most particles have none to test)."""
        return PairList(self.row, self.nbr, self.tr_row, self.tr_slot, self.wrow, self.wnbr,
                        self.incoming)
