"""The Laguerre tessellation behind the `tessellation` volume (tessellation.py): exact cells
that partition the domain, also in loose packings with rattlers and in periodic boxes; and
REVs that are complete across a periodic boundary."""

import numpy as np
import pytest
from homog_helpers import near_contacts, periodic_random_packing, random_packing

from homogenisation import homogenise
from homogenisation import tessellation as tess


def _loose(dim):
    """A loose random packing (solid fraction 0.55 / 0.35) with many rattlers."""
    x, r = random_packing(400 if dim == 2 else 500, dim, seed=3,
                          fraction=0.55 if dim == 2 else 0.35)
    pair = near_contacts(x, r, gap=0.02)
    z = np.bincount(pair.ravel(), minlength=r.size)
    assert np.mean(z < dim + 1) > 0.2   # rattlers: fewer contacts than needed to be stable
    return x, r


def _pair_volumes(ptr, idx, vol):
    return {(a, int(b)): v for a in range(ptr.size - 1)
            for b, v in zip(idx[ptr[a]:ptr[a + 1]], vol[ptr[a]:ptr[a + 1]], strict=True)}


@pytest.mark.parametrize("dim", [2, 3])
def test_cells_partition_a_loose_packing_with_rattlers(dim, monkeypatch):
    """The cells add up to the domain (the spheres' bounding box) to 1e-10, and every cell
    and pair volume equals that of the tessellation with all particles as candidates,
    although some Laguerre neighbours lie beyond the first cutoff 2.5 r_max."""
    x, r = _loose(dim)
    ptr, idx, vol, cell = tess.laguerre_cells(x, r)
    domain = np.prod((x + r[:, None]).max(0) - (x - r[:, None]).min(0))
    assert abs(cell.sum() / domain - 1.0) < 1e-10
    assert np.all(cell > 0.0)
    owner = np.repeat(np.arange(r.size), np.diff(ptr))
    far = np.linalg.norm(x[idx] - x[owner], axis=1) > tess.FIRST_CUTOFF * r.max()
    assert far.sum() > 0   # the fixed cutoff would have missed these facets
    monkeypatch.setattr(tess, "FIRST_CUTOFF", 1e9)   # every particle a candidate
    ref_ptr, ref_idx, ref_vol, ref_cell = tess.laguerre_cells(x, r)
    np.testing.assert_allclose(cell, ref_cell, rtol=1e-10, atol=0)
    got, ref = _pair_volumes(ptr, idx, vol), _pair_volumes(ref_ptr, ref_idx, ref_vol)
    assert got.keys() == {k for k, v in ref.items() if v > 0}
    for k, v in got.items():
        assert v == pytest.approx(ref[k], rel=1e-10)


@pytest.mark.parametrize("dim", [2, 3])
def test_periodic_cells_tile_the_box_and_move_with_the_packing(dim):
    """In a periodic box the cells add up to L^D, and so do the pair volumes V_ab (no box
    faces); translating the packing (and wrapping it) leaves every V_ab as it was."""
    x, r, L = periodic_random_packing(300 if dim == 2 else 500, dim, seed=1,
                                      fraction=0.5 if dim == 2 else 0.35)
    box = (np.zeros(dim), np.full(dim, L))
    ptr, idx, vol, cell = tess.laguerre_cells(x, r, box)
    assert abs(cell.sum() / L**dim - 1.0) < 1e-10
    assert abs(vol.sum() / L**dim - 1.0) < 1e-10
    shifted = np.mod(x + np.random.default_rng(0).uniform(0, L, dim), L)
    moved = _pair_volumes(*tess.laguerre_cells(shifted, r, box)[:3])
    got = _pair_volumes(ptr, idx, vol)
    assert moved.keys() == got.keys()
    for k, v in got.items():
        assert moved[k] == pytest.approx(v, rel=1e-9, abs=1e-12 * L**dim)


def _periodic_hex(nx, ny, p, h):
    """A touching hexagonal lattice (D = 1) filling a periodic box (ny even) under the
    pressure p: contact forces F = 2 p A h/(3 D) along the branches (A = sqrt(3)/2 D^2 per
    particle), so that -1/V sum f (x) (x_a - x_b) = -p I."""
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    x = np.stack([i + 0.5 * (j % 2), j * np.sqrt(3) / 2], -1).reshape(-1, 2) + 0.25
    L = np.array([nx, ny * np.sqrt(3) / 2])
    r = np.full(len(x), 0.5)
    e = x[:, None, :] - x[None, :, :]
    e -= L * np.rint(e / L)
    a, b = np.nonzero(np.triu(np.linalg.norm(e, axis=2) < 1.0 + 1e-9, 1))
    br = e[a, b]
    F = 2.0 * p * (np.sqrt(3) / 2) * h / 3.0
    force = F * br / np.linalg.norm(br, axis=1, keepdims=True)   # on a, pushed away from b
    point = x[a] - 0.5 * br
    return x, r, np.stack([a, b], 1), force, point, L


def test_revs_across_the_periodic_boundary_are_complete():
    """Every REV of a periodic lattice under the pressure p, also those cut by the box
    boundary, is the same: the tessellation stress is -p I (exact for the lattice), the
    polygon stress (1 + 1/(3k)) (-p I) at d = k diameters; and positions shifted by whole
    periods (unwrapped) change nothing."""
    p, h, k = 2.0, 1.0, 2
    x, r, pair, force, point, L = _periodic_hex(12, 12, p, h)
    box = (np.zeros(2), L, np.array([True, True]))
    kind = np.zeros(len(pair), np.uint8)
    args = dict(u=np.zeros_like(x), d=float(k), thickness=h, box=box)
    out = {v: homogenise(x, r, np.zeros(len(x)), pair, kind, force, point, volume=v, **args)
           for v in ("tessellation", "polygon")}
    assert out["polygon"]["valid"].all()
    np.testing.assert_allclose(out["tessellation"]["T"], np.broadcast_to(-p * np.eye(2),
                               (len(x), 2, 2)), atol=1e-12 * p)
    np.testing.assert_allclose(out["polygon"]["T"], np.broadcast_to(
        -p * (1 + 1 / (3 * k)) * np.eye(2), (len(x), 2, 2)), atol=1e-12 * p)
    jump = np.random.default_rng(4).integers(-2, 3, x.shape) * L
    moved = homogenise(x + jump, r, np.zeros(len(x)), pair, kind, force, point + jump[pair[:, 0]],
                       volume="tessellation", **args)
    np.testing.assert_allclose(moved["T"], out["tessellation"]["T"], atol=1e-12 * p)
    # without the box the REVs at the boundary are incomplete: their stresses differ
    open_ = homogenise(x, r, np.zeros(len(x)), pair, kind, force, point, u=np.zeros_like(x),
                       d=float(k), thickness=h, volume="polygon")
    assert np.nanmax(np.abs(open_["T"] - out["polygon"]["T"])) > 0.1 * p


def test_an_rev_wider_than_half_the_box_is_refused():
    from common.config import ConfigError

    x, r, pair, force, point, L = _periodic_hex(6, 6, 1.0, 1.0)
    with pytest.raises(ConfigError, match="rev_size"):
        homogenise(x, r, np.zeros(len(x)), pair, np.zeros(len(pair), np.uint8), force, point,
                   u=np.zeros_like(x), d=3.0, box=(np.zeros(2), L, np.array([True, True])))
