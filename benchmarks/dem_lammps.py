"""Cost of the two DEM engines per particle-step: the Numba engine (dem.engine) and the
LAMMPS engine (dem.lammps_engine), on the standard peer scene and in strong / weak scaling.

Scene: the standard DEM peer scene (dense pre-compressed simple-cubic crystal and loose
jittered lattice with random velocities, R = 1 mm, six walls, gravity), generated here from
its definition (n^3 lattice, numpy default_rng(20240601): jitter then velocities), with
the paper's law at matched constants (E_n = E* = 38461.5 N/mm², E_t = 2000 N/mm,
mu0 = mu = 0.5, D_n = LIGGGHTS' gamma_n at the dense overlap, dt = 1e-7 s, skin 0.1 mm),
the same law on both engines. Only the stepping is timed (after a warm-up run).

Columns: the engine, its parallelism (Numba threads or MPI ranks), us per particle-step
(min / median of the repeats). "lammps" is the engine as `python -m dem run` drives it
(a fix external callback every step: rotations phi, wall motion, hooks); "lammps, no
callback" is LAMMPS' own stepping of the same law, the floor of this engine.

usage:
  python benchmarks/dem_lammps.py [--repeats 3] [--sizes 1000 8000] [--scaling 125000 1000000]
The MPI cases run this file under the venv's mpirun (--worker).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.dem_common import sample_load, write_results  # noqa: E402

E_STAR = 70e9 / (2 * (1 - 0.3**2)) * 1e-6   # N/mm²
E_T = 2.0e3                                  # N/mm
MU, DT, RHO, R = 0.5, 1.0e-7, 2.65e-9, 1.0
SCENES = {  # lattice spacing, jitter, velocity amplitude, wall distance (mm, mm/s)
    "dense": (1.998, 0.5e-3, 50.0, R - 2e-3 * 2 ** (-1 / 3)),
    "loose": (2.05, 10e-3, 500.0, 2.05 / 2),
}
STEPS = {"dense": 200, "loose": 300}
MPIRUN = Path(sys.executable).parent / "mpirun"


def gamma_n(delta=2e-3, e=0.5):
    m = RHO * 4 / 3 * math.pi * R**3
    beta = math.log(e) / math.sqrt(math.log(e) ** 2 + math.pi**2)
    return 2 * math.sqrt(5 / 6) * abs(beta) * math.sqrt(2 * E_STAR * math.sqrt(0.5 * R * delta)
                                                        * 0.5 * m)


def peer_scene(kind: str, N: int):
    """(x, v, L) of the peer scene with N = n^3 grains (ids with x fastest)."""
    n = round(N ** (1 / 3))
    a, jit, vamp, wd = SCENES[kind]
    rng = np.random.default_rng(20240601)
    k, j, i = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
    x = wd + a * np.column_stack([i.ravel(), j.ravel(), k.ravel()]).astype(float)
    x += rng.uniform(-jit, jit, x.shape)
    v = rng.uniform(-vamp, vamp, x.shape)
    return x, v, 2 * wd + (n - 1) * a


def params():
    from dem.contact_laws import ContactParams

    return ContactParams(E_n=E_STAR, E_t=E_T, D_n=gamma_n(), mu0=MU, mu=MU)


def box_walls(L):
    from dem.walls import Walls

    pts, nrm = [], []
    for d in range(3):
        e = np.eye(3)[d]
        pts += [np.zeros(3), np.full(3, L)]
        nrm += [e, -e]
    return Walls.planes(np.array(pts), np.array(nrm))


def numba_case(kind, N, threads, steps, repeats):
    import numba

    from dem.engine import Simulation
    from dem.particles import Particles

    numba.set_num_threads(threads)
    x, v, L = peer_scene(kind, N)
    out = []
    for _ in range(repeats):
        sim = Simulation(Particles.spheres(x, R, RHO, v=v), box_walls(L), params(), dt=DT,
                         gravity=np.array([0, 0, -9810.0]), skin=0.1)
        sim.step(5)
        sample_load()
        t0 = time.perf_counter()
        sim.step(steps)
        out.append((time.perf_counter() - t0) * 1e6 / (N * steps))
    return out


def lammps_case(kind, N, steps, repeats, callback=True):
    """On every rank of the calling MPI job: us per particle-step (rank 0's clock)."""
    from mpi4py import MPI

    from dem.lammps_engine import LammpsSim

    comm = MPI.COMM_WORLD
    x, v, L = peer_scene(kind, N)
    m = np.full(N, RHO * 4 / 3 * math.pi * R**3)
    out = []
    for _ in range(repeats):
        sim = LammpsSim(x, np.full(N, R), m, box_walls(L), params(), dt=DT, v=v,
                        gravity=np.array([0, 0, -9810.0]), skin=0.1, comm=comm)
        if not callback:
            sim.lmp.command("unfix X")
        sim.step(5)
        comm.Barrier()
        sample_load()
        t0 = time.perf_counter()
        sim.step(steps)
        comm.Barrier()
        out.append((time.perf_counter() - t0) * 1e6 / (N * steps))
        sim.close()
    return out


def mpi_lammps(kind, N, ranks, steps, repeats, callback=True):
    if ranks == 1:
        return lammps_case(kind, N, steps, repeats, callback)
    cmd = [str(MPIRUN), "-n", str(ranks), sys.executable, __file__, "--worker", kind, str(N),
           str(steps), str(repeats), str(int(callback))]
    r = subprocess.run(cmd, capture_output=True, text=True, check=True,
                       env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
                            "PATH": str(MPIRUN.parent) + ":/usr/bin:/bin"})
    return json.loads(r.stdout.strip().splitlines()[-1])


def stats(ts):
    return round(min(ts), 4), round(float(np.median(ts)), 4)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000])
    ap.add_argument("--scaling", type=int, nargs="+", default=[125000, 1000000],
                    help="strong-scaling sizes (1 and 2 ranks/threads); weak: N/2 per rank")
    ap.add_argument("--worker", nargs=5, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        kind, N, steps, rep, cb = a.worker
        ts = lammps_case(kind, int(N), int(steps), int(rep), bool(int(cb)))
        from mpi4py import MPI

        if MPI.COMM_WORLD.rank == 0:
            print(json.dumps(ts))
        return
    results, rows = [], []

    def add(case, kind, N, engine, par, ts, steps):
        mn, md = stats(ts)
        results.append({"case": case, "scene": kind, "N": N, "engine": engine,
                        "parallel": par, "steps": steps, "us_per_particle_step": ts,
                        "min": mn, "median": md})
        rows.append([case, kind, N, engine, par, steps, mn, md])
        print(rows[-1], flush=True)

    for kind in ("dense", "loose"):
        for N in a.sizes:
            s = STEPS[kind]
            for t in (1, 2):
                add("peer", kind, N, "numba", f"{t} thread", numba_case(kind, N, t, s,
                                                                         a.repeats), s)
            for rk in (1, 2):
                add("peer", kind, N, "lammps", f"{rk} rank", mpi_lammps(kind, N, rk, s,
                                                                        a.repeats), s)
            add("peer", kind, N, "lammps, no callback", "1 rank",
                mpi_lammps(kind, N, 1, s, a.repeats, callback=False), s)
    steps = 20
    for N in a.scaling:   # strong: the same N on 1 and 2; weak: N/2 per rank or thread
        rep = 1 if N > 200000 else a.repeats
        for t in (1, 2):
            add("strong", "dense", N, "numba", f"{t} thread",
                numba_case("dense", N, t, steps, rep), steps)
        for rk in (1, 2):
            add("strong", "dense", N, "lammps", f"{rk} rank",
                mpi_lammps("dense", N, rk, steps, rep), steps)
        half = round((N / 2) ** (1 / 3)) ** 3
        add("weak", "dense", half, "numba", "1 thread",
            numba_case("dense", half, 1, steps, rep), steps)
        add("weak", "dense", half, "lammps", "1 rank",
            mpi_lammps("dense", half, 1, steps, rep), steps)
    write_results("dem_lammps", {"results": results, "law": "paper law, matched constants",
                                 "dt": DT},
                  ["case", "scene", "N", "engine", "parallel", "steps", "us/p-step min",
                   "median"], rows)


if __name__ == "__main__":
    main()
