"""Membrane springs (eq. 8) and confining-pressure loads (docs/design.md §3) on plain arrays."""

import numpy as np
import pytest

from dem import membrane as mb
from dem.packing import hexagonal_lattice, stacked_lattice


def test_membrane_spring_acts_only_in_tension():
    r = np.array([0.5, 0.5])
    rest = np.array([1.0])
    links = np.array([[0, 1]])
    for gap, expect in ((-0.05, 0.0), (0.0, 0.0), (0.02, 1e3 * 0.02)):
        x = np.array([[0.0, 0.0], [1.0 + gap, 0.0]])
        force = np.zeros((2, 2))
        lf = np.zeros((1, 2))
        energy = mb.membrane_spring_forces(x, links, rest, 1e3, force, lf)
        # stretched: grain 0 pulled towards grain 1 (+x) by E_m * stretch; compressed: nothing
        assert force[0, 0] == pytest.approx(expect, abs=1e-12)
        assert force[1, 0] == pytest.approx(-expect, abs=1e-12)
        assert energy == pytest.approx(0.5 * 1e3 * max(gap, 0.0) ** 2)
    del r


def test_rest_length_is_contact_distance_or_initial_gap():
    x = np.array([[0.0, 0.0], [1.0, 0.0], [2.5, 0.0]])
    r = np.full(3, 0.5)
    rest = mb.rest_lengths(x, r, np.array([[0, 1], [1, 2]]))
    assert rest.tolist() == [1.0, 1.5]


def _chain_loads(x, chain, inward, p, h, yb, yt):
    force = np.zeros_like(x)
    load = np.zeros((len(chain), 2))
    mb.pressure_forces_2d(x, chain, inward, p, h, yb, yt, force, load)
    return force, load


def test_pressure_on_straight_chain_sums_to_p_h_length():
    p, h, r = 20.0, 1.3, 0.5
    y = r + np.arange(9) * 2 * r
    x = np.column_stack([np.full(9, r), y])
    yt = y[-1] + r
    force, _ = _chain_loads(x, np.arange(9), 1.0, p, h, 0.0, yt)
    total = force.sum(axis=0)
    assert total[0] == pytest.approx(p * h * yt, rel=1e-13)   # the whole height, platen to platen
    assert abs(total[1]) < 1e-12
    assert np.all(force[:, 0] > 0)                            # inward on the left side


def test_pressure_on_zigzag_chain_is_p_h_times_rotated_chord():
    rng = np.random.default_rng(3)
    n = 15
    x = np.column_stack([rng.uniform(-0.4, 0.4, n), np.sort(rng.uniform(0.6, 20, n))])
    yb, yt = 0.1, 21.0
    for inward, sign in ((1.0, 1.0), (-1.0, -1.0)):
        force, load = _chain_loads(x, np.arange(n), inward, 2.0, 0.7, yb, yt)
        # closed form: p h R(chord), chord from the bottom foot point to the top foot point
        assert force.sum(axis=0)[0] == pytest.approx(sign * 2.0 * 0.7 * (yt - yb), rel=1e-12)
        chord_x = x[-1, 0] - x[0, 0]
        assert force.sum(axis=0)[1] == pytest.approx(-sign * 2.0 * 0.7 * chord_x, abs=1e-12)
        assert np.allclose(load.sum(axis=0), force.sum(axis=0))


def test_pressure_on_closed_ring_is_hydrostatic():
    """Two chains closing a polygon (no platen strips): forces sum to zero and their virial
    sum F (x) x equals -p h A I (a uniform pressure p on the polygon of area A)."""
    n = 40
    th = np.linspace(-np.pi / 2, np.pi / 2, n)
    right = np.column_stack([3 * np.cos(th), 2 * np.sin(th)])
    x = np.vstack([right, right[::-1] * [-1, 1]])   # right side up, then the left side down
    left_idx = np.arange(2 * n - 1, n - 1, -1)       # left chain, bottom -> top
    force = np.zeros_like(x)
    for chain, inward in ((left_idx, 1.0), (np.arange(n), -1.0)):
        load = np.zeros((n, 2))
        y0, y1 = x[chain[0], 1], x[chain[-1], 1]      # strips of zero length
        mb.pressure_forces_2d(x, chain, inward, 5.0, 1.0, y0, y1, force, load)
    poly = np.vstack([x[:n], x[n:]])
    area = mb.polygon_area(poly)
    assert np.allclose(force.sum(axis=0), 0.0, atol=1e-12)
    vir = np.einsum("ia,ib->ab", force, x)
    assert np.allclose(vir, -5.0 * area * np.eye(2), rtol=1e-12, atol=1e-10)


def _fcc_face(nx=5, ny=6, nz=5, amp=0.0, seed=0):
    """An FCC block's left outer layer with its net, strips and corners, the four planes
    (platens normal to e2, walls normal to e3), optionally with jiggled positions."""
    q = stacked_lattice(nx, ny, nz, 1.0, "fcc")
    H, T = q.box[1], q.box[2]
    wp = np.array([[0, 0, 0], [0, H, 0], [0, 0, 0], [0, 0, T]], float)
    wn = np.array([[0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    members = mb.outer_layer_3d(q.x, q.radius, mb.LEFT)
    tri, edges = mb.surface_network_3d(q.x, members)
    strips, corners = mb.boundary_strips_3d(q.x, members, tri, wp, wn)
    x = q.x + amp * np.random.default_rng(seed).standard_normal(q.x.shape)
    return x, members, tri, edges, strips, corners, wp, wn, H, T


def _face_loads(x, members, tri, strips, corners, wp, wn, sgn=1.0, p=20.0):
    axis, coord = mb.plane_axes(wp, wn)
    force = np.zeros_like(x)
    load = np.zeros((len(members), 3))
    integral = mb.pressure_forces_3d(x, members, tri, strips, corners, axis, coord, sgn, p,
                                     force, load)
    return force, load, integral


def test_pressure_3d_sums_to_p_times_face_and_is_the_area_vector_inside_the_net():
    """On a jiggled 5-layer FCC face: the loads sum to p H T along e1 (net + strips +
    corners tile the face rectangle), and at every vertex whose triangle fan is closed they
    equal the classic p x (area vector / 3) of its triangles."""
    x, members, tri, _, strips, corners, wp, wn, H, T = _fcc_face(amp=0.03)
    force, load, _ = _face_loads(x, members, tri, strips, corners, wp, wn)
    assert load[:, 0].sum() == pytest.approx(20.0 * H * T, rel=1e-12)
    assert np.all(load[:, 0] > 0)                       # inward on the left side
    assert np.allclose(force[members], load, rtol=0, atol=1e-12)
    xm = x[members]
    av = 0.5 * np.cross(xm[tri[:, 1]] - xm[tri[:, 0]], xm[tri[:, 2]] - xm[tri[:, 0]])
    av *= np.sign(av[:, 0])[:, None]                    # oriented inward (+e1)
    classic = np.zeros_like(load)
    for c in range(3):
        np.add.at(classic, tri[:, c], 20.0 * av / 3.0)
    hull = np.unique(strips[:, :2])
    inner = np.setdiff1d(np.arange(len(members)), hull)
    assert len(inner) >= 10
    assert np.allclose(load[inner], classic[inner], rtol=0, atol=1e-11)


def test_pressure_3d_is_conservative():
    """The loads are the gradient of p x the enclosed volume: their Jacobian is symmetric
    (a follower load whose stiffness is not symmetric can feed energy into the specimen), and
    their work over a small random displacement is p x the volume change. Central
    differences: error O(eps^2) on a quadratic-in-x function, so 1e-7 relative."""
    x, members, tri, _, strips, corners, wp, wn, _, _ = _fcc_face(nx=4, ny=5, nz=4, amp=0.03)
    n = len(members)
    eps = 1e-5
    jac = np.zeros((3 * n, 3 * n))
    for a, i in enumerate(members):
        for c in range(3):
            xp, xn = x.copy(), x.copy()
            xp[i, c] += eps
            xn[i, c] -= eps
            dp = _face_loads(xp, members, tri, strips, corners, wp, wn)[1]
            dn = _face_loads(xn, members, tri, strips, corners, wp, wn)[1]
            jac[:, 3 * a + c] = ((dp - dn) / (2 * eps)).ravel()
    assert np.abs(jac).max() > 1.0
    assert np.abs(jac - jac.T).max() < 1e-7 * np.abs(jac).max()
    du = np.zeros_like(x)
    du[members] = 1e-4 * np.random.default_rng(1).standard_normal((n, 3))
    f0, l0, i0 = _face_loads(x, members, tri, strips, corners, wp, wn)
    f1, l1, i1 = _face_loads(x + du, members, tri, strips, corners, wp, wn)
    work = 0.5 * np.sum((l0 + l1) * du[members])        # trapezoid: exact to O(du^3)
    assert work == pytest.approx(20.0 * (i1 - i0), rel=1e-8)


def test_five_layer_net_has_no_long_links_and_no_false_gap():
    """A 5-layer FCC face: no sliver triangles (no link longer than the layer diagonal), and
    a membrane built on the unloaded lattice reports no opening (the old criterion, the
    surface gap of a link irrespective of its rest length, flagged the net's layer-spanning
    diagonals at once and re-identified the net every check)."""
    x, members, tri, edges, strips, corners, wp, wn, H, T = _fcc_face(nx=6, ny=10, nz=5)
    length = np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1)
    assert length.max() < 3.0
    q = stacked_lattice(6, 10, 5, 1.0, "fcc")
    from dem.walls import Walls
    walls = Walls.planes(wp, wn, np.array([1, 1, 0, 0]))
    mem = mb.Membrane(q.x, q.radius, pressure=20.0, E_m=1e3, thickness=1.0, platens=(0, 1),
                      y_bottom=0.0, y_top=H, walls=walls)
    opening, _ = mb.max_link_opening(q.x, mem.rest, mem.links)
    assert opening <= 1e-12
    assert np.any(mem.rest > 2.0)                        # the layer-spanning diagonals exist
    sim = _FakeSim(q.x, walls)
    mem.check_topology(sim)
    assert mem.events == []


def test_hexagonal_chains_follow_the_zigzag_and_end_at_the_platens():
    pk = hexagonal_lattice(6, 9, 1.0)
    left, right = mb.chains_2d(pk.x, pk.radius, 0.0, pk.box[1])
    assert left.tolist() == [6 * j for j in range(9)]            # first grain of every row
    assert right.tolist() == [6 * j + 5 for j in range(9)]       # last grain of every row
    links = np.vstack([mb.chain_links(left), mb.chain_links(right)])
    d = np.linalg.norm(pk.x[links[:, 0]] - pk.x[links[:, 1]], axis=1)
    assert np.allclose(d, 1.0)   # chain neighbours touch: eq. (8) at rest


def test_chain_survives_a_perturbed_packing_and_polygon_contains_grains():
    pk = hexagonal_lattice(8, 12, 1.0)
    rng = np.random.default_rng(0)
    x = pk.x + 0.03 * rng.standard_normal(pk.x.shape)
    left, right = mb.chains_2d(x, pk.radius, -0.05, pk.box[1] + 0.05)
    poly = mb.specimen_polygon_2d(x, left, right, -0.05, pk.box[1] + 0.05)
    assert len(mb.points_outside_polygon(x, poly, 0.01)) == 0
    far = np.array([[-3.0, 5.0], [20.0, 5.0]])
    assert mb.points_outside_polygon(far, poly, 1.0).tolist() == [0, 1]


def test_opening_is_measured_beyond_the_rest_length():
    x = np.array([[0.0, 0.0], [1.0, 0.0], [3.2, 0.0], [4.2, 0.0], [6.5, 0.0]])
    links = np.array([[0, 1], [1, 2], [2, 3], [3, 4]])
    rest = np.array([1.0, 1.0, 1.0, 2.2])     # the last pair started 2.2 apart
    opening, k = mb.max_link_opening(x, rest, links)
    assert k == 1 and opening == pytest.approx(1.2)
    opening, k = mb.max_link_opening(x, np.array([1.0, 2.2, 1.0, 1.0]), links)
    assert k == 3 and opening == pytest.approx(1.3)


def test_pressure_3d_with_strips_sums_to_p_times_full_face():
    """A flat square net of grains between two platens (y) and two e3 walls (z), spaced a
    radius from them: net + strips + corners = the whole face H x T."""
    r = 0.5
    ys, zs = np.meshgrid(r + np.arange(7) * 1.0, r + np.arange(4) * 1.0, indexing="ij")
    x = np.column_stack([np.full(ys.size, r), ys.ravel(), zs.ravel()])
    H, T = 7.0, 4.0
    wp = np.array([[0, 0, 0], [0, H, 0], [0, 0, 0], [0, 0, T]], float)
    wn = np.array([[0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    members = np.arange(len(x))
    tri, _ = mb.surface_network_3d(x, members)
    strips, corners = mb.boundary_strips_3d(x, members, tri, wp, wn)
    assert len(corners) == 4
    _, load, integral = _face_loads(x, members, tri, strips, corners, wp, wn)
    assert load.sum(axis=0) == pytest.approx([20.0 * H * T, 0.0, 0.0], abs=1e-9)
    assert np.all(load[:, 0] > 0) and np.allclose(load[:, 1:], 0.0, atol=1e-12)
    assert integral == pytest.approx(r * H * T, rel=1e-12)   # a flat face at x1 = r


class _FakeSim:
    """What the membrane hook reads of a Simulation: positions, radii, walls, forces."""

    def __init__(self, x, walls, radius=None, step=199):   # a step at which every check runs
        from types import SimpleNamespace
        r = np.full(len(x), 0.5) if radius is None else radius
        self.particles = SimpleNamespace(x=x, radius=r)
        self.walls, self.force, self.step_count = walls, np.zeros_like(x), step


def _square_block(nx=5, ny=9, skip=(1, 4)):
    """Grains of diameter 1 on a square grid (x = 0.5 + i, y = 0.5 + j) without grain
    `skip`: the pore a pushed chain grain can sink into."""
    ij = [(i, j) for j in range(ny) for i in range(nx) if (i, j) != skip]
    x = np.array([(0.5 + i, 0.5 + j) for i, j in ij], float)
    return x, {ij_: k for k, ij_ in enumerate(ij)}


def _membrane_2d(x, H):
    from dem.walls import Walls

    walls = Walls.planes(np.array([[0.0, 0.0], [0.0, H]]), np.array([[0.0, 1.0], [0.0, -1.0]]),
                         np.array([1, 1]))
    mem = mb.Membrane(x, np.full(len(x), 0.5), pressure=20.0, E_m=1e3, thickness=1.3,
                      platens=(0, 1), y_bottom=0.0, y_top=H)
    return mem, walls


def _check_chain(mem, sim, x, H, expect):
    """The left chain is `expect` (ordered bottom to top), closed (no link opened), the
    outermost layer (every grain inside the polygon), and its pressure sums to p h H."""
    left = mem.sides[mb.LEFT]
    assert left.tolist() == expect
    assert np.all(np.diff(x[left, 1]) > 0)
    opening, _ = mb.max_link_opening(x, mem.rest, mem.links)
    assert opening < mem.gap
    poly = mb.specimen_polygon_2d(x, *mem.sides, 0.0, H)
    assert len(mb.points_outside_polygon(x, poly, 1e-9)) == 0
    sim.force[:] = 0.0
    mem(sim)
    assert mem.loads[mb.LEFT].sum(axis=0) == pytest.approx([20.0 * 1.3 * H, 0.0], abs=1e-9)


def test_chain_grain_pushed_inward_is_dropped_and_rejoins_when_pushed_out():
    """A left chain grain sinks into a pore while its two chain neighbours close over it
    (no link opens: only the outer-layer test sees it): the membrane is re-identified
    without it, the neighbours linked directly, and the two grains their moves uncover join
    the chain; pushed out again (centre outside the chain), it rejoins between its
    neighbours and the uncovered grains drop out. Each time the chain stays ordered,
    closed, outermost and loaded by p h H, and links that persist keep their rest length."""
    x, at = _square_block()
    H = 9.0
    mem, walls = _membrane_2d(x, H)
    col0 = [at[(0, j)] for j in range(9)]
    _check_chain(mem, _FakeSim(x, walls), x, H, col0)
    below, grain, above = at[(0, 3)], at[(0, 4)], at[(0, 5)]
    behind_below, behind_above = at[(1, 3)], at[(1, 5)]
    rest_before = {tuple(lk): r for lk, r in zip(mem.links.tolist(), mem.rest, strict=True)}

    x[grain] = (1.5, 4.5)                      # into the pore at (1, 4)
    x[below, 1], x[above, 1] = 4.0, 5.0        # the neighbours close the chain over it
    sim = _FakeSim(x, walls)
    mem.check_topology(sim)
    assert [e[1] for e in mem.events] == [
        f"outer layer changed: [] pushed out, [{grain}] covered by their neighbours",
        "membrane re-identified"]
    # (1, 3) and (1, 5) are exposed in the bands the neighbours' moves opened
    expect = col0[:3] + [behind_below, below, above, behind_above] + col0[6:]
    _check_chain(mem, sim, x, H, expect)
    for (i, j), r in zip(mem.links.tolist(), mem.rest, strict=True):   # persisting: kept;
        new = max(1.0, float(np.linalg.norm(x[i] - x[j])))             # new: unstretched
        assert r == rest_before.get((i, j), new)

    x[grain] = (-0.3, 4.5)                     # squeezed out between them again
    x[below, 1], x[above, 1] = 3.55, 5.45
    mem.check_topology(sim)
    assert mem.events[-2][1] == (f"outer layer changed: [{grain}] pushed out, "
                                 f"[{behind_below}, {behind_above}] covered by their neighbours")
    _check_chain(mem, sim, x, H, col0)


def test_3d_net_reidentified_after_an_opening_keeps_the_face_load():
    """A 3-d net member pulled 3 d outward opens its links beyond the gap limit: the net is
    identified again (the grain is still outermost), and the pressure still sums to p H T."""
    from dem.walls import Walls

    q = stacked_lattice(6, 10, 3, 1.0, "fcc")
    H, T = q.box[1], q.box[2]
    wp = np.array([[0, 0, 0], [0, H, 0], [0, 0, 0], [0, 0, T]], float)
    wn = np.array([[0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    walls = Walls.planes(wp, wn, np.array([1, 1, 0, 0]))
    mem = mb.Membrane(q.x, q.radius, pressure=20.0, E_m=1e3, thickness=1.0, platens=(0, 1),
                      y_bottom=0.0, y_top=H, walls=walls)
    x = q.x.copy()
    k = int(mem.sides[mb.LEFT][len(mem.sides[mb.LEFT]) // 2])
    x[k, 0] -= 3.0
    sim = _FakeSim(x, walls)
    mem.check_topology(sim)
    assert mem.events[0][1].startswith("gap") and mem.events[1][1] == "membrane re-identified"
    assert k in mem.sides[mb.LEFT]
    mem(sim)
    assert mem.loads[mb.LEFT][:, 0].sum() == pytest.approx(20.0 * H * T, rel=1e-12)
    assert mem.loads[mb.RIGHT][:, 0].sum() == pytest.approx(-20.0 * H * T, rel=1e-12)


@pytest.mark.parametrize("seed", [2, 3])
def test_fresh_membrane_sees_no_outer_layer_change(seed):
    """The outer-layer test searches only the grains near the chains, with the rays of the
    whole specimen: on a jiggled lattice of unequal grains (one tiny grain in the middle)
    it finds the chains the identification found. With the rays spaced by the subset's
    own smallest radius it did not (these seeds), and a grain barely exposed was dropped
    and re-added at every other check (63 re-identifications in a quick polydisperse run)."""
    rng = np.random.default_rng(seed)
    pk = hexagonal_lattice(10, 24, 1.0)
    x = pk.x + 0.02 * rng.standard_normal(pk.x.shape)
    r = rng.uniform(0.46, 0.5, len(x))
    r[np.argmin(np.abs(x[:, 0] - 5) + np.abs(x[:, 1] - 10))] = 0.05
    mem = mb.Membrane(x, r, pressure=20.0, E_m=1e3, thickness=1.0, platens=(0, 1),
                      y_bottom=0.0, y_top=pk.box[1])
    assert mem._outer_layer_change(x, r, 0.0, pk.box[1]) is None


def test_3d_enclosed_volume_of_a_cubic_block_is_width_times_face():
    """Simple cubic block (spacing 1, radius 0.5) between platens and e3 walls touching its
    outer grains: the volume between the two membrane nets is (x_R - x_L) H T, with x the
    outer layers' centres (the strips and corners carry the nets to the planes)."""
    from dem.walls import Walls

    nx, ny, nz = 5, 7, 4
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"),
                 -1).reshape(-1, 3) + 0.5
    H, T = float(ny), float(nz)
    wp = np.array([[0, 0, 0], [0, H, 0], [0, 0, 0], [0, 0, T]], float)
    wn = np.array([[0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    walls = Walls.planes(wp, wn, np.array([1, 1, 0, 0]))
    mem = mb.Membrane(g, np.full(len(g), 0.5), pressure=20.0, E_m=1e3, thickness=1.0,
                      platens=(0, 1), y_bottom=0.0, y_top=H, walls=walls)
    assert [len(s) for s in mem.sides] == [ny * nz, ny * nz]
    assert mem.enclosed_volume_3d(g, walls) == pytest.approx((nx - 1) * H * T, rel=1e-12)
