"""Homogenisation cost: REVs per second for 1e3, 1e4, 1e5-particle frames (2-d, 3-d), cost
against REV size, linearity in the number of REVs. Writes benchmarks/results/homog_scaling
.json and .md.

Packings: jittered hexagonal (2-d) / FCC (3-d) lattices with polydisperse radii
(uniform in [0.8, 1] x 0.5 mm) and contacts between near neighbours: the member counts of
a dense packing at a fraction of the set-up cost of a random one. One core
(NUMBA_NUM_THREADS=1); Numba compilation is excluded (a warm-up call first).

    .venv/bin/python benchmarks/homog_scaling.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from homogenisation import homogenise  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"


def packing(n, dim, seed=0):
    rng = np.random.default_rng(seed)
    if dim == 2:
        k = int(round(np.sqrt(n)))
        i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
        x = np.stack([(i + 0.5 * (j % 2)), j * np.sqrt(3) / 2], -1).reshape(-1, 2)
    else:
        k = int(round((n / 4) ** (1 / 3)))
        base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
        g = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 1, 3)
        x = ((g + base[None]) * np.sqrt(2)).reshape(-1, 3)
    x = x + rng.normal(scale=0.03, size=x.shape)
    r = 0.5 * rng.uniform(0.8, 1.0, len(x))
    pairs = cKDTree(x).query_pairs(1.08, output_type="ndarray")
    a, b = pairs[:, 0], pairs[:, 1]
    e = x[b] - x[a]
    point = x[a] + 0.5 * e
    force = -e * rng.uniform(0.5, 1.5, (len(a), 1)) + 0.2 * rng.normal(size=e.shape)
    return x, r, pairs, point, force


def timed(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), statistics.median(ts)


def run_case(x, r, pair, point, force, d, centres=None, volume="polygon", repeats=3):
    N, D = x.shape
    phi = np.zeros((N, 1 if D == 2 else 3))
    kind = np.zeros(len(pair), np.uint8)

    def go():
        return homogenise(x, r, phi, pair, kind, force, point, u=np.zeros_like(x), d=d,
                          centres=centres, volume=volume)

    out = go()
    tmin, tmed = timed(go, repeats)
    R = out["valid"].size
    return dict(N=N, dim=D, d=d, volume=volume, revs=R, members=float(out["n_particles"].mean()),
                valid=float(out["valid"].mean()), t_min=tmin, t_median=tmed,
                revs_per_s=R / tmin, us_per_rev=1e6 * tmin / R)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="1e3 and 1e4 only")
    args = ap.parse_args()
    sizes = (1_000, 10_000) if args.quick else (1_000, 10_000, 100_000)
    rows = []
    # REVs per second, every particle a centre (3-d 1e5: a 5000-centre subset)
    for dim in (2, 3):
        for n in sizes:
            x, r, pair, point, force = packing(n, dim)
            centres = None
            if dim == 3 and n >= 100_000:
                centres = np.random.default_rng(1).choice(len(x), 5000, replace=False)
            rows.append(dict(run_case(x, r, pair, point, force, 1.0, centres,
                                      repeats=3 if n < 100_000 or dim == 2 else 1),
                             study="frame"))
            print(rows[-1], flush=True)
            if dim == 2 and n == sizes[-1]:
                rows.append(dict(run_case(x, r, pair, point, force, 1.0, volume="tessellation",
                                          repeats=2), study="frame"))
                print(rows[-1], flush=True)
                for k in (100, 10):  # linearity in the number of REVs on the same frame
                    c = np.arange(0, len(x), k)
                    rows.append(dict(run_case(x, r, pair, point, force, 1.0, c), study="linear"))
                    print(rows[-1], flush=True)
    # cost against REV size
    for dim, n, ds in ((2, 10_000, (1.0, 2.0, 3.0, 4.0)), (3, 1_000, (1.0, 1.5, 2.0, 2.5))):
        x, r, pair, point, force = packing(n, dim)
        for d in ds:
            rows.append(dict(run_case(x, r, pair, point, force, d, repeats=2), study="rev_size"))
            print(rows[-1], flush=True)
    note = (f"{platform.node()}, {os.cpu_count()} cores shared with other jobs; "
            "one thread; min and median of repeats")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "homog_scaling.json").write_text(json.dumps(dict(rows=rows, machine=note),
                                                           indent=1))
    head = ["study", "dim", "N", "d [mean diam.]", "volume", "REVs", "members/REV",
            "t min [s]", "t median [s]", "REVs/s", "µs/REV"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for w in rows:
        lines.append("| " + " | ".join(str(v) for v in (
            w["study"], w["dim"], w["N"], w["d"], w["volume"], w["revs"],
            f"{w['members']:.1f}", f"{w['t_min']:.3f}", f"{w['t_median']:.3f}",
            f"{w['revs_per_s']:.3g}", f"{w['us_per_rev']:.1f}")) + " |")
    md = "# homog_scaling\n\n" + note + "\n\n" + "\n".join(lines) + "\n"
    (RESULTS / "homog_scaling.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
