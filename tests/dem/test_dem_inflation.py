"""Constructive inflation (docs/design.md §3 'Packings'): target coordination, stress, seed."""

import numpy as np
import pytest

from dem.biaxial import build_packing
from dem.config import from_dict


def _cfg(seed):
    return from_dict({"seed": seed, "packing": {"kind": "inflation", "n_particles": 80,
                                                "d_min": 0.5, "d_max": 1.5,
                                                "target_coordination": 3.8, "max_cycles": 150},
                      "specimen": {"width": 7.5, "height": 9.0}})


@pytest.fixture(scope="module")
def packings():
    return [build_packing(_cfg(s), np.random.default_rng(s)) for s in (5, 5)]


def test_inflation_reaches_target_coordination_and_pressure(packings):
    pk = packings[0]
    info = pk.info
    assert info["cycles"] < 150                      # stopped on its criteria, not the cap
    assert info["coordination"] >= 3.8
    assert 20.0 <= info["wall_stress"] < 1.1 * 20.0  # growth capped near p: no overshoot
    # overlaps stay of the size a Hertz contact has at p (delta/r ~ 4 %), far below the
    # engine's 50 % divergence limit
    x, r = pk.x, pk.radius
    assert np.all(x - r[:, None] > -0.15 * r[:, None])
    assert np.all(x + r[:, None] < pk.box + 0.15 * r[:, None])
    d = np.linalg.norm(x[:, None] - x[None], axis=2) - (r[:, None] + r[None])
    np.fill_diagonal(d, 1.0)
    assert np.all(d > -0.15 * np.minimum(r[:, None], r[None]))


def test_inflation_is_deterministic_with_the_seed(packings):
    a, b = packings
    assert np.array_equal(a.x, b.x) and np.array_equal(a.radius, b.radius)


def test_size_distribution_changes_during_inflation(packings):
    """Poorly connected grains grow more: the growth factors differ between grains, and
    the before/after distributions (paper Fig. 2) are both recorded."""
    info = packings[0].info
    growth = info["d_final"] / info["d_placed"]
    assert growth.max() / growth.min() > 1.02
    d0, d1 = info["d_drawn"], info["d_final"]
    assert d0.shape == d1.shape == (80,)
    assert d0.min() >= 0.5 and d0.max() <= 1.5
