"""Periodic boxes (walls.PeriodicBox): nearest-image neighbour search and contacts, against
brute force, the interior contact, conservation laws and resume; the file scene's box."""

import h5py
import numpy as np
import pytest

from common.config import ConfigError
from common.periodic import minimum_image
from dem.contact_laws import ContactParams
from dem.engine import Simulation
from dem.neighbours import brute_force_pairs, build_pairs
from dem.particles import Particles
from dem.walls import PeriodicBox

RHO = 2.65e-9


def _cloud(n, dim, L, seed, periodic):
    """Radii 0.2-0.5 mm at random positions, shifted by whole periods along the periodic
    axes (unwrapped positions, as the engine keeps them)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, L, (n, dim))
    r = rng.uniform(0.2, 0.5, n)
    shift = rng.integers(-2, 3, (n, dim)) * L * np.asarray(periodic)
    return x + shift, r


@pytest.mark.parametrize("dim, periodic", [(2, [True, True]), (2, [True, False]),
                                           (3, [True, True, True]), (3, [False, True, True])])
def test_periodic_pairs_are_the_nearest_image_brute_force_set(dim, periodic):
    L = 6.0
    x, r = _cloud(300 if dim == 2 else 600, dim, L, 1, periodic)
    period = np.where(periodic, L, 0.0)
    for skin in (0.05, 0.3):
        row, nbr = build_pairs(x, r, skin, (np.zeros(dim), period))
        got = np.stack([np.repeat(np.arange(r.size), np.diff(row)), nbr], 1)
        ref = brute_force_pairs(x, r, skin, period)
        np.testing.assert_array_equal(got, ref)
        # most pairs are pairs of images (the test would pass without them otherwise)
        assert len(ref) > 2 * len(brute_force_pairs(x, r, skin))


def _pair(box, shift, v=1000.0):
    """Two spheres r = 1 mm approaching head-on along x, the first at x0 + shift."""
    x = np.array([[0.0, 0.0, 0.0], [2.001, 0.0, 0.0]])
    x[0, 0] += shift
    p = Particles.spheres(x, 1.0, RHO, v=[[0.5 * v, 0.0, 0.0], [-0.5 * v, 0.0, 0.0]])
    prm = ContactParams(E_n=3.846153846e4, E_t=2e3, D_n=0.0, mu0=0.5, mu=0.5)
    return Simulation(p, None, prm, dt=1e-8, dt_check=False, box=box)


def test_impact_across_the_boundary_is_the_impact_inside():
    """The same head-on impact with the first sphere moved by one period (so the pair
    touches through the boundary) and in the open: the same trajectory to round-off of the
    positions' size (|x| ~ L, 1e-13 relative)."""
    L = 10.0
    box = PeriodicBox([-5.0, -5.0, -5.0], [5.0, 5.0, 5.0], [True, False, False])
    far, near = _pair(box, L), _pair(None, 0.0)
    for sim in (far, near):
        sim.step(1500)   # through the contact (t_c = 6 us) and apart
    assert far.particles.v[0, 0] < 0.0   # they bounced
    np.testing.assert_allclose(far.particles.v, near.particles.v, rtol=0, atol=1e-9 * 1000)
    np.testing.assert_allclose(far.particles.x - [[L, 0, 0], [0, 0, 0]], near.particles.x,
                               rtol=0, atol=1e-10)


def _periodic_gas(dim, seed=3):
    L = 8.0
    rng = np.random.default_rng(seed)
    k = 7
    g = (np.stack(np.meshgrid(*[np.arange(k)] * dim, indexing="ij"), -1).reshape(-1, dim)
         + 0.5) * (L / k)
    x = g + rng.uniform(-0.05, 0.05, g.shape) + rng.integers(-1, 2, g.shape) * L  # unwrapped
    r = rng.uniform(0.4, 0.5, len(x))   # 1.04 mm apart at least: no initial overlap
    v = rng.normal(scale=300.0, size=x.shape)
    p = Particles.spheres(x, r, RHO, v=v)
    prm = ContactParams(E_n=1e4, E_t=1e2, D_n=2e-6, mu0=0.5, mu=0.4)
    box = PeriodicBox(np.zeros(dim), np.full(dim, L), np.ones(dim, bool))
    return Simulation(p, None, prm, box=box), L


@pytest.mark.parametrize("dim", [2, 3])
def test_periodic_gas_conserves_momentum_with_contacts_through_the_boundary(dim):
    """A damped frictional gas in a fully periodic box: the total momentum is conserved to
    round-off (every contact pair's forces cancel, also through the boundary), and the
    contacts include pairs across it."""
    sim, L = _periodic_gas(dim)
    p = sim.particles
    p0 = (p.mass[:, None] * p.v).sum(0)
    crossed = 0
    for _ in range(20):
        sim.step(200)
        c = sim.contacts()
        i, j = c["pair"][:, 0], c["pair"][:, 1]
        crossed += int(np.sum(np.abs(p.x[i] - p.x[j]).max(axis=1) > 0.5 * L))
        scale = np.abs(p.mass[:, None] * p.v).sum()
        assert np.abs((p.mass[:, None] * p.v).sum(0) - p0).max() < 1e-12 * scale
    assert crossed > 0
    assert np.any(p.x > L) and np.any(p.x < 0)  # positions are not wrapped
    # the contacts' points are the middle of the nearest-image overlap
    d = minimum_image(p.x[i] - p.x[j], sim.box.period)
    dist = np.linalg.norm(d, axis=1)
    ri = p.radius[i]
    expect = p.x[i] - (ri - 0.5 * (ri + p.radius[j] - dist))[:, None] * d / dist[:, None]
    np.testing.assert_allclose(c["point"], expect, atol=1e-12)


def test_periodic_resume_is_bitwise():
    sim, _ = _periodic_gas(3, seed=5)
    sim.step(300)
    twin = Simulation.from_state_dict(sim.state_dict(), sim.params)
    assert twin.box is not None and np.array_equal(twin.box.period, sim.box.period)
    sim.step(700)
    twin.step(700)
    assert sim.particles.x.tobytes() == twin.particles.x.tobytes()
    assert sim.particles.omega.tobytes() == twin.particles.omega.tobytes()


def test_a_box_too_short_for_one_image_is_refused():
    p = Particles.spheres([[0.0, 0.0], [1.5, 0.0]], 0.5, RHO)
    box = PeriodicBox([0.0, 0.0], [2.0, 2.0], [True, True])  # 2 (2 r + skin) = 2.1
    with pytest.raises(ValueError, match="periodic box length 2 mm"):
        Simulation(p, None, ContactParams(), box=box)
    with pytest.raises(ValueError, match="hi > lo"):
        PeriodicBox([0.0, 0.0], [0.0, 4.0], [True, False])


def _scene(tmp_path, periodic, box_hi):
    x, r = _cloud(40, 2, 6.0, 7, [True, True])
    x = np.mod(x, 6.0)
    keep = [0]
    for k in range(1, len(r)):   # no initial overlaps (through the boundary too)
        d = np.linalg.norm(minimum_image(x[keep] - x[k], np.array([6.0, 6.0])), axis=1)
        if np.all(d > r[keep] + r[k]):
            keep.append(k)
    x, r = x[keep], r[keep]
    csv = tmp_path / "p.csv"
    rng = np.random.default_rng(2)
    v = rng.normal(scale=50.0, size=x.shape)
    np.savetxt(csv, np.column_stack([x, r, v]), delimiter=",", header="x,y,radius,vx,vy",
               comments="")
    toml = tmp_path / "scene.toml"
    toml.write_text(f"""scene = "file"
dim = 2
[material]
D_n = 1e-6
[file]
particles = "{csv.name}"
duration = 2e-4
n_frames = 2
periodic = {str(periodic).lower()}
box_lo = [0.0, 0.0]
box_hi = {box_hi}
""")
    return toml


def test_file_scene_in_a_periodic_box_writes_the_box_to_dem_h5(tmp_path):
    from dem.config import load_config
    from dem.scene_file import run_scene

    cfg = load_config(_scene(tmp_path, [True, False], [6.0, 6.0]))
    cfg["output"]["progress"] = False
    path = run_scene(cfg, tmp_path / "out")
    with h5py.File(path, "r") as f:
        assert f.attrs["periodic"].tolist() == [1, 0]
        assert f.attrs["box_lo"].tolist() == [0.0, 0.0]
        assert f.attrs["box_hi"].tolist() == [6.0, 6.0]


def test_file_scene_box_is_validated(tmp_path):
    from dem.config import load_config
    from dem.scene_file import load_scene

    with pytest.raises(ConfigError, match="file.box_hi"):
        load_config(_scene(tmp_path, [True, False], [0.0, 6.0]))
    with pytest.raises(ConfigError, match="file.periodic"):
        load_config(_scene(tmp_path, [1, 0], [6.0, 6.0]))
    cfg = load_config(_scene(tmp_path, [True, True], [1.5, 6.0]))
    with pytest.raises(ConfigError, match=r"file.box_hi\[0\]"):
        load_scene(cfg)
