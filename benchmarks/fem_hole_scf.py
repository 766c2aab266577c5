"""Speed against error: hole stress concentration (Mindlin / Kaloni-Ariman) vs dofs and time.

For each (a/l, N) case and hole-edge element size h (graded quarter mesh, P2/P1), the
relative SCF error, dofs, solve time (assembly + MUMPS, one Newton step) and total wall time
(mesh generation included). Serial; repeated `--repeat` times, min and median reported.
Writes benchmarks/results/fem_hole_scf.json and .md.

    .venv/bin/python benchmarks/fem_hole_scf.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
import dolfinx_solver  # noqa: E402,F401
import numpy as np  # noqa: E402

from micropolar_fem.verification import hole_problem  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"
CASES = [(1.0, 0.0), (1.0, 0.9), (3.0, 0.5)]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sizes", type=float, nargs="+", default=[0.4, 0.2, 0.1, 0.05, 0.025])
    args = ap.parse_args(argv)
    rows = []
    for a_l, N in CASES:
        for h in args.sizes:
            runs = [hole_problem(l=1.0 / a_l, N=N, h_hole=h) for _ in range(args.repeat)]
            r = runs[0]
            rows.append({"a_over_l": a_l, "N": N, "h_hole": h, "dofs": r["dofs"],
                         "scf": r["scf"], "exact": r["exact"], "rel_error": r["rel_error"],
                         "solve_s_min": min(x["solve_s"] for x in runs),
                         "solve_s_median": float(np.median([x["solve_s"] for x in runs])),
                         "wall_s_min": min(x["wall_s"] for x in runs),
                         "wall_s_median": float(np.median([x["wall_s"] for x in runs]))})
            print(rows[-1], flush=True)
    meta = {"machine": platform.node(), "note": "2 shared cores (other jobs running): noisy",
            "repeat": args.repeat}
    OUT.mkdir(exist_ok=True)
    (OUT / "fem_hole_scf.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    lines = ["# Hole SCF: error against dofs and time (serial)", "",
             f"{meta['note']}; min / median of {args.repeat} runs.", "",
             "| a/l | N | h/a | dofs | SCF | exact | error % | solve s min | median "
             "| wall s min | median |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['a_over_l']:g} | {r['N']:g} | {r['h_hole']:g} | {r['dofs']} | "
                     f"{r['scf']:.5f} | {r['exact']:.5f} | {100 * r['rel_error']:+.3f} | "
                     f"{r['solve_s_min']:.2f} | {r['solve_s_median']:.2f} | "
                     f"{r['wall_s_min']:.2f} | {r['wall_s_median']:.2f} |")
    (OUT / "fem_hole_scf.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
