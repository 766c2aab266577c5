"""Seconds per global Newton iteration against dofs, serial and 2 MPI ranks.

Biaxial specimen (DEM geometry), mesh sizes giving ~1e3 to ~3e5 dofs. For each size: one
elastic step and one plastic step (hardening branch, most points plastic) from the
converged previous state; reports iterations and the time per iteration split into the
material update (strain interpolation + Numba kernel), assembly and the MUMPS solve.

    .venv/bin/python benchmarks/fem_newton_cost.py [--sizes 8 4 2 1 0.5 0.3] [--ranks 1 2]
        [--repeat 3]
(each rank count reruns this file under the venv's mpirun with --worker, one rank too, so
that all rows start alike; every size is measured --repeat times on a fresh set-up: min and
median of the time per iteration).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
OUT = Path(__file__).resolve().parent / "results"


def measure(h: float) -> dict:
    import numpy as np
    from mpi4py import MPI

    from micropolar_fem.config import build_config
    from micropolar_fem.problems import biaxial_setup

    comm = MPI.COMM_WORLD
    cfg = build_config({"geometry": {"h": h}, "trigger": {"size": 0.0}})
    t0 = time.perf_counter()
    st = biaxial_setup(cfg, comm)
    t_setup = time.perf_counter() - t0
    s = st.solver
    timers = {"material": 0.0, "assembly": 0.0, "solve": 0.0}
    orig_update, orig_res = s.update_material, s._assemble_residual

    def timed(name, fn):
        def wrapped(*a, **k):
            t = time.perf_counter()
            out = fn(*a, **k)
            timers[name] += time.perf_counter() - t
            return out
        return wrapped

    s.update_material = timed("material", orig_update)
    s._assemble_residual = timed("assembly", orig_res)
    class TimedKSP:  # petsc4py objects do not allow patching their methods
        def __init__(self, ksp):
            self._ksp = ksp
            self.solve = timed("solve", ksp.solve)

        def __getattr__(self, name):
            return getattr(self._ksp, name)

    s.ksp = TimedKSP(s.ksp)
    end = cfg["loading"]["axial_strain"]
    rows = {}
    st.set_load(0.0)
    s.newton()
    s.commit()
    for name, eps in (("elastic", 0.01), ("pre", 0.018), ("plastic", 0.022)):
        for k in timers:
            timers[k] = 0.0
        st.set_load(eps / end)
        comm.Barrier()
        t = time.perf_counter()
        r = s.newton()
        dt = time.perf_counter() - t
        s.commit()
        its = max(r.iterations, 1)
        rows[name] = {"iterations": r.iterations, "s_per_iteration": dt / its,
                      **{f"{k}_s_per_iteration": v / its for k, v in timers.items()},
                      "plastic_fraction": comm.allreduce(float(np.sum(s.status > 0)))
                      / comm.allreduce(len(s.status))}
    return {"h": h, "dofs": s.W.dofmap.index_map.size_global, "ranks": comm.size,
            "setup_s": t_setup, "elastic": rows["elastic"], "plastic": rows["plastic"]}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=float, nargs="+", default=[8, 4, 2, 1, 0.5, 0.3])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--worker", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--note", default="2 shared cores, other jobs running: noisy")
    args = ap.parse_args(argv)
    import dolfinx_solver  # noqa: F401

    if args.worker:
        import numpy as np
        from mpi4py import MPI

        res = []
        for h in args.sizes:
            runs = [measure(h) for _ in range(args.repeat)]
            row = runs[0]
            for k in ("elastic", "plastic"):
                t = [r[k]["s_per_iteration"] for r in runs]
                row[k]["s_per_iteration"] = min(t)
                row[k]["s_per_iteration_median"] = float(np.median(t))
                for part in ("material", "assembly", "solve"):
                    row[k][f"{part}_s_per_iteration"] = min(
                        r[k][f"{part}_s_per_iteration"] for r in runs)
            res.append(row)
        if MPI.COMM_WORLD.rank == 0:
            print("RESULT " + json.dumps(res), flush=True)
        return
    rows = []
    for n in args.ranks:
        cmd = [str(Path(sys.executable).parent / "mpirun"), "-n", str(n), sys.executable,
               __file__, "--worker", "--repeat", str(args.repeat), "--sizes",
               *map(str, args.sizes)]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True,
                             env=dict(os.environ, NUMBA_NUM_THREADS="1"))
        line = [x for x in out.stdout.splitlines() if x.startswith("RESULT ")][-1]
        rows += json.loads(line[7:])
        print(rows[-1], flush=True)
    meta = {"machine": platform.node(), "note": args.note, "repeat": args.repeat}
    OUT.mkdir(exist_ok=True)
    (OUT / "fem_newton_cost.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    lines = ["# Global Newton: cost per iteration against dofs", "", meta["note"] + "; wall "
             f"time, min (and median) of {args.repeat} set-ups, the parts at their min.", "",
             "| ranks | h mm | dofs | step | its | s/it (median) | µs/it/dof | material s/it | "
             "assembly s/it | solve s/it | plastic pts |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for k in ("elastic", "plastic"):
            x = r[k]
            lines.append(f"| {r['ranks']} | {r['h']:g} | {r['dofs']} | {k} | {x['iterations']} "
                         f"| {x['s_per_iteration']:.3f} ({x['s_per_iteration_median']:.3f}) | "
                         f"{1e6 * x['s_per_iteration'] / r['dofs']:.2f} | "
                         f"{x['material_s_per_iteration']:.3f} | "
                         f"{x['assembly_s_per_iteration']:.3f} | {x['solve_s_per_iteration']:.3f}"
                         f" | {x['plastic_fraction']:.2f} |")
    (OUT / "fem_newton_cost.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
