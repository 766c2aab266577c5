"""First-use cost of the Numba kernels per family: each probe runs in a fresh process against
one initially empty NUMBA_CACHE_DIR, twice (cold: compiles and caches; warm: loads the
cache); compile = cold - warm. The probes run in the order a paper workflow meets them, so a
kernel shared by two families counts for the first. CPU seconds (user + system of the probe
process) are reported beside the wall time: on a shared machine they are what compiling
costs, where the wall time also holds the waits for the other jobs.

    .venv/bin/python benchmarks/numba_compile.py [--repeat 1]

Writes benchmarks/results/numba_compile.json and .md.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.dem_common import sample_load, write_results  # noqa: E402

TINY = ("dem_helpers.small_biaxial_cfg(loading={'final_strain': 0.001}%s)")
PROBES = {
    # family: (what it compiles, the code a probe process runs)
    "dem biaxial 2-d": ("engine sweep with hooks, contact laws, neighbours, 2-d membrane",
                        "from dem.biaxial import run_biaxial; run_biaxial(" + TINY % "" +
                        ", OUT / 'b2', progress=False)"),
    "dem biaxial 3-d": ("3-d membrane", "from dem.biaxial import run_biaxial; run_biaxial("
                        + TINY % ", dim=3, packing={'kind': 'fcc', 'nx': 4, 'ny': 6, 'nz': 2}"
                        + ", OUT / 'b3', progress=False)"),
    "dem inflation": ("engine sweep without hooks (inflation, file scenes)",
                      "from dem.biaxial import build_packing; import numpy as np; "
                      "from dem.config import from_dict; build_packing(from_dict({'packing': "
                      "{'kind': 'inflation', 'n_particles': 30, 'max_cycles': 3}, "
                      "'specimen': {'width': 6.0, 'height': 6.0}}), np.random.default_rng(0))"),
    "homogenisation": ("REV sums, hulls, polygon and tessellation volumes",
                       "from homogenisation import run; "
                       "run(OUT / 'b2' / 'dem.h5', OUT / 'h.h5', frames='last', progress=False); "
                       "run(OUT / 'b2' / 'dem.h5', OUT / 'ht.h5', frames='last', "
                       "volume='tessellation', progress=False)"),
    "fem return map": ("Ehlers return mapping",
                       "import numpy as np; from micropolar_fem.ehlers import default_sand; "
                       "from micropolar_fem.return_map import HISTORY_SIZE, "
                       "constitutive_update, initial_history; n = 8; e = np.full((n, 6), "
                       "1e-3); pp = default_sand().pack(); h0 = initial_history(n); "
                       "constitutive_update(e, h0, pp, np.empty((n, 6)), np.empty((n, 6, 6)), "
                       "np.empty((n, HISTORY_SIZE)), np.empty(n, np.int32))"),
}


def probe(code: str, cache: Path, out: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one probe process."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), NUMBA_NUM_THREADS="1",
               PYTHONPATH=str(ROOT) + os.pathsep + str(ROOT / "tests" / "dem"))
    script = f"from pathlib import Path; import dem_helpers; OUT = Path({str(out)!r}); {code}"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, check=True,
                   stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=1, help="cold/warm pairs (fresh caches)")
    a = ap.parse_args()
    res: dict[str, dict] = {k: {"cold": [], "warm": []} for k in PROBES}
    for _ in range(a.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            cache, out = Path(tmp) / "cache", Path(tmp) / "out"
            out.mkdir()
            for name, (_, code) in PROBES.items():
                sample_load()
                res[name]["cold"].append(probe(code, cache, out))
                res[name]["warm"].append(probe(code, cache, out))
                sample_load()
    rows = []
    for name, r in res.items():
        cold_cpu = [c for _, c in r["cold"]]
        warm_cpu = [c for _, c in r["warm"]]
        comp = [c - w for c, w in zip(cold_cpu, warm_cpu, strict=True)]
        r["compile_cpu_s"] = {"min": min(comp), "median": statistics.median(comp)}
        rows.append([name, PROBES[name][0], f"{min(comp):.1f}", f"{statistics.median(comp):.1f}",
                     f"{min(w for _, w in r['warm']):.1f}",
                     f"{min(w for w, _ in r['cold']):.0f}", f"{min(w for w, _ in r['warm']):.0f}"])
    total = sum(r["compile_cpu_s"]["min"] for r in res.values())
    rows.append(["total", "", f"{total:.1f}", "", "", "", ""])
    write_results("numba_compile", {"probes": {k: v[0] for k, v in PROBES.items()},
                                    "results": res, "repeat": a.repeat,
                                    "command": "python benchmarks/numba_compile.py"},
                  ["family", "kernels", "compile CPU s (min)", "compile CPU s (median)",
                   "warm probe CPU s", "cold wall s", "warm wall s"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
