"""Lattice packings: coordination, contact distances and no overlaps."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from dem.packing import (
    hexagonal_lattice,
    inflation_growth,
    jitter_radii,
    particle_coordination,
    random_placement,
    stacked_lattice,
)


def _neighbours(pk, tol=1e-9):
    tree = cKDTree(pk.x)
    pairs = np.array(sorted(tree.query_pairs(2 * pk.radius.max() + tol)))
    dist = np.linalg.norm(pk.x[pairs[:, 0]] - pk.x[pairs[:, 1]], axis=1)
    return pairs, dist


def test_hexagonal_lattice_touches_six_neighbours_without_overlap():
    pk = hexagonal_lattice(10, 12, 2.0)
    pairs, dist = _neighbours(pk)
    assert np.allclose(dist, 2.0)   # every neighbour exactly at contact
    c = particle_coordination(pairs, len(pk.radius))
    interior = ((pk.x[:, 0] > 2.5) & (pk.x[:, 0] < pk.box[0] - 2.5)
                & (pk.x[:, 1] > 2.5) & (pk.x[:, 1] < pk.box[1] - 2.5))
    assert np.all(c[interior] == 6)
    assert np.all(pk.x - pk.radius[:, None] >= -1e-12)
    assert np.all(pk.x + pk.radius[:, None] <= pk.box + 1e-12)
    # first and last rows touch the platens
    assert pk.x[:, 1].min() - 1.0 == pytest.approx(0.0)
    assert pk.x[:, 1].max() + 1.0 == pytest.approx(pk.box[1])


@pytest.mark.parametrize("kind", ["fcc", "hcp"])
def test_stacked_lattices_have_twelve_neighbours_in_the_bulk(kind):
    pk = stacked_lattice(8, 8, 6, 1.0, kind)
    pairs, dist = _neighbours(pk, tol=1e-6)
    assert np.all(dist >= 1.0 - 1e-9)    # no overlaps
    touching = pairs[dist < 1.0 + 1e-9]
    c = particle_coordination(touching, len(pk.radius))
    lo, hi = pk.x.min(axis=0) + 1.2, pk.x.max(axis=0) - 1.2
    bulk = np.all((pk.x > lo) & (pk.x < hi), axis=1)
    assert bulk.sum() > 10
    assert np.all(c[bulk] == 12)
    assert np.all(pk.x - 0.5 >= -1e-12) and np.all(pk.x + 0.5 <= pk.box + 1e-9)


def test_jitter_only_shrinks_and_is_seeded():
    r = np.full(100, 0.5)
    a = jitter_radii(r, 0.02, np.random.default_rng(4))
    b = jitter_radii(r, 0.02, np.random.default_rng(4))
    assert np.array_equal(a, b) and np.all(a <= r) and np.all(a > 0.49)


def test_random_placement_has_no_overlap_and_is_deterministic():
    rng = np.random.default_rng(7)
    r = rng.uniform(0.1, 0.3, 150)
    box = np.array([10.0, 8.0])
    x1 = random_placement(r, box, np.random.default_rng(1))
    x2 = random_placement(r, box, np.random.default_rng(1))
    assert np.array_equal(x1, x2)
    d = np.linalg.norm(x1[:, None] - x1[None], axis=2) - (r[:, None] + r[None])
    np.fill_diagonal(d, 1.0)
    assert d.min() >= 0.0
    assert np.all(x1 - r[:, None] >= 0) and np.all(x1 + r[:, None] <= box)


def test_inflation_rule_grows_poorly_connected_grains_more():
    r = np.ones(4)
    c = np.array([0.0, 2.0, 4.0, 6.0])
    g = inflation_growth(r, c, 4.0, 0.2)
    assert g.tolist() == pytest.approx([1.2, 1.1, 1.0, 1.0])
