"""Where a step's time goes on the peer scene (docs/performance.md, 3-d dense and loose): CPU time per
particle-step of each kernel of the fused step, called K times inside one compiled loop
(no Python between the calls), next to the whole fused run and the per-call step(1) path.

Phases (one thread; the kernels are the engine's own, dem/engine.py):
  fused      sim.step(STEPS - 1): everything, list rebuilds included (builds counted)
  +orient    the same with the 3-d orientation quaternion tracked (orientation=True; the
             peers' nve/sphere tracks none, and no output of this engine reads it)
  contacts   contact_laws.particle_contact_forces: every row of the half list + walls
  gather     integrator.gather_kicks without kicks: sum of the second-particle shares
             (the incoming flags restored after each call, as the force pass sets them)
  +kick      gather and second half kick
  +drift     gather, second half kick, next first half kick, drift, travel
  rebuild    one neighbour-list build + history transfer, per particle (not per step)
  step(1)    sim.step(1) called from Python: the per-call path (hooks-free)
  region     an empty parallel region (numba's threading layer), µs per launch
CPU time (time.process_time) is used because the 2-core machine is shared: wall time
counts the other users' processes, CPU time mostly does not (cache and memory bandwidth
still do). The load average is recorded.

usage: python benchmarks/dem_phases.py [--sizes 1000 8000 64000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.dem_common import PEER_DATA, sample_load, write_results  # noqa: E402
from benchmarks.dem_peers import STEPS, make_sim  # noqa: E402
from dem.contact_laws import particle_contact_forces  # noqa: E402
from dem.integrator import Kicks, gather_kicks  # noqa: E402

DATA = PEER_DATA


@njit(cache=True)
def _loop_contacts(K, law, fp, a):
    for _ in range(K):
        particle_contact_forces(a.p, law, fp, a.nl, a.hist, a.walls, a.whist, a.out,
                                a.chunk_wf)


@njit(cache=True)
def _loop_gather(K, integrate, drift, a, kicks, dt):
    flags = a.nl.incoming.copy()  # as the force pass leaves them (the gather clears them)
    for _ in range(K):
        gather_kicks(integrate, drift, a.nl, a.hist, a.p, a.out, kicks, a.travel, dt)
        a.nl.incoming[:] = flags


@njit(cache=True, parallel=True)
def _empty_region(a):
    for c in prange(a.shape[0]):
        a[c] += 1.0


@njit(cache=True)
def _loop_region(K, a):
    for _ in range(K):
        _empty_region(a)


def cpu(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def phases(scene: str, N: int) -> dict:
    sim = make_sim(scene, N, DATA)
    sim.step(1)
    b0 = sim.neighbour_builds
    out = {"fused": cpu(lambda: sim.step(STEPS[scene] - 1)) * 1e6 / (N * (STEPS[scene] - 1)),
           "builds": sim.neighbour_builds - b0}
    so = make_sim(scene, N, DATA, orientation=True)
    so.step(1)
    out["+orient"] = cpu(lambda: so.step(STEPS[scene] - 1)) * 1e6 / (N * (STEPS[scene] - 1))
    out["rebuild"] = cpu(lambda: [sim._rebuild() for _ in range(3)]) * 1e6 / (3 * N)
    K = max(10, int(1e6 / N))
    a = sim._arrays(drift=True)  # as the fused step's
    law, fp = sim._law(), sim._pass(True)
    a.nl.incoming[:] = 0  # the incoming flags as the force pass sets them (a build sets them all)
    out["contacts"] = cpu(lambda: _loop_contacts(K, law, fp, a)) * 1e6 / (K * N)
    dt_probe = 1e-12  # kicks and drifts that leave the scene where it is
    p = a.p
    kicks = Kicks(np.repeat(0.5 * dt_probe / p.mass, p.v.shape[1]).reshape(p.v.shape),
                  np.repeat(0.5 * dt_probe / p.inertia, p.omega.shape[1]).reshape(p.omega.shape))
    for name, integ, drift in (("gather", False, False), ("+kick", True, False),
                               ("+drift", True, True)):
        out[name] = cpu(lambda i=integ, d=drift: _loop_gather(K, i, d, a, kicks, dt_probe)) \
            * 1e6 / (K * N)
    s1 = make_sim(scene, N, DATA)
    s1.step(1)
    k1 = max(20, int(2e5 / N))
    out["step(1)"] = cpu(lambda: [s1.step(1) for _ in range(k1)]) * 1e6 / (k1 * N)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 8000, 64000])
    ap.add_argument("--scenes", nargs="+", default=["dense", "loose"])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    numba.set_num_threads(1)
    phases("dense", 1000)  # compile every loop outside the timing
    a = np.zeros(4)
    _loop_region(1, a)
    runs: dict = {}
    region = []
    for _ in range(args.repeats):
        region.append(cpu(lambda: _loop_region(20000, a)) * 1e6 / 20000)
        for scene in args.scenes:
            for N in args.sizes:
                sample_load()
                runs.setdefault((scene, N), []).append(phases(scene, N))
                sample_load()
                print(scene, N, {k: round(v, 4) for k, v in runs[(scene, N)][-1].items()},
                      flush=True)
    keys = ["fused", "+orient", "contacts", "gather", "+kick", "+drift", "step(1)", "rebuild"]
    rows, results = [], []
    for (scene, N), rs in runs.items():
        med = {k: statistics.median(r[k] for r in rs) for k in keys + ["builds"]}
        mn = {k: min(r[k] for r in rs) for k in keys}
        results.append({"scene": scene, "N": N, "min": mn, "median": med, "all": rs})
        rows.append([scene, N] + [f"{mn[k]:.4f} / {med[k]:.4f}" for k in keys]
                    + [int(med["builds"])])
    write_results("dem_phases", {"results": results, "steps": STEPS,
                                 "empty_region_us": region,
                                 "note": "CPU time per particle-step, min / median"},
                  ["scene", "N"] + [f"{k} (µs)" for k in keys[:-1]]
                  + ["rebuild (µs per particle)", "builds"], rows)
    print(f"empty parallel region: {min(region):.2f} µs (min), threading layer "
          f"{numba.threading_layer()}")


if __name__ == "__main__":
    main()
