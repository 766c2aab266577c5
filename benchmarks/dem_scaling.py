"""µs per particle-step of the DEM engine against N (1e3, 1e4, 1e5) in 2-d and 3-d,
single-threaded and with Numba's parallel threads, plus contacts per particle.

Scene: a dense jittered lattice of grains (radii uniform in [0.4995, 0.5005] mm) in
a box of fixed walls, frictional Table-1 law with a resolvable dashpot, no gravity,
Verlet skin 0.05 mm: the regime of the biaxial runs. Each configuration is timed after a
compile/warm-up run; repeats give min and median.

usage: NUMBA_NUM_THREADS=2 python benchmarks/dem_scaling.py [--sizes 1000 10000 100000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numba  # noqa: E402

import dem.engine  # noqa: E402
from benchmarks.dem_common import sample_load, write_results  # noqa: E402
from dem.contact_laws import ContactParams  # noqa: E402
from dem.engine import Simulation  # noqa: E402
from dem.particles import Particles  # noqa: E402
from dem.walls import Walls  # noqa: E402


def dense_box(dim: int, n: int, seed: int = 0) -> Simulation:
    """A lattice of grains with 0.2 % size spread, just touching (no explosive start), in a
    box: the timed steps measure contact work, not a transient of list rebuilds."""
    rng = np.random.default_rng(seed)
    side = int(round(n ** (1.0 / dim)))
    a = 1.0  # lattice spacing (mm) = mean diameter
    g = np.arange(side) * a
    x = np.stack(np.meshgrid(*[g] * dim, indexing="ij"), -1).reshape(-1, dim)
    x += rng.uniform(-0.0002, 0.0002, x.shape)
    r = rng.uniform(0.4995, 0.5005, len(x))
    L = g[-1] + 0.5 * a
    pts, nrm = [], []
    for d in range(dim):
        e = np.zeros(dim)
        e[d] = 1.0
        pts += [np.full(dim, -0.5 * a), np.full(dim, L)]
        nrm += [e, -e]
    p = Particles.spheres(x, r, 2.65e-9, v=rng.uniform(-1.0, 1.0, x.shape))
    prm = ContactParams(E_n=1e4, E_t=1e2, D_n=1e-5, mu0=0.8, mu=0.6)
    return Simulation(p, Walls.planes(pts, nrm), prm, skin=0.05)


def measure(dim, n, threads, steps, repeats):
    numba.set_num_threads(threads)
    dem.engine.SERIAL_BELOW = 0  # time what was asked for
    us = []
    for rep in range(repeats):
        sim = dense_box(dim, n, seed=rep)
        sim.step(2)
        sample_load()
        t0 = time.perf_counter()
        sim.step(steps)
        us.append((time.perf_counter() - t0) * 1e6 / (sim.particles.n * steps))
        sample_load()
    return {"dim": dim, "N": sim.particles.n, "threads": threads, "steps": steps,
            "us_min": min(us), "us_median": float(np.median(us)), "us_all": us,
            "contacts_per_particle": sim.coordination(),
            "wall_contacts": int(np.count_nonzero(sim._whist.state)),
            "neighbour_builds": sim.neighbour_builds}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--particle-steps", type=float, default=2e7,
                    help="work per timed run (steps = this / N, at least 50)")
    args = ap.parse_args(argv)
    max_threads = numba.config.NUMBA_NUM_THREADS
    threads = sorted({1, max_threads})
    for dim in args.dims:  # compile both kernel builds outside the timing
        for th in threads:
            numba.set_num_threads(th)
            dem.engine.SERIAL_BELOW = 0
            dense_box(dim, 64).step(3)
    res, rows = [], []
    for dim in args.dims:
        for n in args.sizes:
            steps = max(50, int(args.particle_steps / n))
            base = None
            for th in threads:
                r = measure(dim, n, th, steps, args.repeats)
                res.append(r)
                base = base or r["us_min"]
                rows.append([dim, r["N"], th, f"{r['us_min']:.4f}", f"{r['us_median']:.4f}",
                             f"{base / r['us_min']:.2f}", f"{r['contacts_per_particle']:.2f}",
                             r["neighbour_builds"]])
    write_results("dem_scaling", {"results": res},
                  ["dim", "N", "threads", "µs/particle-step min", "median",
                   "speed-up vs 1 thread", "contacts/particle (pairs)", "list builds"], rows)


if __name__ == "__main__":
    main()
