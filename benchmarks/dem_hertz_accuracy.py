"""Speed against error for the Hertz impact check (the peer scene's, docs/performance.md): relative errors of the
contact duration t_c and the maximum overlap delta_max against the closed form, for a
range of time steps, with the wall time per impact and the steps per contact.

usage: python benchmarks/dem_hertz_accuracy.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "dem"))

from test_dem_contact import RHO, R, hertz_closed_form, impact  # noqa: E402

from benchmarks.dem_common import write_results  # noqa: E402


def main():
    m = RHO * 4 / 3 * np.pi * R**3
    impact(False, dt=4e-7)  # compile
    rows, res = [], []
    for wall in (False, True):
        dmax, tc = hertz_closed_form(m if wall else 0.5 * m, R if wall else 0.5 * R)
        for dt in (None, 8e-7, 4e-7, 2e-7, 1e-7, 5e-8, 2.5e-8):
            t0 = time.perf_counter()
            t_c, d_max, sim, ov = impact(wall, dt=dt)
            wall_s = time.perf_counter() - t0
            # the same impact in one compiled loop (no per-step Python): the cost a run pays
            _, _, again, _ = impact(wall, dt=dt, record=False, nsteps=sim.step_count)
            loop_s = again.loop_s
            r = {"case": "sphere-wall" if wall else "sphere-sphere", "dt": sim.dt,
                 "default_dt": dt is None, "steps_per_contact": tc / sim.dt,
                 "err_tc": t_c / tc - 1, "err_dmax": d_max / dmax - 1, "wall_s": wall_s, "loop_s": loop_s,
                 "steps": sim.step_count}
            res.append(r)
            rows.append([r["case"], f"{sim.dt:.3g}" + (" (default)" if dt is None else ""),
                         f"{r['steps_per_contact']:.1f}", f"{r['err_tc']:+.2e}",
                         f"{r['err_dmax']:+.2e}", f"{wall_s * 1e3:.1f}",
                         f"{loop_s * 1e6:.0f}"])
    for case in ("sphere-sphere", "sphere-wall"):
        e = [(r["dt"], abs(r["err_tc"])) for r in res if r["case"] == case
             and not r["default_dt"]]
        dts, errs = np.array(e).T
        order = np.polyfit(np.log(dts), np.log(errs), 1)[0]
        rows.append([case, "fitted order of the t_c error", f"{order:.2f}", "", "", "", ""])
        res.append({"case": case, "order_tc": order})
    write_results("dem_hertz_accuracy", {"results": res},
                  ["case", "dt (s)", "steps per contact", "t_c error", "δ_max error",
                   "ms per impact, step(1) loop", "µs per impact, one step(n)"], rows)


if __name__ == "__main__":
    main()
