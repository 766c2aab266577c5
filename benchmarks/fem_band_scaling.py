"""Band width against the internal length l (and the element size h) on the DEM-sized
specimen of the paper workflow, and the (l, h, trigger) that give one band from the weak
corner within the quick-run budget.

    .venv/bin/python benchmarks/fem_band_scaling.py --cases 1:1:4 0.5:0.5:4 0.25:0.25:2
    .venv/bin/python benchmarks/fem_band_scaling.py --tables-only

A case is l:h:trigger (mm). Each runs in-process through `micropolar_fem.run.run` (the quick
loading of the workflow: 20 steps to the DEM's 9.9 % axial strain) on the consolidated quick
DEM specimen with the material `workflows/calibrate.py` fitted to its curves
(`band.DEM_QUICK_SPECIMEN`, the `calibrate` stage's fem.toml of a quick paper run; l is the
only material change).
Width: `band.normal_band_width` at the quadrature points of the plastic strain gained since
the peak (`since_peak`) and of the accumulated plastic strain at the end (`total`, the
indicator of the comparison module); one band or an X: `band.band_from_h5` (half-maximum runs
per horizontal cut, rotation coherence). Appends to benchmarks/results/fem_band_scaling.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script

import dolfinx_solver  # noqa: F401,E402  (MPI library before petsc4py/dolfinx)
import numpy as np  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"

from micropolar_fem.band import dem_quick_config as case_config  # noqa: E402


def measured_run(cfg: dict, out: Path) -> dict:
    """One serial in-process run with the quadrature-point band measures (band.
    PlasticStrainRecorder, bin width h/4: one element resolved) and its cost."""
    from micropolar_fem.band import PlasticStrainRecorder
    from micropolar_fem.run import run

    rec = PlasticStrainRecorder()
    t0 = time.perf_counter()
    res = run(cfg, out, verbose=False, on_step=rec)
    wall = time.perf_counter() - t0
    its = res.curve["newton_iterations"][1:]
    k = int(np.argmax(rec.stress))
    g = cfg["geometry"]
    row = {"dofs": res.n_dofs, "wall_s": wall, "complete": res.completed,
           "steps": len(rec.stress) - 1, "newton_its_mean": float(np.mean(its)),
           "newton_its_max": int(np.max(its)), "peak_stress": rec.stress[k],
           "peak_strain": rec.strain[k], "end_stress": rec.stress[-1],
           "end_strain": rec.strain[-1]}
    row.update(rec.band(g["width"], g["height"], cfg["trigger"]["size"],
                        g["h"] / 4))
    return row


def run_case(l: float, h: float, trigger: float, tmp: Path, n_steps: int = 20) -> dict:
    from micropolar_fem.band import band_from_h5

    cfg = case_config(l, h, trigger, n_steps)
    out = tmp / f"l{l}_h{h}_t{trigger}"
    row = measured_run(cfg, out)
    row.update(l=l, h=h, trigger=trigger)
    g = band_from_h5(out / "fem.h5")
    row.update(bands_per_cut=g["bands_per_cut"], rotation_coherence=g["rotation_coherence"],
               grid_inclination_deg=g["inclination_deg"])
    try:  # the workflow's own detector, for reference (this script only; the module never)
        import h5py

        from common.band import detect_bands
        with h5py.File(out / "fem.h5") as f:
            shape = tuple(int(v) for v in f.attrs["grid_shape"])
            xs = f["points"][:, 0].reshape(shape)[0]
            ys = f["points"][:, 1].reshape(shape)[:, 0]
            last = sorted(f["steps"])[-1]
            ind = f["steps"][last]["eps_p_eq"][:].reshape(shape)
        pat = detect_bands(xs, ys, ind)
        row["detector"] = {"kind": pat.kind, "angle_deg": pat.dominant.angle_deg,
                           "fwhm": pat.dominant.width, "note": pat.note,
                           "angles": [b.angle_deg for b in pat.bands],
                           "fwhms": [b.width for b in pat.bands]}
    except Exception as err:  # noqa: BLE001 - a lost band is a result here
        row["detector"] = {"kind": "none", "error": f"{type(err).__name__}: {err}"}
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", nargs="*", default=[], help="l:h:trigger in mm")
    ap.add_argument("--n-steps", type=int, default=20)
    ap.add_argument("--tables-only", action="store_true")
    args = ap.parse_args(argv)
    path = OUT / "fem_band_scaling.json"
    res = json.loads(path.read_text()) if path.exists() else {
        "meta": {"machine": platform.node(), "note": "2 shared cores, serial runs: noisy"},
        "runs": []}
    if not args.tables_only:
        with tempfile.TemporaryDirectory() as d:
            for c in args.cases:
                l, h, trig = (float(v) for v in c.split(":"))
                row = run_case(l, h, trig, Path(d), args.n_steps)
                print(json.dumps(row), flush=True)
                res["runs"] = [r for r in res["runs"] if (r["l"], r["h"], r["trigger"]) !=
                               (l, h, trig)] + [row]
                OUT.mkdir(exist_ok=True)
                path.write_text(json.dumps(res, indent=1))
    write_tables(res)


def write_tables(res: dict) -> None:
    L = ["# Band width against the internal length (DEM-sized quick specimen)", "",
         res["meta"]["note"] + ".", "",
         "20.2 x 39.4 mm, p = 20 N/mm², the workflow's fitted material, 20 steps to 9.9 %. "
         "Widths: half-maximum width normal to the band at the quadrature points "
         "(`band.normal_band_width`), of the plastic strain gained since the peak and of "
         "over the last 1 % of axial strain and of the accumulated plastic strain at the end; "
         "detector: common.band on the fem.h5 grid (0.5 mm) of the accumulated plastic "
         "strain.", "",
         "| l mm | h mm | trigger mm | dofs | wall s | its/step (max) | peak N/mm² at % | "
         "end | FWHM since peak mm (/l) | active (last 1 %) | total | incl. deg | "
         "bands per cut | rot. coherence | detector |", "|" + "---|" * 15]
    for r in sorted(res["runs"], key=lambda r: (-r["l"], -r["h"], -r["trigger"])):
        sp, act, tot, det = r["since_peak"], r["active"], r["total"], r["detector"]
        dtxt = (f"{det['kind']} {det['angle_deg']:.0f}°, {det['fwhm']:.1f} mm"
                if det["kind"] != "none" else "none")
        L.append(f"| {r['l']:g} | {r['h']:g} | {r['trigger']:g} | {r['dofs']} | "
                 f"{r['wall_s']:.0f} | {r['newton_its_mean']:.1f} ({r['newton_its_max']}) | "
                 f"{r['peak_stress']:.1f} at {100 * r['peak_strain']:.2f} | "
                 f"{r['end_stress']:.1f}{'' if r['complete'] else ' (stopped)'} | "
                 f"{sp['width']:.2f} ({sp['width'] / r['l']:.1f}) | "
                 f"{act['width']:.2f} | {tot['width']:.2f} | "
                 f"{sp.get('inclination_deg', float('nan')):.0f} | {r['bands_per_cut']:g} | "
                 f"{r['rotation_coherence']:.2f} | {dtxt} |")
    (OUT / "fem_band_scaling.md").write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    main()
