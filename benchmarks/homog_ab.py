"""Interleaved A/B of two versions of the homogeniser in one process (as dem_ab.py does for
the DEM): both homogenisation/ folders are imported side by side (copied into WORK as the
packages homog_ref and homog_new) and homogenise the same frame in alternation, the order
swapped every repeat, so both see the same host. Reported per case: the median and
quartiles of new/ref (CPU time of one homogenise() call, REVs of every particle) and
whether the two results have the same bits (all fields; expected only where the physics is
the same, e.g. not for the tessellation volume after a change of the tessellation).

Frames: the jittered-lattice packings of homog_scaling.py (2-d and 3-d).

usage:
  python benchmarks/homog_ab.py REF [--new DIR] [--n 10000 3000] [--repeats 15]
      [--volume polygon tessellation] [--work DIR]
REF is a git revision (its homogenisation/ is extracted) or a directory holding
homogenisation/; --new defaults to this working tree.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.dem_ab import source_of, sync_package  # noqa: E402
from benchmarks.dem_common import sample_load, write_results  # noqa: E402
from benchmarks.homog_scaling import packing  # noqa: E402


def run(homogenise, frame, volume):
    x, r, pair, point, force = frame
    N, D = x.shape
    return homogenise(x, r, np.zeros((N, 1 if D == 2 else 3)), pair,
                      np.zeros(len(pair), np.uint8), force, point, u=np.zeros_like(x), d=1.0,
                      volume=volume)


def same_bits(a: dict, b: dict) -> bool:
    keys = [k for k in a if not k.startswith("_") and isinstance(a[k], np.ndarray)]
    return all(k in b and a[k].tobytes() == b[k].tobytes() for k in keys)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ref")
    ap.add_argument("--new", default=str(ROOT))
    ap.add_argument("--n", type=int, nargs=2, default=[10_000, 3_000],
                    help="particles of the 2-d and the 3-d frame")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--volume", nargs="+", default=["polygon", "tessellation"],
                    choices=["polygon", "tessellation"])
    ap.add_argument("--work", default=str(Path(tempfile.gettempdir()) / "homog-ab"))
    a = ap.parse_args(argv)
    work = Path(a.work)
    sync_package(source_of(a.ref, work, "homogenisation") / "homogenisation",
                 work / "homog_ref")
    sync_package(Path(a.new) / "homogenisation", work / "homog_new")
    sys.path.insert(0, str(work))
    ref = importlib.import_module("homog_ref").homogenise
    new = importlib.import_module("homog_new").homogenise
    args = dict(vars(a), new="this working tree" if Path(a.new).resolve() == ROOT else a.new,
                work="(temporary)")
    rows, payload = [], {"args": args, "cases": []}
    for dim, n in ((2, a.n[0]), (3, a.n[1])):
        frame = packing(n, dim)
        for volume in a.volume:
            out = {"ref": run(ref, frame, volume), "new": run(new, frame, volume)}  # compile
            ratios = []
            for k in range(a.repeats):
                t = {}
                for name, fn in (("ref", ref), ("new", new))[:: 1 if k % 2 == 0 else -1]:
                    t0 = time.process_time()
                    run(fn, frame, volume)
                    t[name] = time.process_time() - t0
                ratios.append(t["new"] / t["ref"])
                sample_load()
            q = np.percentile(ratios, [25, 50, 75])
            R = out["new"]["valid"].size
            rows.append([dim, len(frame[0]), volume, len(ratios), f"{min(ratios):.3f}",
                         f"{q[1]:.3f}", f"{q[0]:.3f}-{q[2]:.3f}",
                         "yes" if same_bits(out["ref"], out["new"]) else "no", R])
            payload["cases"].append(dict(dim=dim, n=len(frame[0]), volume=volume,
                                         ratios=ratios))
            print(rows[-1], flush=True)
    write_results("homog_ab", payload, ["dim", "N", "volume", "repeats", "new/ref min",
                                        "new/ref median", "quartiles", "same bits", "REVs"],
                  rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
