"""Biaxial runs: the quick and full run's wall and CPU time on 1 and 2 MPI ranks (with an
interleaved A/B against another version of the code), Newton iterations per step, and the
shear-band width against mesh size and wall time for l > 0 and l -> 0.

    .venv/bin/python benchmarks/fem_biaxial.py --speed-only [--ref REV] [--repeat 3] [--full]
    .venv/bin/python benchmarks/fem_biaxial.py [--sizes 2 1.333 1]      (band studies too)
Writes benchmarks/results/fem_biaxial.json and .md (a speed-only run replaces the speed
rows and keeps the stored band rows). Each speed run goes through the CLI as the workflow
starts it (`mpirun -n N python -m micropolar_fem run biaxial [--quick] --out DIR`, N = 1
too); CPU
time is that of all its processes (the host is shared: wall times vary 2-3x within
minutes, CPU times much less). With --ref, the tree of git revision REV (extracted into
--work) runs the same cases alternately with this one, so both see the same host.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).resolve().parent / "results"
MPIRUN = Path(sys.executable).parent / "mpirun"


def cli_run(args: list[str], out: Path, ranks: int = 1, tree: Path = ROOT) -> dict:
    """One CLI run from the source tree `tree` (python -m imports the package of the
    working directory), through the venv's mpirun also on one rank: every run starts alike
    (mpirun's processes run in a session of their own, which the host schedules apart from
    the caller's)."""
    cmd = [str(MPIRUN), "-n", str(ranks), sys.executable, "-m", "micropolar_fem", "run", *args,
           "--out", str(out), "--quiet"]
    env = dict(os.environ, NUMBA_NUM_THREADS="1", NUMBA_CACHE_DIR=str(tree / ".cache/numba"))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {r.stderr[-2000:]}")
    with h5py.File(out / "fem.h5") as f:
        lc = {k: f["load_curve"][k][:] for k in f["load_curve"]}
        dofs = int(f.attrs["n_dofs"])
        complete = bool(f.attrs["complete"])
    sig = lc["axial_stress"]
    k = int(np.argmax(sig))
    its = lc["newton_iterations"][1:]
    return {"wall_s": wall, "cpu_s": cpu, "rc": r.returncode, "complete": complete,
            "dofs": dofs, "axial_stress": sig.tolist(),
            "steps": len(sig) - 1, "peak_stress": float(sig[k]),
            "peak_strain": float(lc["axial_strain"][k]), "end_stress": float(sig[-1]),
            "end_strain": float(lc["axial_strain"][-1]),
            "post_peak_drop": float(1 - sig[-1] / sig[k]),
            "newton_its_mean": float(np.mean(its)), "newton_its_max": int(np.max(its)),
            "newton_its_total": int(np.sum(its))}


def ref_tree(rev: str, work: Path) -> Path:
    """The source tree of git revision `rev` under work/REV (kept: its Numba cache too)."""
    dest = work / rev
    if not (dest / "micropolar_fem").is_dir():
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True,
                             capture_output=True).stdout
        dest.mkdir(parents=True, exist_ok=True)
        with tarfile.open(fileobj=io.BytesIO(tar)) as t:
            t.extractall(dest, filter="data")
    return dest


CASES = {"quick": ["biaxial", "--quick"], "full": ["biaxial"]}


def speed_runs(args) -> dict:
    """{"speed": rows}: per case, version and rank count the wall and CPU times of
    args.repeat runs (the full case: one, and the ref version on one rank only), after a
    warm-up run per version and rank count (Numba and FFCx caches), alternating the
    versions within each repeat and swapping their order every repeat."""
    work = Path(args.work or tempfile.mkdtemp(prefix="fem-speed-"))
    trees = {"new": ROOT}
    if args.ref:
        trees["ref"] = ref_tree(args.ref, work)
    cases = ["quick"] + (["full"] if args.full else [])
    rows = []
    for case in cases:
        repeat = args.repeat if case == "quick" else 1
        for ranks in args.ranks:
            versions = [v for v in trees if case == "quick" or v == "new" or ranks == 1]
            runs = {v: [] for v in versions}
            for v in versions if case == "quick" else []:  # warm-up
                cli_run(CASES[case], work / f"warm-{v}", ranks, trees[v])
            for k in range(repeat):
                order = versions if k % 2 == 0 else versions[::-1]
                for v in order:
                    out = work / f"{case}-{v}-{ranks}-{k}"
                    runs[v].append(cli_run(CASES[case], out, ranks, trees[v]))
                    shutil.rmtree(out, ignore_errors=True)
                    print(case, v, ranks, runs[v][-1]["wall_s"], runs[v][-1]["cpu_s"],
                          flush=True)
            for v, rr in runs.items():
                r0 = rr[0]
                row = {k: r0[k] for k in ("dofs", "steps", "complete", "newton_its_total",
                                          "newton_its_mean", "newton_its_max", "peak_stress",
                                          "peak_strain", "end_stress", "post_peak_drop")}
                row.update(case=case, version=v, ranks=ranks,
                           revision=args.ref if v == "ref" else "working tree",
                           wall_s=[r["wall_s"] for r in rr], cpu_s=[r["cpu_s"] for r in rr],
                           same_curve=bool(np.allclose(r0["axial_stress"],
                                                       runs["new"][0]["axial_stress"],
                                                       rtol=1e-9, atol=0)))
                rows.append(row)
    if not args.work:
        shutil.rmtree(work, ignore_errors=True)
    return {"speed": rows}


def band_row(h: float, l: float, tmp: Path, eta: float | None = None,
             specimen: str = "biaxial") -> dict:
    """One band run in-process (benchmarks/fem_band_scaling.measured_run: widths normal to
    the band at the quadrature points) plus the fem.h5 grid measures along x. specimen
    "biaxial": the default 40.5 x 79.7 mm, 20 steps to 6 %; "dem-quick": the paper
    workflow's 20.2 x 39.4 mm specimen (fem_band_scaling.DEM_QUICK_SPECIMEN, trigger 4 mm)."""
    from fem_band_scaling import case_config, measured_run

    from micropolar_fem.band import band_from_h5
    from micropolar_fem.config import build_config

    if specimen == "dem-quick":
        cfg = case_config(l, h, 4.0)
    else:
        user = {"geometry": {"h": h}, "material": {"l": l},
                "output": {"grid_spacing": 0.5, "every": 2, "fields": False,
                           "checkpoint_every": 0},
                "loading": {"axial_strain": 0.06, "n_steps": 20}}
        if eta is not None:
            user["material"]["eta"] = eta
        cfg = build_config(user)
    out = tmp / f"band_{specimen}_{h}_{l}_{eta}"
    row = measured_run(cfg, out)
    row.update(h=h, l=l, eta=eta, specimen=specimen,
               **{f"grid_{k}": v for k, v in band_from_h5(out / "fem.h5").items()
                  if k in ("width", "active_width", "inclination_deg", "bands_per_cut",
                           "localisation", "rotation_localisation")})
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--speed-only", action="store_true",
                    help="only the run times (merged into the stored JSON)")
    ap.add_argument("--ref", default=None,
                    help="git revision timed alternately with this tree (before/after)")
    ap.add_argument("--work", default=None, help="folder for the --ref tree (default: temp)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--full", action="store_true", help="also the full-size run")
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--note", default="2 shared cores, other jobs running: noisy")
    ap.add_argument("--sizes", type=float, nargs="+", default=[2.0, 1.5, 1.0])
    ap.add_argument("--lengths", type=float, nargs="+", default=[1.0, 0.05])
    ap.add_argument("--etas", type=float, nargs="*", default=[0.0, 0.05],
                    help="viscosities compared with the default on h = 2 (rate dependence)")
    ap.add_argument("--tables-only", action="store_true",
                    help="rewrite the markdown from the stored JSON (no runs)")
    ap.add_argument("--band-study", choices=("biaxial", "dem-quick"), default=None,
                    help="only the band width against h (lengths x sizes) on this specimen, "
                         "merged into the stored JSON")
    args = ap.parse_args(argv)
    if args.tables_only:
        write_tables(json.loads((OUT / "fem_biaxial.json").read_text()))
        return
    if args.band_study:
        res = json.loads((OUT / "fem_biaxial.json").read_text())
        with tempfile.TemporaryDirectory() as d:
            for l in args.lengths:
                for h in args.sizes:
                    row = band_row(h, l, Path(d), specimen=args.band_study)
                    print(json.dumps(row), flush=True)
                    res["band_qp"] = [r for r in res.get("band_qp", []) if (
                        r["specimen"], r["l"], r["h"]) != (args.band_study, l, h)] + [row]
                    (OUT / "fem_biaxial.json").write_text(json.dumps(res, indent=1))
        write_tables(res)
        return
    if args.speed_only:
        res = json.loads((OUT / "fem_biaxial.json").read_text())
        res.pop("quick", None)  # the former speed table
        res.update(speed_runs(args))
        res["meta"]["speed_note"] = args.note
        (OUT / "fem_biaxial.json").write_text(json.dumps(res, indent=1))
        write_tables(res)
        return
    res = {"meta": {"machine": platform.node(), "note": args.note, "speed_note": args.note},
           "band": [], "band_qp": [], "eta": []}
    res.update(speed_runs(args))
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for l in args.lengths:
            for h in args.sizes:
                res["band_qp"].append(band_row(h, l, tmp))
                print(res["band_qp"][-1], flush=True)
        for l in args.lengths:
            for eta in args.etas:
                res["eta"].append(band_row(2.0, l, tmp, eta))
                print(res["eta"][-1], flush=True)
    OUT.mkdir(exist_ok=True)
    (OUT / "fem_biaxial.json").write_text(json.dumps(res, indent=1))
    write_tables(res)


def _w(r, key):
    """A band width only where the run got past the peak (else the increment is empty);
    key "width" / "active_width": the fem.h5 grid measure (grid_* in the in-process rows)."""
    v = r.get(key, r.get("grid_" + key))
    v = v["width"] if isinstance(v, dict) else v
    return f"{v:.2f}" if r["complete"] and v is not None else "–"


def write_tables(res: dict) -> None:
    L = ["# Biaxial runs", "", res["meta"]["note"] + ".", ""]
    if res.get("speed"):
        L += ["## Run time (`mpirun -n N python -m micropolar_fem run biaxial [--quick]`)", "",
              res["meta"].get("speed_note", "") + ". Min and median over the repeats; CPU "
              "time of all processes of the run (MPI ranks poll while they wait: on 2 ranks "
              "it is about 2 x wall); µs per Newton iteration per dof = CPU time / "
              "(iterations x dofs), everything included (start-up, set-up, outputs, "
              "checkpoints).", "",
              "| case | version | ranks | dofs | steps | Newton its (mean/step) | wall s min "
              "| median | CPU s min | median | CPU µs / it / dof | same curve |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in res["speed"]:
            w, c = np.array(r["wall_s"]), np.array(r["cpu_s"])
            per = 1e6 * c.min() / (r["newton_its_total"] * r["dofs"])
            L.append(f"| {r['case']} | {r['revision']} | {r['ranks']} | {r['dofs']} | "
                     f"{r['steps']} | {r['newton_its_total']} ({r['newton_its_mean']:.1f}) | "
                     f"{w.min():.1f} | {np.median(w):.1f} | {c.min():.1f} | "
                     f"{np.median(c):.1f} | {per:.1f} | {r['same_curve']} |")
        ref = {(r["case"], r["ranks"]): r for r in res["speed"] if r["version"] == "ref"}
        if ref:
            L += ["", "| case | ranks | new / ref CPU (median) | new / ref wall (median) |",
                  "|---|---|---|---|"]
            for r in res["speed"]:
                q = ref.get((r["case"], r["ranks"]))
                if r["version"] == "new" and q:
                    L.append(f"| {r['case']} | {r['ranks']} | "
                             f"{np.median(r['cpu_s']) / np.median(q['cpu_s']):.3f} | "
                             f"{np.median(r['wall_s']) / np.median(q['wall_s']):.3f} |")
    if res["band"]:
        L += ["", "## Band width against mesh size: fem.h5 grid measure", "",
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
    if res.get("band_qp"):
        L += ["", "## Band width against mesh size: normal width at the quadrature points", "",
              "Half-maximum width normal to the band of the plastic strain at the quadrature "
              "points (`band.normal_band_width`, profile bins h/4, median of 4 segments along "
              "the band), gained since the peak and over the last 1 % of axial strain "
              "(active); at the end of the run (biaxial: 6 %, dem-quick: 9.9 %). The slope "
              "is d ln(width) / d ln(h) over the rows of one (specimen, l). l = 0.125-1 mm on the "
              "DEM-sized specimen: benchmarks/results/fem_band_scaling.md. The median of four "
              "segments is not robust for a band a third of the specimen wide (biaxial, l = 1 "
              "mm: two segments merge with the side; the other two agree within 4.5 %, and "
              "the grid measure above within 1.4 %).", "",
              "| specimen | l mm | h mm | dofs | wall s | complete | width since peak mm | "
              "/ h | active width mm | / h | incl. deg | Newton its/step mean (max) | "
              "peak N/mm² |", "|" + "---|" * 13]
        rows = sorted(res["band_qp"], key=lambda r: (r["specimen"], -r["l"], -r["h"]))
        for r in rows:
            sp, ac = r["since_peak"]["width"], r["active"]["width"]
            L.append(f"| {r['specimen']} | {r['l']:g} | {r['h']:g} | {r['dofs']} | "
                     f"{r['wall_s']:.0f} | {r['complete']} | {sp:.2f} | {sp / r['h']:.2f} | "
                     f"{ac:.2f} | {ac / r['h']:.2f} | "
                     f"{r['since_peak']['inclination_deg']:.0f} | "
                     f"{r['newton_its_mean']:.1f} ({r['newton_its_max']}) | "
                     f"{r['peak_stress']:.2f} |")
        L += ["", "| specimen | l mm | h range mm | slope since peak | slope active | "
              "spread since peak | spread active |", "|---|---|---|---|---|---|---|"]
        for key in sorted({(r["specimen"], r["l"]) for r in rows}):
            grp = [r for r in rows if (r["specimen"], r["l"]) == key and r["complete"]]
            if len(grp) < 2:
                continue
            h = np.array([r["h"] for r in grp])
            cells = []
            for name in ("since_peak", "active"):
                w = np.array([r[name]["width"] for r in grp])
                cells.append(f"{np.polyfit(np.log(h), np.log(w), 1)[0]:.2f}")
            for name in ("since_peak", "active"):
                w = np.array([r[name]["width"] for r in grp])
                cells.append(f"{100 * (w.max() - w.min()) / w.mean():.1f} %")
            L.append(f"| {key[0]} | {key[1]:g} | {h.min():g}-{h.max():g} | "
                     + " | ".join(cells) + " |")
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
