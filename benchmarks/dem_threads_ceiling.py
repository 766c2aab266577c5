"""What two threads can give on this machine: the peer scene (docs/performance.md, 3-d, N = 64 000) run
(a) once on one thread, (b) as two independent one-thread copies at the same time, (c) once
on two threads. (b) is the throughput ceiling of the two cores for this code (shared caches,
memory bandwidth, the host's other guests); (c)'s speed-up is what the engine's threads
reach; (c) / (b) says how much of the ceiling the threaded kernels use.

  speed-up (b) = 2 * t(a) / mean t(b)       (two copies' work in the time of one)
  speed-up (c) = t(a) / t(c)

Wall time of the stepping loop, µs per particle-step; repeats interleaved, min and median.

usage: python benchmarks/dem_threads_ceiling.py [--repeats 3] [--scenes dense loose] [--N 64000]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.dem_common import PEER_DATA, sample_load, write_results  # noqa: E402

DATA = PEER_DATA
CHILD = """
import json, sys
sys.path.insert(0, {root!r})
from pathlib import Path
from benchmarks.dem_peers import run_project_once
r = run_project_once({scene!r}, {N}, Path({data!r}), {threads}, "paper")
print(json.dumps({{"us": r["us"]}}))
"""


def launch(scene: str, N: int, threads: int) -> subprocess.Popen:
    code = CHILD.format(root=str(Path(__file__).resolve().parents[1]), threads=threads,
                        scene=scene, N=N, data=str(DATA))
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                            env=dict(os.environ, NUMBA_NUM_THREADS="2"))


def result(p: subprocess.Popen) -> float:
    out, _ = p.communicate()
    if p.returncode != 0:
        raise RuntimeError(f"benchmark child failed with status {p.returncode}")
    return json.loads(out.strip().splitlines()[-1])["us"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenes", nargs="+", default=["dense", "loose"])
    ap.add_argument("--N", type=int, default=64000)
    args = ap.parse_args(argv)
    result(launch("dense", 1000, 1))  # compile (cache) outside the timing
    runs: dict = {}
    for _ in range(args.repeats):
        for scene in args.scenes:
            sample_load()
            one = result(launch(scene, args.N, 1))
            pair = [launch(scene, args.N, 1) for _ in range(2)]
            two_copies = [result(p) for p in pair]
            threaded = result(launch(scene, args.N, 2))
            sample_load()
            r = runs.setdefault(scene, {"one": [], "copies": [], "threads2": []})
            r["one"].append(one)
            r["copies"].append(statistics.mean(two_copies))
            r["threads2"].append(threaded)
            print(scene, f"1 thread {one:.4f}, two copies {two_copies}, 2 threads "
                  f"{threaded:.4f} µs", flush=True)
    rows, out = [], []
    for scene, r in runs.items():
        ceil = [2 * a / b for a, b in zip(r["one"], r["copies"], strict=True)]
        sp = [a / c for a, c in zip(r["one"], r["threads2"], strict=True)]
        out.append({"scene": scene, "N": args.N, **r, "ceiling_speedup": ceil,
                    "threads_speedup": sp})
        rows.append([scene, args.N, f"{min(r['one']):.4f} / {statistics.median(r['one']):.4f}",
                     f"{min(r['copies']):.4f} / {statistics.median(r['copies']):.4f}",
                     f"{min(r['threads2']):.4f} / {statistics.median(r['threads2']):.4f}",
                     f"{max(ceil):.2f} / {statistics.median(ceil):.2f}",
                     f"{max(sp):.2f} / {statistics.median(sp):.2f}",
                     f"{statistics.median(sp) / statistics.median(ceil):.2f}"])
    write_results("dem_threads_ceiling", {"results": out, "note": __doc__},
                  ["scene", "N", "1 thread (µs) min / med", "each of 2 copies (µs)",
                   "2 threads (µs)", "ceiling: 2 copies speed-up max / med",
                   "2 threads speed-up max / med", "threads / ceiling (med)"], rows)


if __name__ == "__main__":
    main()
