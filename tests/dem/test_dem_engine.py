"""Engine behaviour: conservation laws, time-step limits, determinism, resume identity,
divergence diagnosis, walls and hooks."""

import math
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

from dem.contact_laws import ContactParams
from dem.engine import DivergenceError, Simulation, stable_time_step, time_step_limits
from dem.particles import Particles
from dem.walls import Walls

ROOT = Path(__file__).resolve().parents[2]

RHO = 2.65e-9


def _cloud(dim, n_side, seed, speed=3000.0, spacing=2.05, orientation=False):
    rng = np.random.default_rng(seed)
    g = np.arange(n_side) * spacing
    x = np.stack(np.meshgrid(*[g] * dim, indexing="ij"), -1).reshape(-1, dim)
    x += rng.uniform(-0.02, 0.02, x.shape)
    r = rng.uniform(0.6, 1.0, len(x))
    rdim = 1 if dim == 2 else 3
    return Particles.spheres(x, r, RHO, v=rng.uniform(-speed, speed, x.shape),
                             omega=rng.uniform(-3000, 3000, (len(x), rdim)),
                             orientation=orientation)


def _box(dim, L):
    pts, nrm = [], []
    for d in range(dim):
        e = np.zeros(dim)
        e[d] = 1.0
        pts += [np.full(dim, -1.2), np.full(dim, L)]
        nrm += [e, -e]
    return Walls.planes(pts, nrm)


def _momenta(p):
    lin = (p.mass[:, None] * p.v).sum(axis=0)
    if p.dim == 2:
        ang = np.sum(p.mass * (p.x[:, 0] * p.v[:, 1] - p.x[:, 1] * p.v[:, 0])
                     + p.inertia * p.omega[:, 0])
    else:
        ang = (np.cross(p.x, p.mass[:, None] * p.v) + p.inertia[:, None] * p.omega).sum(axis=0)
    return lin, np.atleast_1d(ang)


@pytest.mark.parametrize("dim", [2, 3])
def test_free_collisions_conserve_linear_and_angular_momentum(dim):
    """Frictional, damped collisions without walls: momentum and angular momentum about
    the origin (orbital + spin) are conserved to round-off."""
    p = _cloud(dim, 8 if dim == 2 else 4, 1)
    p.x += 5.0  # moment arm away from the origin
    prm = ContactParams(E_n=1e4, E_t=1e2, D_n=1e-5, mu0=0.5, mu=0.4)
    sim = Simulation(p, None, prm)
    lin0, ang0 = _momenta(p)
    sim.step(3000)
    e = sim.energies()
    assert e["dissipated_friction"] > 0 and e["dissipated_damping"] > 0  # collisions happened
    lin, ang = _momenta(p)
    scale_l = np.sum(p.mass * np.linalg.norm(p.v, axis=1))
    scale_a = np.sum(p.mass * np.linalg.norm(p.x, axis=1) * np.linalg.norm(p.v, axis=1))
    assert np.max(np.abs(lin - lin0)) < 1e-13 * scale_l
    assert np.max(np.abs(ang - ang0)) < 1e-13 * scale_a


@pytest.mark.parametrize("dim", [2, 3])
def test_energy_drift_bounded_in_undamped_frictionless_gas(dim):
    """No damping, no friction, elastic walls: total energy stays within the shadow-energy
    bound of velocity Verlet, and the error falls as dt^2."""
    drift = []
    for safety in (0.2, 0.1):
        p = _cloud(dim, 8 if dim == 2 else 4, 2)
        prm = ContactParams(E_n=1e4, E_t=0.0, D_n=0.0, mu0=0.0, mu=0.0)
        sim = Simulation(p, _box(dim, 2.05 * (8 if dim == 2 else 4) - 0.8), prm,
                         dt_safety=safety)
        e0 = sim.energies()["kinetic"]
        worst = 0.0
        steps = int(round(6e-4 / sim.dt))
        for _ in range(20):
            sim.step(steps // 20)
            e = sim.energies()
            worst = max(worst, abs(e["kinetic"] + e["elastic"] - e0) / e0)
        assert sim.coordination() >= 0 and sim.neighbour_builds > 1
        drift.append(worst)
    assert drift[0] < 2e-3
    assert drift[1] < 0.5 * drift[0]  # second order: ~1/4


def test_time_step_respects_hertz_and_dashpot_limits():
    p = Particles.spheres(np.zeros((1, 2)), 0.5, 2.65e-9)
    light = ContactParams(D_n=1e-8)
    heavy = ContactParams()  # Table 1: D_n = 100 N s/mm, docs/design.md §3 'Time step'
    lim = time_step_limits(p, heavy)
    m = p.mass[0]
    assert lim["dashpot"] == pytest.approx(2 * m / (6 * 100.0))
    assert lim["dashpot"] < 1e-11 < lim["hertz"]  # the hard case: dashpot binds
    assert stable_time_step(p, heavy) == pytest.approx(0.2 * lim["dashpot"])
    assert stable_time_step(p, light) == pytest.approx(
        0.2 * min(time_step_limits(p, light)["rayleigh"], time_step_limits(p, light)["hertz"]))
    with pytest.raises(ValueError, match="dt"):
        Simulation(p, None, heavy, dt=1e-9)


@pytest.mark.parametrize("factor, stable", [(0.9, True), (1.1, False)])
def test_explicit_dashpot_stability_limit(factor, stable):
    """A grain held between two walls with both contacts compressed and a dashpot far
    above critical: the damping eigenvalue is 2 D_n/m, so the explicit step is stable
    exactly below dt = m/D_n (the 'lambda' of time_step_limits, here 2)."""
    E_n, D_n, v0 = 1e4, 1e-1, 1e-4
    p = Particles.spheres([[0.0, 0.0]], 1.0, RHO, v=[[v0, 0.0]])
    m = p.mass[0]
    walls = Walls.planes([[-0.999, 0.0], [0.999, 0.0]], [[1.0, 0.0], [-1.0, 0.0]])
    prm = ContactParams(E_n=E_n, E_t=0.0, D_n=D_n, mu0=0.0, mu=0.0)
    sim = Simulation(p, walls, prm, dt=factor * m / D_n, dt_check=False)
    k = 2 * E_n * math.sqrt(1e-3)
    assert sim.dt < 0.05 * 2 * math.sqrt(m / k)  # the spring is resolved: damping decides
    v = []
    for _ in range(16):
        sim.step(1)
        v.append(abs(sim.particles.v[0, 0]))
    growth = (v[-1] / v[0]) ** (1.0 / 15)
    # the velocity mode is multiplied by (1 - 2 D dt/m) = -0.8 or -1.2 per step
    assert growth == pytest.approx(abs(1 - 2 * factor), rel=0.02)
    assert (growth < 1.0) == stable


@pytest.mark.parametrize("dim", [2, 3])
def test_resume_is_bitwise_identical_and_paths_agree(dim):
    """state_dict at step k -> from_state_dict -> same bits as the uninterrupted run; the
    hook path (per-step Python loop) gives the same bits as the fused loop."""
    prm = ContactParams(E_n=1e4, E_t=1e2, D_n=1e-5, mu0=0.6, mu=0.5)
    n = 8 if dim == 2 else 4

    def make():
        p = _cloud(dim, n, 7, orientation=True)
        walls = _box(dim, 2.05 * n - 0.8)
        walls.kind[-1] = 1
        walls.velocity[-1, -1] = -200.0  # a moving platen
        g = np.zeros(dim)
        g[-1] = -9810.0
        return Simulation(p, walls, prm, gravity=g)

    ref = make()
    ref.step(900)
    split = make()
    split.step(437)
    d = split.state_dict()
    resumed = Simulation.from_state_dict(d, prm)
    resumed.step(463)
    hooked = make()
    hooked.hooks.append(lambda s: None)
    hooked.step(900)
    for other in (resumed, hooked):
        for name in ("x", "v", "omega", "phi"):
            np.testing.assert_array_equal(getattr(ref.particles, name),
                                          getattr(other.particles, name))
        np.testing.assert_array_equal(ref.walls.force, other.walls.force)
        assert ref.t == other.t and ref.step_count == other.step_count == 900
        assert ref.energies() == other.energies()
    assert ref.energies()["dissipated_friction"] > 0
    if dim == 3:
        assert not np.all(ref.particles.quat[:, 0] == 1.0)  # the orientation was integrated
        np.testing.assert_array_equal(ref.particles.quat, resumed.particles.quat)
    # the state_dict holds copies
    d["x"][:] = 0.0
    assert not np.shares_memory(d["x"], split.particles.x)


@pytest.mark.parametrize("law", ["paper", "restitution"])
def test_results_do_not_depend_on_thread_count(monkeypatch, law):
    """One thread and all threads give the same bits (fixed chunks, every sum in a fixed
    order; the gather adds the sum of the incoming shares to the own-row sum)."""
    import dem.engine

    monkeypatch.setattr(dem.engine, "SERIAL_BELOW", 0)  # use the threads even for small N
    prm = ContactParams(E_n=1e4, E_t=1e2, D_n=1e-5, mu0=0.6, mu=0.5)
    if law == "restitution":
        prm = ContactParams(E_n=1e4, E_t=1e2, mu0=0.6, mu=0.5, damping="restitution")
    out = []
    nthreads = numba.config.NUMBA_NUM_THREADS
    for threads in sorted({1, nthreads}):
        numba.set_num_threads(threads)
        try:
            p = _cloud(3, 5, 4)
            sim = Simulation(p, _box(3, 2.05 * 5 - 0.8), prm)
            assert sim.threads() == threads
            sim.step(700)
            out.append((p.x.copy(), p.omega.copy(), sim.energies()))
        finally:
            numba.set_num_threads(nthreads)
    assert out[0][2]["dissipated_friction"] > 0 and out[0][2]["dissipated_damping"] > 0
    for x, om, en in out[1:]:
        np.testing.assert_array_equal(out[0][0], x)
        np.testing.assert_array_equal(out[0][1], om)
        assert en == out[0][2]


def test_check_state_names_step_particle_and_cause():
    prm = ContactParams(E_n=1e4, E_t=0.0, D_n=0.0, mu0=0.0, mu=0.0)
    p = _cloud(2, 3, 0, speed=10.0)
    sim = Simulation(p, None, prm)
    sim.step(3)
    sim.check_state()
    p.v[4, 1] = np.nan
    with pytest.raises(DivergenceError) as err:
        sim.check_state()
    assert (err.value.step, err.value.particle) == (3, 4) and "non-finite v" in err.value.cause
    # deep overlap (60 % of the radius)
    p = Particles.spheres([[0.0, 0.0], [1.4, 0.0]], 1.0, RHO)
    sim = Simulation(p, None, prm, dt=1e-9)
    sim.step(1)
    with pytest.raises(DivergenceError, match="overlap") as err:
        sim.check_state()
    assert err.value.particle == 0
    # a particle crossing more than half its radius per step
    p = Particles.spheres([[0.0, 0.0], [5.0, 0.0]], 1.0, RHO, v=[[0.0, 0.0], [0.0, 1e7]])
    sim = Simulation(p, None, prm)
    sim.step(1)
    with pytest.raises(DivergenceError, match="blow-up") as err:
        sim.check_state()
    assert err.value.particle == 1


def test_stiffest_contact_check_at_run_time():
    prm = ContactParams(E_n=1e4, E_t=0.0, D_n=0.0, mu0=0.0, mu=0.0)
    p = Particles.spheres([[0.0, 0.0], [1.6, 0.0]], 1.0, RHO)  # 40 % overlap, at rest
    lim = time_step_limits(p, prm)
    sim = Simulation(p, None, prm, dt=0.99 * lim["rayleigh"], dt_check=True)

    def hold(s):  # an external load keeps the pair pressed together
        s.force[:] = 0.0

    sim.hooks.append(hold)
    sim.step(1)
    with pytest.raises(DivergenceError, match="stiffest contact"):
        sim.check_state()


def test_wall_reaction_and_moving_platen():
    """A grain settled on a floor under gravity: the floor carries m g; a platen moves
    by velocity * dt per step."""
    g = 9810.0
    m = RHO * 4 / 3 * np.pi
    delta0 = (3.0 * m * g / (4.0 * 1e4)) ** (2.0 / 3.0)  # static Hertz overlap
    p = Particles.spheres([[0.0, 1.0 - delta0]], 1.0, RHO)
    walls = Walls.planes([[0.0, 0.0], [0.0, 10.0]], [[0.0, 1.0], [0.0, -1.0]], kinds=[0, 1])
    walls.velocity[1, 1] = -50.0
    prm = ContactParams(E_n=1e4, E_t=1e2, D_n=2e-5, mu0=0.5, mu=0.5)
    sim = Simulation(p, walls, prm, gravity=[0.0, -g])
    sim.step(4000)
    assert walls.force[0, 1] == pytest.approx(-m * g, rel=1e-3)  # pushed down on the floor
    assert walls.force[1, 1] == 0.0
    assert walls.point[1, 1] == pytest.approx(10.0 - 50.0 * sim.t, rel=1e-12)
    c = sim.contacts()
    assert c["pair"].tolist() == [[0, -1]] and c["kind"].tolist() == [1]
    # the middle of the overlap, as for a pair (lever r - delta/2)
    delta = 1.0 - p.x[0, 1]
    assert delta > 0.5 * delta0
    assert c["point"][0] == pytest.approx([0.0, -0.5 * delta], abs=1e-12)


def test_hook_force_and_gravity_free_flight():
    """A hook's constant force F and gravity give x = x0 + (F/m + g) t^2/2 (exact for
    velocity Verlet with constant force)."""
    p = Particles.spheres([[0.0, 0.0, 0.0]], 1.0, RHO)
    sim = Simulation(p, None, ContactParams(D_n=0.0), gravity=[0.0, 0.0, -9810.0], dt=1e-6)
    F = np.array([1e-6, 0.0, 0.0])

    def push(s):
        s.force[0] += F

    sim.hooks.append(push)
    sim.step(1000)
    a = F / p.mass[0] + np.array([0.0, 0.0, -9810.0])
    np.testing.assert_allclose(p.x[0], 0.5 * a * sim.t**2, rtol=1e-9)


@pytest.mark.parametrize("where", ["hook", "between_calls"])
def test_radius_growth_without_invalidate_rebuilds_the_list(where):
    """Two grains at rest 0.15 mm apart (skin 0.1: not in the list). Growing one by 0.2 mm
    without invalidate(), in a hook or between step() calls, must count as travel, rebuild
    the list and give the contact: the right grain is pushed away (+x)."""
    p = Particles.spheres([[0.0, 0.0, 0.0], [2.15, 0.0, 0.0]], 1.0, RHO)
    sim = Simulation(p, None, ContactParams(D_n=0.0), dt=1e-7, skin=0.1)
    assert sim._nl.nbr.size == 0 and sim.neighbour_builds == 1

    def grow(s):
        s.particles.radius[0] += 0.001

    if where == "hook":
        sim.hooks.append(grow)
        sim.step(200)
    else:
        for _ in range(200):
            grow(sim)
            sim.step(1)
    assert p.radius[0] >= 1.2 - 1e-9  # (the hook also runs at the set-up evaluation)
    assert sim.neighbour_builds >= 2
    assert p.v[1, 0] > 0.0 and p.v[0, 0] < 0.0


def test_orientation_quaternion_of_a_free_spin_is_the_closed_form():
    """A free sphere spinning at constant omega: q(t) = (cos(|w|t/2), sin(|w|t/2) w/|w|),
    unit length to round-off; without orientation=True no quaternion is kept or updated."""
    w = np.array([[3.0e4, -1.0e4, 2.0e4]])  # rad/s: 1.9 rad per 50 us
    p = Particles.spheres([[0.0, 0.0, 0.0]], 1.0, RHO, omega=w, orientation=True)
    sim = Simulation(p, None, ContactParams(D_n=0.0), dt=1e-8)
    sim.step(5000)
    ang = np.linalg.norm(w) * sim.t
    exact = np.concatenate([[math.cos(ang / 2)], math.sin(ang / 2) * w[0] / np.linalg.norm(w)])
    # the per-step series is exact to round-off: the error is 5000 steps of round-off
    np.testing.assert_allclose(p.quat[0], exact, atol=1e-10)
    assert abs(np.linalg.norm(p.quat[0]) - 1.0) < 1e-13
    np.testing.assert_allclose(p.phi[0], w[0] * sim.t, rtol=1e-12)
    q = Particles.spheres([[0.0, 0.0, 0.0]], 1.0, RHO, omega=w)
    Simulation(q, None, ContactParams(D_n=0.0), dt=1e-8).step(10)
    assert q.quat is None
    with pytest.raises(ValueError, match="quat"):
        Particles(x=np.zeros((1, 2)), v=np.zeros((1, 2)), omega=np.zeros((1, 1)),
                  phi=np.zeros((1, 1)), radius=np.ones(1), mass=np.ones(1),
                  inertia=np.ones(1), group=np.zeros(1), quat=np.zeros((1, 4)),
                  x0=np.zeros((1, 2)))


def test_scene_needs_only_what_it_uses():
    p = _cloud(2, 4, 0)
    sim = Simulation(p, None, ContactParams(mu0=0.0, mu=0.0))
    assert sim._hist.xi.shape[0] == 0 and sim._whist.xi.shape[0] == 0  # no tangential history
    assert sim.force.shape == (16, 2) and sim.torque.shape == (16, 1)
    assert p.quat is None
    assert "potential_gravity" not in sim.energies()


def _threading_probe(**env):
    """serial_below() and the threading layer in a fresh process (the layer is chosen once
    per process, at the first parallel region)."""
    code = ("import dem, dem.engine as e, numba; dem.prefer_openmp(); n = e.serial_below(); "
            "print(n, numba.threading_layer())")
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_THREADING")} | env
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    return int(out[0]), out[1]


def test_threading_layer_openmp_first_user_choice_wins():
    """The entry points (dem.prefer_openmp) put OpenMP first (idle workers spin: ~2 us per
    region on two threads, so two chunks are worth two threads); a user's
    NUMBA_THREADING_LAYER wins, and with another layer a step stays on one thread below
    4000 particles. Importing dem leaves numba's order alone."""
    from dem.integrator import CHUNK

    try:
        import numba.np.ufunc.omppool  # noqa: F401
        omp = True
    except ImportError:  # no libgomp on this machine: numba's own order applies
        omp = False
    n, layer = _threading_probe()
    assert (layer == "omp") == omp
    assert n == (2 * CHUNK if omp else 4000)
    assert _threading_probe(NUMBA_THREADING_LAYER="workqueue") == (4000, "workqueue")
    code = ("import numba; before = list(numba.config.THREADING_LAYER_PRIORITY); import dem, "
            "dem.engine, dem.biaxial, dem.scene_file; "
            "print(before == numba.config.THREADING_LAYER_PRIORITY)")
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_THREADING")}
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True,
                          capture_output=True, text=True).stdout.strip() == "True"
