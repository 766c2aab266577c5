"""Per-wall friction factor (Walls.friction): mu0 and mu at wall w are friction[w] x the
law's; 0 is a smooth wall (the 3-d biaxial test's plane-strain walls normal to e3).

A sphere launched sliding without spin on a plane under gravity (3-d, motion along e1):
- smooth wall: no tangential force, so v1 and omega keep their initial values exactly and
  nothing is dissipated by friction;
- factor 1: the ordinary law, it rolls at 5/7 v0 after t = 2 v0/(7 mu g);
- factor 0.5: it slides with the tangential wall force 0.5 mu f_n (return map) and
  decelerates at 0.5 mu g until rolling.
"""

import math

import numpy as np
import pytest

from dem.contact_laws import ContactParams
from dem.engine import Simulation
from dem.particles import Particles
from dem.walls import Walls

R, RHO, G, MU, V0 = 1.0, 2.65e-9, 9810.0, 0.5, 100.0
E_N = 1e4
PRM = ContactParams(E_n=E_N, E_t=1e2, D_n=2e-6, mu0=MU, mu=MU)


def sliding_sphere(factor):
    """A sphere resting at its static overlap on the floor z = 0 (wall 0, friction factor
    `factor`), a frictional side wall far away (wall 1), moving at V0 along e1."""
    m = RHO * 4.0 / 3.0 * math.pi * R**3
    delta0 = (3.0 * m * G / (4.0 * E_N * math.sqrt(R))) ** (2.0 / 3.0)
    p = Particles.spheres([[0.0, 0.0, R - delta0]], R, RHO, v=[[V0, 0.0, 0.0]])
    walls = Walls.planes([[0.0, 0.0, 0.0], [0.0, -50.0, 0.0]],
                         [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]], friction=[factor, 1.0])
    return Simulation(p, walls, PRM, gravity=[0.0, 0.0, -G])


def test_smooth_wall_keeps_the_tangential_velocity_and_gives_no_spin():
    sim = sliding_sphere(0.0)
    sim.step(20000)
    p = sim.particles
    assert np.count_nonzero(sim._whist.state[:, 0]) == 1  # the floor contact is open
    assert p.v[0, 0] == V0 and p.v[0, 1] == 0.0  # exact: no tangential force at all
    assert np.all(p.omega == 0.0)
    assert sim.walls.force[0, 0] == 0.0 and sim.walls.force[0, 1] == 0.0
    assert sim.energies()["dissipated_friction"] == 0.0
    assert np.all(sim._whist.xi == 0.0)  # no tangential spring was ever loaded


def _slide_and_roll(factor):
    """Run past the end of sliding at the friction factor; returns the sliding
    deceleration (fit over the first half of the slide), the ratio |f_t|/f_n of the floor
    during the slide, and the rolling velocity and spin after it."""
    sim = sliding_sphere(factor)
    mu_eff = factor * MU
    t_slide = 2.0 * V0 / (7.0 * mu_eff * G)
    n_slide = int(t_slide / sim.dt)
    ts, vs, ratios = [], [], []
    for _ in range(20):
        sim.step(n_slide // 40)
        f = sim.walls.force[0]
        ts.append(sim.t)
        vs.append(sim.particles.v[0, 0])
        ratios.append(math.hypot(f[0], f[1]) / abs(f[2]))
    decel = -np.polyfit(ts, vs, 1)[0]
    sim.step(n_slide)
    v_roll, spin = [], []
    for _ in range(200):  # average over the tangential spring's oscillation
        sim.step(max(1, n_slide // 100))
        v_roll.append(sim.particles.v[0, 0])
        spin.append(sim.particles.omega[0, 1] * R)
    return decel, np.array(ratios), float(np.mean(v_roll)), float(np.mean(spin))


def test_factor_one_wall_still_rolls_at_five_sevenths():
    decel, ratios, v_roll, spin = _slide_and_roll(1.0)
    assert decel == pytest.approx(MU * G, rel=0.01)
    assert v_roll == pytest.approx(5.0 / 7.0 * V0, rel=0.01)
    assert spin == pytest.approx(v_roll, rel=0.01)  # omega_2 r = v_1: no slip


def test_half_friction_wall_slides_at_half_mu():
    decel, ratios, v_roll, spin = _slide_and_roll(0.5)
    # sliding: the return map puts the tangential wall force on the cap 0.5 mu f_n
    np.testing.assert_allclose(ratios, 0.5 * MU, rtol=1e-9)
    assert decel == pytest.approx(0.5 * MU * G, rel=0.01)
    # the rolling speed 5/7 v0 does not depend on mu, only the time to reach it
    assert v_roll == pytest.approx(5.0 / 7.0 * V0, rel=0.01)
    assert spin == pytest.approx(v_roll, rel=0.01)


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
def test_bad_friction_factor_names_the_wall_and_value(bad):
    with pytest.raises(ValueError, match=r"walls\.friction\[1\] = .*allowed: finite >= 0"):
        Walls.planes([[0.0, 0.0, 0.0]] * 3, [[0.0, 0.0, 1.0]] * 3, friction=[1.0, bad, 0.0])
    with pytest.raises(ValueError, match=r"shape \(2,\); allowed: \(3,\)"):
        Walls.planes([[0.0, 0.0, 0.0]] * 3, [[0.0, 0.0, 1.0]] * 3, friction=[1.0, 0.0])


def test_friction_factor_survives_a_resume_and_old_state_dicts_default_to_one():
    sim = sliding_sphere(0.5)
    sim.step(500)
    d = sim.state_dict()
    resumed = Simulation.from_state_dict(d, PRM)
    np.testing.assert_array_equal(resumed.walls.friction, [0.5, 1.0])
    sim.step(500)
    resumed.step(500)
    np.testing.assert_array_equal(resumed.particles.v, sim.particles.v)
    old = {k: v for k, v in d.items() if k != "wall_friction"}  # a checkpoint before this
    np.testing.assert_array_equal(Simulation.from_state_dict(old, PRM).walls.friction,
                                  [1.0, 1.0])
    assert Walls.empty(3).friction.shape == (0,)
