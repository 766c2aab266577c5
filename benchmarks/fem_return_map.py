"""Cost of the Ehlers return mapping per quadrature point (single thread).

Cases (default sand of micropolar_fem.ehlers unless noted), n points each:
  elastic        a small increment inside the yield surface
  plastic_step   a plastic increment of 2e-3 axial strain from a converged plastic state
                 (the typical global-Newton call in a loading step)
  plastic_large  a 5e-2 strain increment from the initial state (first guess of a big step)
  couple         plastic_step with c_m = 0.5 (couple stress in F and G)
Writes benchmarks/results/fem_return_map.json and .md: min and median of `repeat` timings
in µs per point (wall clock, and process CPU time, which a shared machine disturbs less),
and the local Newton iterations per point (mean, max).

    .venv/bin/python benchmarks/fem_return_map.py [--n 20000] [--repeat 7]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from micropolar_fem.ehlers import default_sand  # noqa: E402
from micropolar_fem.return_map import (  # noqa: E402
    HISTORY_SIZE,
    constitutive_update,
    initial_history,
)

OUT = Path(__file__).resolve().parent / "results"


def strains(n, seed, axial, lateral_ratio=0.5, noise=0.1):
    rng = np.random.default_rng(seed)
    e = np.zeros((n, 6))
    e[:, 1] = -axial * (1 + noise * rng.random(n))
    e[:, 0] = lateral_ratio * axial * (1 + noise * rng.random(n))
    e[:, 2] = 0.1 * axial * rng.normal(size=n)
    e[:, 3] = 0.05 * axial * rng.normal(size=n)
    e[:, 4:] = 0.05 * axial * rng.normal(size=(n, 2))
    return e


def run(pp, e, h0):
    n = len(e)
    s, C = np.empty((n, 6)), np.empty((n, 6, 6))
    h1, st = np.empty((n, HISTORY_SIZE)), np.empty(n, np.int32)
    t, c = time.perf_counter(), time.process_time()
    constitutive_update(e, h0, pp, s, C, h1, st)
    return (time.perf_counter() - t, time.process_time() - c), h1, st


def case(name, params, e, h0, repeat):
    pp = params.pack()
    run(pp, e[:10], h0[:10])  # compile / load the cache
    times = []
    for _ in range(repeat):
        dt, h1, st = run(pp, e, h0)
        times.append(dt)
    n = len(e)
    us = np.array(times)[:, 0] / n * 1e6
    cpu = np.array(times)[:, 1] / n * 1e6
    return dict(case=name, n=n, us_min=float(us.min()), us_median=float(np.median(us)),
                cpu_us_min=float(cpu.min()),
                iters_mean=float(h1[:, 17].mean()), iters_max=int(h1[:, 17].max()),
                frac_plastic=float(np.mean(st >= 1)), frac_apex=float(np.mean(st == 2)),
                frac_failed=float(np.mean(st < 0)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    n = a.n
    p = default_sand()
    rows = []
    rows.append(case("elastic", p, strains(n, 0, 2e-3, lateral_ratio=-0.2), initial_history(n),
                     a.repeat))
    # a converged plastic state, then one more increment from it
    for name, prm in (("plastic_step", p), ("couple", replace(p, c_m=0.5))):
        e0 = strains(n, 1, 0.04)
        _, h0, st0 = run(prm.pack(), e0, initial_history(n))
        assert np.mean(st0 >= 1) > 0.9, "setup state should be plastic"
        e1 = e0.copy()
        e1[:, 1] -= 2e-3
        e1[:, 0] += 1e-3
        rows.append(case(name, prm, e1, h0, a.repeat))
    rows.append(case("plastic_large", p, strains(n, 2, 0.05), initial_history(n), a.repeat))
    meta = dict(machine=platform.machine(), processor=platform.processor(),
                python=platform.python_version(), numba_threads=os.environ["NUMBA_NUM_THREADS"],
                note="shared 2-core machine: min and median of repeats")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "fem_return_map.json").write_text(json.dumps(dict(meta=meta, rows=rows), indent=2))
    lines = ["| case | points | µs/point min | µs/point median | CPU µs/point min | "
             "local its mean | max | plastic | apex | failed |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['n']} | {r['us_min']:.2f} | {r['us_median']:.2f} | "
                     f"{r['cpu_us_min']:.2f} | "
                     f"{r['iters_mean']:.2f} | {r['iters_max']} | {r['frac_plastic']:.2f} | "
                     f"{r['frac_apex']:.3f} | {r['frac_failed']:.3f} |")
    md = "\n".join(lines) + "\n"
    (OUT / "fem_return_map.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
