"""Speed against error: hole stress concentration (Mindlin / Kaloni-Ariman) vs dofs and time.

For each (a/l, N) case and hole-edge element size h (graded quarter mesh, P2/P1), the
relative SCF error, dofs, solve time (assembly + MUMPS, one Newton step) and total wall time
(mesh generation included). Serial; repeated `--repeat` times, min and median reported.
Writes benchmarks/results/fem_hole_scf.json and .md.

    .venv/bin/python benchmarks/fem_hole_scf.py [--repeat 3] [--sizes ...] [--orders 1 2]
Mesh order 2: gmsh's curved 6-node triangles on the hole. Rows of another (case, h, order)
already in the JSON are kept, so a run of a few sizes or one order adds to the table.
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
    ap.add_argument("--orders", type=int, nargs="+", default=[1])
    ap.add_argument("--note", default="2 shared cores, other jobs running: noisy")
    args = ap.parse_args(argv)
    path = OUT / "fem_hole_scf.json"
    old = json.loads(path.read_text())["rows"] if path.is_file() else []
    rows = []
    for a_l, N in CASES:
        for h in args.sizes:
            for order in args.orders:
                rows.append(_row(a_l, N, h, order, args.repeat))
                print(rows[-1], flush=True)

    def key(r):
        return (r["a_over_l"], r["N"], r["h_hole"], r.get("order", 1))

    new_keys = {key(r) for r in rows}
    rows = sorted([r for r in old if key(r) not in new_keys] + rows,
                  key=lambda r: (CASES.index((r["a_over_l"], r["N"])), r.get("order", 1),
                                 -r["h_hole"]))
    meta = {"machine": platform.node(), "note": args.note, "repeat": args.repeat}
    OUT.mkdir(exist_ok=True)
    path.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    lines = ["# Hole SCF: error against dofs and time (serial)", "",
             f"{meta['note']}; min / median of the repeats (the last run: {args.repeat}).", "",
             "| a/l | N | mesh order | h/a | dofs | SCF | exact | error % | solve s min | median "
             "| wall s min | median |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['a_over_l']:g} | {r['N']:g} | {r.get('order', 1)} | "
                     f"{r['h_hole']:g} | {r['dofs']} | "
                     f"{r['scf']:.5f} | {r['exact']:.5f} | {100 * r['rel_error']:+.3f} | "
                     f"{r['solve_s_min']:.2f} | {r['solve_s_median']:.2f} | "
                     f"{r['wall_s_min']:.2f} | {r['wall_s_median']:.2f} |")
    (OUT / "fem_hole_scf.md").write_text("\n".join(lines) + "\n")


def _row(a_l: float, N: float, h: float, order: int, repeat: int) -> dict:
    runs = [hole_problem(l=1.0 / a_l, N=N, h_hole=h, order=order) for _ in range(repeat)]
    r = runs[0]
    solve, wall = [x["solve_s"] for x in runs], [x["wall_s"] for x in runs]
    return {"a_over_l": a_l, "N": N, "h_hole": h, "order": order, "dofs": r["dofs"],
            "scf": r["scf"], "exact": r["exact"], "rel_error": r["rel_error"],
            "solve_s_min": min(solve), "solve_s_median": float(np.median(solve)),
            "wall_s_min": min(wall), "wall_s_median": float(np.median(wall))}


if __name__ == "__main__":
    main()
