"""Neighbour search: equals brute force for polydisperse packings (size ratio 10), is
rebuilt only when needed, and carries the contact history across rebuilds."""

import numpy as np
import pytest

from dem.contact_laws import ContactParams
from dem.engine import Simulation
from dem.neighbours import NeighbourList, brute_force_pairs, build_pairs
from dem.particles import Particles
from dem.walls import Walls


def _list_pairs(x, r, skin):
    row, nbr = build_pairs(x, r, skin)
    first = np.repeat(np.arange(len(x)), np.diff(row))
    return np.stack([first, nbr], axis=1)


def _polydisperse(dim, n, seed, ratio=10.0, packing=0.5):
    """Random radii log-uniform over [1, ratio], random centres in a box holding them at
    roughly the given solid fraction (overlaps allowed: a search test, not a packing)."""
    rng = np.random.default_rng(seed)
    r = np.exp(rng.uniform(0.0, np.log(ratio), n)) * 0.1
    vol = np.sum(np.pi * r**2 if dim == 2 else 4 / 3 * np.pi * r**3)
    L = (vol / packing) ** (1.0 / dim)
    return rng.uniform(0.0, L, (n, dim)), r


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_neighbour_list_equals_brute_force_size_ratio_10(dim, seed):
    x, r = _polydisperse(dim, 1500, seed)
    assert r.max() / r.min() > 9.0
    for skin in (0.0 + 1e-9, 0.01, 0.1):
        got = _list_pairs(x, r, skin)
        ref = brute_force_pairs(x, r, skin)
        assert len(ref) > 0
        np.testing.assert_array_equal(got, ref)


def test_neighbour_list_sparse_cloud_and_clusters():
    """A far-flung cloud (coarse grid fallback) plus a dense cluster of tiny grains."""
    rng = np.random.default_rng(5)
    far = rng.uniform(-1e3, 1e3, (200, 3))
    cluster = rng.uniform(0.0, 1.0, (800, 3))
    x = np.concatenate([far, cluster])
    r = np.concatenate([np.full(200, 5.0), rng.uniform(0.02, 0.2, 800)])
    np.testing.assert_array_equal(_list_pairs(x, r, 0.05), brute_force_pairs(x, r, 0.05))


def _gas(dim, n_side, seed, friction=True, speed=3000.0):
    rng = np.random.default_rng(seed)
    g = np.arange(n_side) * 2.05 + 1.2
    x = np.stack(np.meshgrid(*[g] * dim, indexing="ij"), -1).reshape(-1, dim)
    r = rng.uniform(0.6, 1.0, len(x))
    L = g[-1] + 1.2
    pts, nrm = [], []
    for d in range(dim):
        e = np.zeros(dim)
        e[d] = 1.0
        pts += [np.zeros(dim), np.full(dim, L)]
        nrm += [e, -e]
    p = Particles.spheres(x, r, 2.65e-9, v=rng.uniform(-speed, speed, x.shape),
                          omega=rng.uniform(-100, 100, (len(x), 1 if dim == 2 else 3)))
    mu = 0.5 if friction else 0.0
    prm = ContactParams(E_n=1e4, E_t=1e2, D_n=1e-6, mu0=mu, mu=mu)
    return p, Walls.planes(pts, nrm), prm


@pytest.mark.parametrize("dim", [2, 3])
def test_no_contact_missed_between_rebuilds(dim):
    """At every check the engine's open contacts (pairs and walls, one wall a fast platen)
    equal the brute-force overlaps, while the list is rebuilt far less often than every
    step."""
    p, w, prm = _gas(dim, 10 if dim == 2 else 6, 3)
    w.kind[-1] = 1
    w.velocity[-1, -1] = -2000.0  # moves > skin/2 between particle-triggered rebuilds
    sim = Simulation(p, w, prm)
    nsteps = n_open = n_wall = 0
    for _ in range(30):
        sim.step(40)
        nsteps += 40
        c = sim.contacts()
        n_open += np.count_nonzero(c["kind"] == 0)
        pairs = c["pair"][c["kind"] == 0]
        ref = brute_force_pairs(sim.particles.x, sim.particles.radius, 0.0)
        np.testing.assert_array_equal(pairs[np.lexsort(pairs.T[::-1])], ref)
        h = np.einsum("iwd,wd->iw", sim.particles.x[:, None, :] - w.point[None], w.normal)
        iw, ww = np.nonzero(h < sim.particles.radius[:, None])
        got = c["pair"][c["kind"] == 1]
        got = got[np.lexsort(got.T[::-1])]
        np.testing.assert_array_equal(got, np.stack([iw, -(ww + 1)], 1)[np.lexsort(
            np.stack([iw, -(ww + 1)], 1).T[::-1])])
        n_wall += len(got)
    assert n_open > 10 and n_wall > 10
    assert 1 < sim.neighbour_builds < nsteps / 5


@pytest.mark.parametrize("dim", [2, 3])
def test_history_survives_rebuilds_bitwise(dim):
    """Forcing a rebuild every 7 steps changes nothing (history matched by pair id, rows
    sorted, fixed summation order): the trajectory is bitwise the same."""
    runs = []
    for force_rebuild in (False, True):
        p, w, prm = _gas(dim, 10 if dim == 2 else 5, 11)
        sim = Simulation(p, w, prm)
        for _ in range(150):
            sim.step(7)
            if force_rebuild:
                sim._rebuild()
        runs.append((sim.particles.x.copy(), sim.particles.omega.copy(),
                     sim.energies()["dissipated_friction"], sim.neighbour_builds))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert runs[0][2] > 0.0
    assert runs[0][2] == pytest.approx(runs[1][2], rel=1e-12)
    assert runs[1][3] > runs[0][3] + 50


def test_rebuild_criterion_counts_radius_growth():
    x = np.array([[0.0, 0.0], [2.3, 0.0]])
    r = np.array([1.0, 1.0])
    nl = NeighbourList(0.2)
    nl.build(x, r)
    assert len(nl.pairs()) == 0
    assert not nl.needs_rebuild(x, r)
    assert nl.needs_rebuild(x, r * 1.11)  # growth 0.11 > skin/2
    x2 = x.copy()
    x2[0, 0] += 0.101
    assert nl.needs_rebuild(x2, r)


def test_skin_must_be_positive():
    with pytest.raises(ValueError, match="skin"):
        NeighbourList(0.0)
