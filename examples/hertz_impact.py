"""Two grains collide head on: the DEM engine against Hertz's closed form.

Two equal quartz spheres (radius 1 mm) approach at 1 m/s without damping or friction. Hertz
theory gives the largest overlap and the contact duration of the impact,

    delta_max = (15 m* v^2 / (16 E* sqrt(r*)))^(2/5),   t_c = 2.9432 delta_max / v,

with m* = m/2, r* = r/2 and the contact modulus E* = E_n of the force law
f_n = (4/3) E_n sqrt(r*) delta^(3/2) (paper eq. 4). The engine's velocity Verlet is second
order: at its default step (about 28 steps per contact) both agree to < 0.1 %.

Run:  python examples/hertz_impact.py          (units: mm, N, s, tonne)
"""

import math

import numpy as np

from dem.contact_laws import ContactParams
from dem.engine import Simulation
from dem.particles import Particles

R = 1.0                 # mm
RHO = 2.65e-9           # t/mm^3 (quartz)
E_N = 3.846153846e4     # N/mm^2: E* of two glass-like spheres, E = 70 GPa, nu = 0.3
V = 1000.0              # mm/s, the approach speed


def hertz(mstar: float, rstar: float, v: float = V) -> tuple[float, float]:
    """(delta_max, t_c) of an undamped Hertz impact."""
    dmax = (15.0 * mstar * v**2 / (16.0 * E_N * math.sqrt(rstar))) ** 0.4
    shape = 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9)  # (2/5) B(2/5, 1/2)
    return dmax, 2.0 * shape * dmax / v


def main() -> dict:
    # 1. two spheres 1 um apart, moving towards each other (3-d; the 2-d engine is the same)
    grains = Particles.spheres([[0.0, 0.0, 0.0], [2 * R + 1e-3, 0.0, 0.0]], R, RHO,
                               v=[[0.5 * V, 0.0, 0.0], [-0.5 * V, 0.0, 0.0]])
    law = ContactParams(E_n=E_N, E_t=0.0, D_n=0.0, mu0=0.0, mu=0.0)  # elastic, frictionless
    sim = Simulation(grains, None, law)           # dt: the engine's stable step
    # 2. step through the impact, recording the overlap 2R - |x1 - x0|
    t, overlap = [0.0], [-1e-3]
    while not (overlap[-1] < 0.0 and max(overlap) > 0.0):
        sim.step(1)
        t.append(sim.t)
        overlap.append(2 * R - (grains.x[1, 0] - grains.x[0, 0]))
    t, overlap = np.array(t), np.array(overlap)
    # 3. contact duration from the two zero crossings (linear interpolation), peak overlap
    #    from a parabola through the three largest samples
    inside = np.flatnonzero(overlap > 0)
    a, b = inside[0], inside[-1]
    t_in = np.interp(0.0, overlap[a - 1:a + 1], t[a - 1:a + 1])
    t_out = np.interp(0.0, overlap[b:b + 2][::-1], t[b:b + 2][::-1])
    k = int(np.argmax(overlap))
    c2, c1, c0 = np.polyfit(t[k - 1:k + 2], overlap[k - 1:k + 2], 2)
    dmax_dem = c0 - c1**2 / (4 * c2)
    # 4. compare with Hertz
    m = grains.mass[0]
    dmax, tc = hertz(0.5 * m, 0.5 * R)
    out = {"t_c": t_out - t_in, "t_c_hertz": tc, "delta_max": dmax_dem, "delta_max_hertz": dmax,
           "dt": sim.dt, "v_after": grains.v[:, 0].copy()}
    print(f"contact duration {out['t_c']:.6e} s, Hertz {tc:.6e} s "
          f"({100 * (out['t_c'] / tc - 1):+.3f} %, {tc / sim.dt:.0f} steps per contact)")
    print(f"largest overlap  {dmax_dem:.6e} mm, Hertz {dmax:.6e} mm "
          f"({100 * (dmax_dem / dmax - 1):+.3f} %)")
    print(f"velocities after the impact {out['v_after']} mm/s (exchanged: elastic)")
    return out


if __name__ == "__main__":
    main()
