"""Biaxial runs: the quick run's wall time (serial and 2 ranks), Newton iterations per step,
and the shear-band width against mesh size and wall time for l > 0 and l -> 0.

    .venv/bin/python benchmarks/fem_biaxial.py [--quick-only] [--sizes 2 1.333 1]
Writes benchmarks/results/fem_biaxial.json and .md. Each run goes through the CLI
(`python -m micropolar_fem run ...`) as a user would start it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).resolve().parent / "results"
MPIRUN = Path(sys.executable).parent / "mpirun"


def cli_run(args: list[str], out: Path, ranks: int = 1) -> dict:
    cmd = [sys.executable, "-m", "micropolar_fem", "run", *args, "--out", str(out), "--quiet"]
    if ranks > 1:
        cmd = [str(MPIRUN), "-n", str(ranks)] + cmd
    t = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                       env=dict(os.environ, NUMBA_NUM_THREADS="1"))
    wall = time.perf_counter() - t
    with h5py.File(out / "fem.h5") as f:
        lc = {k: f["load_curve"][k][:] for k in f["load_curve"]}
        dofs = int(f.attrs["n_dofs"])
        complete = bool(f.attrs["complete"])
    sig = lc["axial_stress"]
    k = int(np.argmax(sig))
    its = lc["newton_iterations"][1:]
    return {"wall_s": wall, "rc": r.returncode, "complete": complete, "dofs": dofs,
            "steps": len(sig) - 1, "peak_stress": float(sig[k]),
            "peak_strain": float(lc["axial_strain"][k]), "end_stress": float(sig[-1]),
            "end_strain": float(lc["axial_strain"][-1]),
            "post_peak_drop": float(1 - sig[-1] / sig[k]),
            "newton_its_mean": float(np.mean(its)), "newton_its_max": int(np.max(its)),
            "newton_its_total": int(np.sum(its))}


def band_row(h: float, l: float, tmp: Path, eta: float | None = None) -> dict:
    from micropolar_fem.band import band_from_h5

    cfg = tmp / f"band_{h}_{l}_{eta}.toml"
    visc = "" if eta is None else f"eta = {eta}\n"
    cfg.write_text(f"[geometry]\nh = {h}\n[material]\nl = {l}\n{visc}[output]\n"
                   "grid_spacing = 0.5\nevery = 2\nfields = false\n[loading]\n"
                   "axial_strain = 0.06\nn_steps = 20\n")
    out = tmp / f"band_{h}_{l}_{eta}"
    row = cli_run([str(cfg)], out)
    row.update(h=h, l=l, eta=eta, **{k: v for k, v in band_from_h5(out / "fem.h5").items()
                            if k in ("width", "active_width", "inclination_deg",
                                     "bands_per_cut", "localisation",
                                     "rotation_localisation")})
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick-only", action="store_true")
    ap.add_argument("--sizes", type=float, nargs="+", default=[2.0, 1.5, 1.0])
    ap.add_argument("--lengths", type=float, nargs="+", default=[1.0, 0.05])
    ap.add_argument("--etas", type=float, nargs="*", default=[0.0, 0.05],
                    help="viscosities compared with the default on h = 2 (rate dependence)")
    ap.add_argument("--tables-only", action="store_true",
                    help="rewrite the markdown from the stored JSON (no runs)")
    args = ap.parse_args(argv)
    if args.tables_only:
        write_tables(json.loads((OUT / "fem_biaxial.json").read_text()))
        return
    res = {"meta": {"machine": platform.node(),
                    "note": "2 shared cores (five engineers, load average 5-9 during these runs): noisy"}, "quick": [], "band": [], "eta": []}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for ranks in (1, 2):
            row = cli_run(["biaxial", "--quick"], tmp / f"q{ranks}", ranks)
            row["ranks"] = ranks
            res["quick"].append(row)
            print(row, flush=True)
        if not args.quick_only:
            for l in args.lengths:
                for h in args.sizes:
                    res["band"].append(band_row(h, l, tmp))
                    print(res["band"][-1], flush=True)
            for l in args.lengths:
                for eta in args.etas:
                    res["eta"].append(band_row(2.0, l, tmp, eta))
                    print(res["eta"][-1], flush=True)
    OUT.mkdir(exist_ok=True)
    (OUT / "fem_biaxial.json").write_text(json.dumps(res, indent=1))
    write_tables(res)


def _w(r, key):
    """A band width only where the run got past the peak (else the increment is empty)."""
    return f"{r[key]:.2f}" if r["complete"] else "–"


def write_tables(res: dict) -> None:
    L = ["# Biaxial runs", "", res["meta"]["note"] + ".", "",
         "## Quick run (`python -m micropolar_fem run biaxial --quick`)", "",
         "| ranks | dofs | steps | wall s | Newton its/step mean | max | peak N/mm² at strain "
         "| end stress (drop) |", "|---|---|---|---|---|---|---|---|"]
    for r in res["quick"]:
        L.append(f"| {r['ranks']} | {r['dofs']} | {r['steps']} | {r['wall_s']:.1f} | "
                 f"{r['newton_its_mean']:.1f} | {r['newton_its_max']} | {r['peak_stress']:.2f}"
                 f" at {r['peak_strain']:.4f} | {r['end_stress']:.2f} "
                 f"({100 * r['post_peak_drop']:.1f} %) |")
    if res["band"]:
        L += ["", "## Band width against mesh size", "",
              "Half-maximum width along x of the plastic strain gained after the peak (since "
              "peak) and over the last 1 % of axial strain (active), median over the cuts "
              "0.55-0.85 H, at 6 % axial strain; inclination to the horizontal from the "
              "profile maxima (`micropolar_fem.band`). Normal width = width x sin(incl.).", "",
              "| l mm | h mm | dofs | wall s | complete | width since peak mm | active width mm"
              " | active / h | incl. deg | bands per cut | localisation (0.2 = uniform) | "
              "Newton its/step mean (max) | peak N/mm² | drop at 6 % |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in res["band"]:
            L.append(f"| {r['l']:g} | {r['h']:g} | {r['dofs']} | {r['wall_s']:.0f} | "
                     f"{r['complete']} | {_w(r, 'width')} | {_w(r, 'active_width')} | "
                     f"{r['active_width'] / r['h']:.2f} | {r['inclination_deg']:.0f} | "
                     f"{r['bands_per_cut']:g} | {r['localisation']:.2f} | "
                     f"{r['newton_its_mean']:.1f} ({r['newton_its_max']}) | "
                     f"{r['peak_stress']:.2f} | {100 * r['post_peak_drop']:.1f} % |")
    if res["eta"]:
        L += ["", "## Viscosity (h = 2 mm; default eta = 0.02 N/mm² in the table above)", "",
              "| l mm | eta N/mm² | complete | wall s | peak N/mm² at strain | end stress | "
              "width since peak mm | active width mm | Newton its/step mean (max) |",
              "|---|---|---|---|---|---|---|---|---|"]
        for r in res["eta"]:
            L.append(f"| {r['l']:g} | {r['eta']:g} | {r['complete']} | {r['wall_s']:.0f} | "
                     f"{r['peak_stress']:.2f} at {r['peak_strain']:.4f} | "
                     f"{r['end_stress']:.2f} at {r['end_strain']:.4f} | {_w(r, 'width')} | "
                     f"{_w(r, 'active_width')} | {r['newton_its_mean']:.1f} "
                     f"({r['newton_its_max']}) |")
    (OUT / "fem_biaxial.md").write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    main()
