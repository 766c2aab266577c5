"""Contact-law verification against closed forms (docs/design.md §3, the peer scene's Hertz impact, docs/performance.md).

Units mm, N, s, t. The peer scene's constants: R = 1 mm, rho = 2650 kg/m^3,
E* = 38.4615 GPa; a head-on impact at 1 m/s.
"""

import math
import time

import numpy as np
import pytest

from dem.contact_laws import ContactParams
from dem.engine import Simulation
from dem.particles import Particles
from dem.walls import Walls

R = 1.0
RHO = 2.65e-9
E_STAR = 3.846153846e4
V = 1000.0  # mm/s
I_HERTZ = 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9)  # (2/5) B(2/5, 1/2)


def hertz_closed_form(mstar, rstar, v=V, E_n=E_STAR):
    """delta_max and t_c of an undamped Hertz impact, f = (4/3) E_n sqrt(r*) delta^1.5."""
    dmax = (15.0 * mstar * v**2 / (16.0 * E_n * math.sqrt(rstar))) ** 0.4
    return dmax, 2.0 * I_HERTZ * dmax / v


def impact(wall, dt=None, D_n=0.0, gap=1e-3, dim=3, v=V, record=True, nsteps=0):
    """Run a head-on impact to separation; return (t_c, delta_max, sim, overlap series).
    record=False: just run nsteps in one call and time it (sim.loop_s)."""
    prm = ContactParams(E_n=E_STAR, E_t=0.0, D_n=D_n, mu0=0.0, mu=0.0)
    z = [0.0] * (dim - 1)
    if wall:
        p = Particles.spheres([[R + gap, *z]], R, RHO, v=[[-v, *z]])
        walls = Walls.planes([[0.0, *z]], [[1.0, *z]])
    else:
        p = Particles.spheres([[0.0, *z], [2 * R + gap, *z]], R, RHO,
                              v=[[0.5 * v, *z], [-0.5 * v, *z]])
        walls = None
    sim = Simulation(p, walls, prm, dt=dt, dt_check=dt is None)
    if not record:
        t0 = time.perf_counter()
        sim.step(nsteps)
        sim.loop_s = time.perf_counter() - t0
        return None, None, sim, None
    ts, ov = [0.0], [-gap]
    while True:
        sim.step(1)
        d = R - p.x[0, 0] if wall else 2 * R - (p.x[1, 0] - p.x[0, 0])
        ts.append(sim.t)
        ov.append(d)
        if d < 0 and max(ov) > 0:
            break
        assert len(ts) < 100000
    ts, ov = np.array(ts), np.array(ov)
    k = np.nonzero(ov > 0)[0]
    a, b = k[0], k[-1]
    t0 = ts[a - 1] - ov[a - 1] * (ts[a] - ts[a - 1]) / (ov[a] - ov[a - 1])
    t1 = ts[b] - ov[b] * (ts[b + 1] - ts[b]) / (ov[b + 1] - ov[b])
    m = int(np.argmax(ov))
    c = np.polyfit(ts[m - 1:m + 2], ov[m - 1:m + 2], 2)
    return t1 - t0, c[2] - c[1] ** 2 / (4 * c[0]), sim, ov


def _mass():
    return RHO * 4.0 / 3.0 * math.pi * R**3


@pytest.mark.parametrize("wall", [False, True], ids=["sphere-sphere", "sphere-wall"])
def test_hertz_impact_matches_closed_form_at_default_dt(wall):
    m = _mass()
    dmax, tc = hertz_closed_form(m if wall else 0.5 * m, R if wall else 0.5 * R)
    # the peer scene's reference numbers (independent check of the closed form itself)
    assert tc == pytest.approx(6.946124e-6 if wall else 6.046952e-6, rel=2e-6)
    t_c, d_max, sim, _ = impact(wall)
    assert sim.dt > 1e-7  # the default step, not a hand-picked small one
    assert t_c == pytest.approx(tc, rel=0.01)
    assert d_max == pytest.approx(dmax, rel=0.01)
    # undamped and frictionless: elastic up to the integrator's O((dt/t_c)^2) energy error
    ke0 = (0.5 if wall else 0.25) * m * V**2
    assert sim.energies()["kinetic"] == pytest.approx(ke0, rel=(sim.dt / tc) ** 2)


@pytest.mark.parametrize("wall", [False, True], ids=["sphere-sphere", "sphere-wall"])
def test_hertz_impact_error_is_second_order_in_dt(wall):
    m = _mass()
    dmax, tc = hertz_closed_form(m if wall else 0.5 * m, R if wall else 0.5 * R)
    errs = []
    for dt in (4e-7, 2e-7, 1e-7):
        t_c, d_max, _, _ = impact(wall, dt=dt)
        errs.append((abs(t_c / tc - 1), abs(d_max / dmax - 1)))
    errs = np.array(errs)
    order = np.log2(errs[:-1, 0] / errs[1:, 0])
    assert np.all(order > 1.8) and np.all(order < 2.3), order  # velocity Verlet: 2
    assert np.all(np.diff(errs[:, 1]) < 0)


def test_dashpot_restitution_decreases_and_energy_balance():
    """Restitution falls with D_n; kinetic energy lost = dashpot work (within 1 %)."""
    m = _mass()
    restitution = []
    for D_n in (1e-4, 3e-4, 1e-3):  # critical damping ~ 2 sqrt(k m*) = 7e-3
        _, _, sim, _ = impact(False, D_n=D_n)
        e = sim.energies()
        v_rel = sim.particles.v[1, 0] - sim.particles.v[0, 0]
        restitution.append(v_rel / V)
        lost = 0.25 * m * V**2 - e["kinetic"]
        assert e["elastic"] == 0.0  # separated
        assert lost > 0
        assert e["dissipated_damping"] == pytest.approx(lost, rel=0.01)
    assert 1.0 > restitution[0] > restitution[1] > restitution[2] > 0.0


def test_dashpot_force_never_pulls():
    """With strong damping the total normal force is clamped at zero, so the particles
    separate with a non-negative speed and no attraction."""
    _, _, sim, _ = impact(False, D_n=1e-4, dt=2e-8)
    assert sim.particles.v[1, 0] - sim.particles.v[0, 0] >= 0.0
    assert sim.energies()["dissipated_damping"] > 0


def _block_on_wall(dim, mu0, mu, E_t=1e2, F_n=1e-3):
    """A sphere pressed on the wall x_{D} = 0 by F_n at exact Hertz equilibrium overlap,
    rotation suppressed (torque zeroed by a hook): a sliding block."""
    prm = ContactParams(E_n=1e4, E_t=E_t, D_n=0.0, mu0=mu0, mu=mu)
    delta0 = (3.0 * F_n / (4.0 * 1e4 * math.sqrt(R))) ** (2.0 / 3.0)
    x = np.zeros((1, dim))
    x[0, -1] = R - delta0
    p = Particles.spheres(x, R, RHO)
    normal = np.zeros(dim)
    normal[-1] = 1.0
    walls = Walls.planes([np.zeros(dim)], [normal])
    sim = Simulation(p, walls, prm)
    return sim


@pytest.mark.parametrize("dim", [2, 3])
def test_friction_sticks_below_mu0_and_slides_at_mu(dim):
    mu0, mu, F_n, E_t = 0.8, 0.6, 1e-3, 1e2
    sim = _block_on_wall(dim, mu0, mu, E_t, F_n)
    m = sim.particles.mass[0]
    period = 2 * math.pi * math.sqrt(m / E_t)
    ramp = 40 * period  # quasi-static loading: no dynamic overshoot of the spring
    load = {"F": 0.0}

    def hook(s):
        s.force[0, -1] -= F_n
        s.force[0, 0] += load["F"]
        s.torque[:] = 0.0

    sim.hooks.append(hook)
    target = 0.95 * mu0 * F_n  # above mu F_n: only the static coefficient holds it
    nramp = int(ramp / sim.dt)
    for k in range(nramp):
        load["F"] = target * min(1.0, (k + 1) / nramp)
        sim.step(1)
    sim.step(int(5 * period / sim.dt))
    c = sim.contacts()
    assert c["state"].tolist() == [1]
    # static: the spring carries the load, xi = F/E_t, no frictional dissipation
    assert -c["force"][0, 0] == pytest.approx(target, rel=0.05)
    assert sim.particles.x[0, 0] == pytest.approx(target / E_t, rel=0.05)
    assert c["dissipation"][0] == 0.0
    # now exceed mu0 F_n: it slides, the friction force drops to mu F_n exactly
    load["F"] = 1.1 * mu0 * F_n
    x1, t1 = sim.particles.x[0, 0], sim.t
    sim.step(int(3 * period / sim.dt))
    c = sim.contacts()
    assert c["state"].tolist() == [2]
    assert -c["force"][0, 0] == pytest.approx(mu * F_n, rel=1e-6)
    # uniform acceleration (F - mu F_n)/m from here on
    v0 = sim.particles.v[0, 0]
    x0, t0 = sim.particles.x[0, 0], sim.t
    sim.step(2000)
    tt = sim.t - t0
    a = (1.1 * mu0 - mu) * F_n / m
    assert sim.particles.x[0, 0] - x0 == pytest.approx(v0 * tt + 0.5 * a * tt**2, rel=1e-3)
    assert sim.particles.x[0, 0] > x1 and sim.t > t1
    # frictional work = mu F_n x slip distance (spring energy is constant while sliding)
    e = sim.energies()
    assert e["dissipated_friction"] > 0


@pytest.mark.parametrize("dim", [2, 3])
def test_sliding_sphere_reaches_rolling_at_five_sevenths(dim):
    """A sphere launched sliding without spin on a frictional plane under gravity ends up
    rolling at v = 5/7 v0 (inertia 2/5 m r^2, also in 2-d)."""
    g, mu, v0 = 9810.0, 0.5, 100.0
    prm = ContactParams(E_n=1e4, E_t=1e2, D_n=2e-6, mu0=mu, mu=mu)
    F_n = _mass() * g
    delta0 = (3.0 * F_n / (4.0 * 1e4 * math.sqrt(R))) ** (2.0 / 3.0)
    x = np.zeros((1, dim))
    x[0, -1] = R - delta0
    v = np.zeros((1, dim))
    v[0, 0] = v0
    p = Particles.spheres(x, R, RHO, v=v)
    normal = np.zeros(dim)
    normal[-1] = 1.0
    grav = np.zeros(dim)
    grav[-1] = -g
    sim = Simulation(p, Walls.planes([np.zeros(dim)], [normal]), prm, gravity=grav)
    t_slide = 2.0 * v0 / (7.0 * mu * g)
    sim.step(int(1.5 * t_slide / sim.dt))
    vs, ws = [], []
    for _ in range(200):  # average over the tangential spring's oscillation
        sim.step(int(0.01 * t_slide / sim.dt))
        vs.append(sim.particles.v[0, 0])
        ws.append(sim.particles.omega[0, 0 if dim == 2 else 1])
    v_roll = np.mean(vs)
    assert v_roll == pytest.approx(5.0 / 7.0 * v0, rel=0.01)
    # rolling without slip: omega x r = -v (about e3 in 2-d, about e2 in 3-d for motion in x)
    spin = np.mean(ws) * R
    assert abs(spin) == pytest.approx(v_roll, rel=0.01)


def oblique_wall_impact(lever, E_t, mu0, mu, vx, vz):
    """Reference for a sphere hitting a plane obliquely, no spin, the law of
    contact_laws.py in continuous time: Hertz normal force (no dashpot), tangential spring
    xi' = v_t while sticking (E_t |xi| <= mu0 f_n), f_t = -mu f_n sign(xi) while sliding,
    back to sticking when the trial force would fall below the cap (E_t s v_t < mu f_n').
    lever(delta) is the contact point's distance from the centre. With W = spin about the
    axis n x e_t: v_t = v_x + a W, I W' = a f_t. Integrated with DOP853 (rtol 1e-12) from
    event to event (switches and separation located exactly). Returns (v_n, v_t, W) after
    the impact and the sequence of phases."""
    from scipy.integrate import solve_ivp

    m = _mass()
    inertia = 0.4 * m * R**2

    def f_n(delta):
        return (4.0 / 3.0) * E_STAR * math.sqrt(R) * max(delta, 0.0) ** 1.5

    y = np.array([R, vz, vx, 0.0, 0.0])  # centre height, v_n, v_t of the centre, W, xi
    t, sliding, s = 0.0, True, math.copysign(1.0, vx)  # f_n = 0 at the first touch: slip
    phases = []
    while True:
        def rhs(t, y, sliding=sliding, s=s):
            a, fn = lever(R - y[0]), f_n(R - y[0])
            ft = -s * mu * fn if sliding else -E_t * y[4]
            return [y[1], fn / m, ft / m, a * ft / inertia, 0.0 if sliding else y[2] + a * y[3]]

        def separation(t, y):
            return y[0] - R

        def slips(t, y):
            return E_t * abs(y[4]) - mu0 * f_n(R - y[0])

        def sticks(t, y, s=s):
            d = R - y[0]
            fn_rate = 2.0 * E_STAR * math.sqrt(R * max(d, 0.0)) * -y[1]
            return E_t * s * (y[2] + lever(d) * y[3]) - mu * fn_rate

        separation.terminal, separation.direction = True, 1
        slips.terminal, slips.direction = True, 1
        sticks.terminal, sticks.direction = True, -1
        events = [separation, sticks if sliding else slips]
        sol = solve_ivp(rhs, (t, t + 1e-3), y, method="DOP853", rtol=1e-12,
                        atol=1e-15 * abs(vz), events=events, first_step=1e-12)
        k = next(k for k, e in enumerate(sol.t_events) if len(e))
        t, y = sol.t_events[k][0], sol.y_events[k][0].copy()
        phases.append("slip" if sliding else "stick")
        if k == 0:
            return y[1:4], phases
        if sliding:   # the spring keeps the capped force
            y[4] = s * mu * f_n(R - y[0]) / E_t
        else:
            s = math.copysign(1.0, y[4])
        sliding = not sliding


@pytest.mark.parametrize("dim", [2, 3])
def test_oblique_wall_impact_matches_the_reference_with_lever_r_minus_half_delta(dim):
    """An oblique impact on a wall (slip, stick, then slip again), against the continuous
    law integrated to 1e-12: with the lever r - delta/2 (the pair's, as r_j -> inf) the
    rebound velocity and spin agree to 2e-4 at 1000 steps per contact (the stick-slip
    switches make the error O(dt): 3e-4 at 300, 7e-5 at 1000, 3e-5 at 3000 steps, measured).
    The levers r - delta and r (LAMMPS's wall/gran) move them by 1.3e-3 to 1.9e-3."""
    E_t, mu0, mu, vx, vz = 2000.0, 0.5, 0.4, 1000.0, -1000.0
    half, phases = oblique_wall_impact(lambda d: R - 0.5 * d, E_t, mu0, mu, vx, vz)
    assert phases == ["slip", "stick", "slip"]
    dmax, t_c = hertz_closed_form(_mass(), R, v=-vz)
    prm = ContactParams(E_n=E_STAR, E_t=E_t, D_n=0.0, mu0=mu0, mu=mu)
    x = np.zeros((1, dim))
    x[0, -1] = R + 1e-4
    v = np.zeros((1, dim))
    v[0, 0], v[0, -1] = vx, vz
    normal = np.zeros(dim)
    normal[-1] = 1.0
    p = Particles.spheres(x, R, RHO, v=v)
    sim = Simulation(p, Walls.planes([np.zeros(dim)], [normal]), prm, dt=t_c / 1000,
                     dt_check=False)
    sim.step(int(1.1e-4 / (-vz * sim.dt)) + 1050)  # approach, contact and separation
    assert p.x[0, -1] > R
    spin = -p.omega[0, 1] if dim == 3 else p.omega[0, 0]  # W of the reference
    got = np.array([p.v[0, -1], p.v[0, 0], spin])
    assert np.abs(got - half).max() < 2e-4 * np.abs(half).max()
    for other in (lambda d: R - d, lambda d: R):  # distinguishable at this accuracy
        ref, _ = oblique_wall_impact(other, E_t, mu0, mu, vx, vz)
        assert np.abs(ref - half)[1:].min() > 1e-3 * np.abs(half[1:]).min()


# --- optional damping terms (off by default; the peer scene's LIGGGHTS law for comparisons)

def _restitution_impact(wall, v, dt=1e-7):
    prm = ContactParams(E_n=E_STAR, E_t=0.0, D_n=0.0, mu0=0.0, mu=0.0,
                        damping="restitution", restitution=0.5)
    if wall:
        p = Particles.spheres([[R + 1e-3, 0.0, 0.0]], R, RHO, v=[[-v, 0.0, 0.0]])
        walls = Walls.planes([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]])
    else:
        p = Particles.spheres([[0.0, 0.0, 0.0], [2 * R + 1e-3, 0.0, 0.0]], R, RHO,
                              v=[[0.5 * v, 0.0, 0.0], [-0.5 * v, 0.0, 0.0]])
        walls = None
    sim = Simulation(p, walls, prm, dt=dt, dt_check=False)
    gap = lambda: p.x[0, 0] - R if wall else p.x[1, 0] - p.x[0, 0] - 2 * R  # noqa: E731
    touched = False
    while not (touched and gap() > 0):
        sim.step(20)
        touched |= gap() < 0
        assert sim.step_count < 200000
    v_out = p.v[0, 0] if wall else p.v[1, 0] - p.v[0, 0]
    return v_out / v, sim


@pytest.mark.parametrize("wall", [False, True], ids=["sphere-sphere", "sphere-wall"])
def test_restitution_model_gives_tsuji_restitution_at_any_speed(wall):
    """gamma_n = 2 sqrt(5/6)|beta| sqrt(S_n m*) (LIGGGHTS hertz, not clamped): at e = 0.5
    the measured restitution is 0.501 (the peer scene's reference, LIGGGHTS at dt = 1e-7 s) and, as the
    damping scales with the Hertz stiffness, independent of the impact speed and of the
    pair/wall geometry; the KE lost equals the dashpot work."""
    m = _mass()
    e1, sim = _restitution_impact(wall, V)
    # the same number of steps per contact (t_c ~ v^-1/5): the discrete impacts are
    # similar too, so only the start phase differs
    e01, _ = _restitution_impact(wall, 0.1 * V, dt=1e-7 * 10**0.2)
    assert e1 == pytest.approx(0.501, abs=0.005)
    assert e01 == pytest.approx(e1, rel=1e-3)  # a constant D_n: 0.58 vs 0.84 (D_n = 1e-3)
    ke0 = (0.5 if wall else 0.25) * m * V**2
    en = sim.energies()
    assert en["dissipated_damping"] == pytest.approx(ke0 - en["kinetic"], rel=0.01)


def test_tangential_dashpot_is_a_damped_oscillator():
    """A sphere resting on a wall under gravity, sticking (mu huge), launched tangentially:
    the contact-point slip obeys m_eff xi'' = -E_t xi - D_t xi' with 1/m_eff = 1/m + a^2/I,
    a = R - delta/2 the lever (rotation couples in), so the period and the ratio of successive
    peaks are those of the damped oscillator (dt = 1/1700 period: O(dt) dashpot lag 0.4 %);
    energy is conserved with the dashpot work."""
    g, E_n, E_t, zeta, v0, dt = 9810.0, 1e4, 1e2, 0.1, 1.0, 2e-8
    m = _mass()
    inertia = 0.4 * m * R**2
    delta0 = (3.0 * m * g / (4.0 * E_n * math.sqrt(R))) ** (2.0 / 3.0)
    h = R - delta0
    a = R - 0.5 * delta0  # lever arm of the wall contact
    m_eff = 1.0 / (1.0 / m + a * a / inertia)
    D_t = 2.0 * zeta * math.sqrt(E_t * m_eff)
    prm = ContactParams(E_n=E_n, E_t=E_t, D_n=0.0, mu0=1e3, mu=1e3, D_t=D_t)
    p = Particles.spheres([[0.0, 0.0, h]], R, RHO, v=[[v0, 0.0, 0.0]])
    sim = Simulation(p, Walls.planes([[0.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]]), prm, dt=dt,
                     gravity=[0.0, 0.0, -g])
    e0 = sum(sim.energies().values())  # kinetic + elastic + gravity, nothing dissipated
    w_d = math.sqrt(E_t / m_eff) * math.sqrt(1.0 - zeta**2)
    xi = []
    for _ in range(int(3.2 * 2 * math.pi / w_d / dt)):
        sim.step(1)
        xi.append(sim._whist.xi[0, 0, 0])
    xi = np.array(xi)
    peaks = [k for k in range(1, xi.size - 1) if xi[k - 1] < xi[k] >= xi[k + 1] and xi[k] > 0]
    assert len(peaks) >= 3
    ratio = xi[peaks[1]] / xi[peaks[0]]
    assert ratio == pytest.approx(math.exp(-2 * math.pi * zeta / math.sqrt(1 - zeta**2)),
                                  rel=0.01)
    assert (peaks[2] - peaks[1]) * dt == pytest.approx(2 * math.pi / w_d, rel=0.01)
    en = sim.energies()
    # only the slip mode's energy 0.5 m_eff v0^2 (2/7 of the KE) can be dissipated: the
    # angular momentum about the contact point is kept (the sphere ends up rolling at 5/7
    # v0); after 3.2 periods 1 - exp(-4.0) = 98 % of it is gone
    assert en["dissipated_damping"] == pytest.approx(0.5 * m_eff * v0**2, rel=0.03)
    assert sum(en.values()) == pytest.approx(e0, rel=0.01)


def test_damping_options_are_validated():
    with pytest.raises(ValueError, match="damping"):
        ContactParams(damping="tsuji")
    with pytest.raises(ValueError, match="restitution"):
        ContactParams(damping="restitution", restitution=0.0)
    with pytest.raises(ValueError, match="D_t"):
        ContactParams(D_t=-1.0)
    k = ContactParams().kernel_params()
    assert (k.D_t, k.tsuji, k.c_damp) == (0.0, False, 0.0)  # off by default
    c = ContactParams(damping="restitution", restitution=0.5).damping_coefficient
    assert c == pytest.approx(2 * math.sqrt(5 / 6) * 0.215454, rel=1e-5)  # the peer scene's beta
