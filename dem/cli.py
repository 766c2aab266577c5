"""`python -m dem run|info|plot|resume` (thin argparse layer over dem.biaxial, dem.scene_file,
dem.checkpoint and dem.plot; options: SCHEMA below, docs/dem.md). Exit status: 0 done,
2 invalid input (nothing written), 3 divergence or broken membrane (dem.h5 keeps the frames
computed so far)."""

from __future__ import annotations

import sys
from pathlib import Path

from common.config import ConfigError, cli_main
from common.schema import MISSING, Param, Parser, Schema
from dem.config import builtin_scenes

EXIT_DIVERGED = 3


PLOT_FIELDS = ("rotation", "dissipation", "displacement", "velocity", "group", "curves",
               "sizes")   # dem.plot.FIELDS and the two whole-run plots
P = Param
SCHEMA = Schema("dem-cli", [
    P("run.scene", MISSING, help="a built-in scene (" + ", ".join(builtin_scenes())
      + ") or a scene TOML (docs/dem.md)", metavar="SCENE"),
    P("run.out", None, help="output directory (default: results/dem/SCENE[-quick])",
      flag="--out", metavar="DIR"),
    P("run.quick", False, help="the scene's small [quick] size (minutes)", flag="--quick"),
    P("run.no_progress", False, help="no progress line", flag="--no-progress"),
    P("info.file", MISSING, help="dem.h5 to summarise", metavar="DEM_H5"),
    P("plot.file", MISSING, help="dem.h5 to plot", metavar="DEM_H5"),
    P("plot.frame", -1, help="frame number (negative: from the end)", integer=True,
      flag="--frame"),
    P("plot.field", "rotation", choices=PLOT_FIELDS, flag="--field",
      help="particle colour of a frame, or the stress-strain curves, or the grain sizes"),
    P("plot.out", None, help="PNG path (default: DEM_H5 stem + _FIELD.png beside it)",
      flag="--out", metavar="PNG"),
    P("resume.dir", MISSING, help="run directory holding checkpoint.npz", metavar="DIR"),
    P("resume.no_progress", False, help="no progress line", flag="--no-progress"),
], prog="python -m dem")


def _parser() -> Parser:
    return SCHEMA.parser(
        "Discrete-element biaxial tests (Bidier & Ehlers §2) and generic particle scenes "
        "-> dem.h5 (frames, contacts, history).",
        ["python -m dem run biaxial-2d-mono --quick",
         "python -m dem run my_scene.toml --out results/my_scene",
         "python -m dem info results/dem/biaxial-2d-mono-quick/dem.h5",
         "python -m dem plot results/dem/biaxial-2d-mono-quick/dem.h5 --field curves",
         "python -m dem resume results/dem/biaxial-2d-mono"],
        "0 done, 2 invalid input (nothing written), 3 divergence or broken membrane "
        "(dem.h5 keeps the frames computed so far)", "docs/dem.md",
        {"run": "run a built-in scene or a scene TOML",
         "info": "summarise a dem.h5",
         "plot": "PNG of a frame (particles coloured by a field) or curves",
         "resume": "continue an interrupted run from DIR/checkpoint.npz"})


def cmd_run(a) -> int:
    from dem.config import load_config

    cfg = load_config(a.scene, quick=a.quick)          # validated: nothing written before
    out = Path(a.out) if a.out else Path("results/dem") / (Path(a.scene).stem
                                                           + ("-quick" if a.quick else ""))
    show = False if a.no_progress else None
    if cfg["scene"] == "file":
        from dem.scene_file import read_particles, read_walls, run_scene

        # read the files once up front so a bad file exits 2 before any output exists
        read_particles(cfg["file"]["particles"], cfg["dim"], cfg["material"]["density"])
        read_walls(cfg["file"]["walls"], cfg["dim"], cfg["file"]["particles"])
        return _guard(lambda: run_scene(cfg, out, show))
    from dem.biaxial import estimate_steps, run_biaxial

    est = estimate_steps(cfg)                           # refuses infeasible runs up front
    print(f"dem: {cfg.get('title') or a.scene}: dt = {est['dt']:.3g} s, density "
          f"{est['density']:.3g} t/mm³, I = {est['inertia_number']:.2g}, "
          f"~{est['n_shear_steps']} shearing steps -> {out}", file=sys.stderr)
    return _guard(lambda: run_biaxial(cfg, out, show))


def _guard(fn) -> int:
    from dem.engine import DivergenceError
    from dem.membrane import MembraneError

    try:
        path = fn()
    except (DivergenceError, MembraneError) as err:
        print(f"error: run stopped: {err} (frames so far kept in dem.h5)", file=sys.stderr)
        return EXIT_DIVERGED
    print(f"dem: wrote {path}", file=sys.stderr)
    return 0


def cmd_info(a) -> int:
    import h5py
    import numpy as np

    path = Path(a.file)
    if not path.is_file():
        raise ConfigError("file", str(path), "an existing dem.h5")
    with h5py.File(path, "r") as f:
        at = dict(f.attrs)
        print(f"{path}: format {at.get('format_version')}, dim {at.get('dim')}, "
              f"status {at.get('status')}, code {at.get('code_version')}")
        n = f["particles/radius"].shape[0]
        r = f["particles/radius"][()]
        print(f"  particles: {n}, radius {r.min():.4g}..{r.max():.4g} mm, "
              f"membrane {int(np.sum(f['particles/group'][()] == 1))}")
        print(f"  thickness h = {at.get('thickness'):.4g} mm, dt = {at.get('dt', float('nan')):.4g}"
              f" s, density {at.get('density_scaled', float('nan')):.4g} t/mm³")
        names = sorted(f["frames"], key=int)
        print(f"  frames: {len(names)}")
        h = f["history"]
        if len(h["t"]) and np.isfinite(h["axial_strain"][()]).any():
            e, sa, sl = h["axial_strain"][()], h["axial_stress"][()], h["lateral_stress"][()]
            k = int(np.nanargmax(sa - sl))
            print(f"  final axial strain {100 * e[-1]:.2f} %, peak deviator {sa[k] - sl[k]:.4g} "
                  f"N/mm² at {100 * e[k]:.2f} %, max inertia number "
                  f"{np.nanmax(h['inertia_number'][()]):.2g}")
        if at.get("scene") == "biaxial" and len(names) > 2:
            from dem.plot import band_inclination

            b = band_inclination(path)
            print(f"  shear band (rotations, last frame): {b['current']:.1f}° from e1 "
                  f"(on the consolidated positions {b['reference']:.1f}°)")
        for key in ("consolidation", "membrane_events"):
            if key in at:
                print(f"  {key}: {at[key]}")
    return 0


def cmd_plot(a) -> int:
    from dem import plot

    path = Path(a.file)
    if not path.is_file():
        raise ConfigError("file", str(path), "an existing dem.h5")
    import h5py

    with h5py.File(path, "r") as f:
        n = len(f["frames"]) if "frames" in f else 0
    if not -n <= a.frame < n:
        raise ConfigError("--frame", a.frame, f"an integer in [{-n}, {n - 1}] ({n} frames)")
    out = Path(a.out) if a.out else path.with_name(f"{path.stem}_{a.field}.png")
    if a.field == "curves":
        plot.plot_curves(path, out)
    elif a.field == "sizes":
        plot.plot_size_distribution(path, out)
    else:
        plot.plot_frame(path, out, frame=a.frame, field=a.field)
    print(f"dem: wrote {out}", file=sys.stderr)
    return 0


def cmd_resume(a) -> int:
    from dem.checkpoint import resume_test

    d = Path(a.dir)
    if not (d / "checkpoint.npz").is_file():
        raise ConfigError("dir", str(d), "a run directory holding checkpoint.npz")
    if (d / "dem.h5").is_file() and not (d / "dem.h5.partial").is_file():
        import h5py

        with h5py.File(d / "dem.h5", "r") as f:
            status = str(f.attrs.get("status", "complete"))
        print(f"dem: {d} is finished ({status}); nothing to resume", file=sys.stderr)
        return 0 if status == "complete" else EXIT_DIVERGED
    test = resume_test(d, False if a.no_progress else None)
    return _guard(test.run)


@cli_main
def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    return {"run": cmd_run, "info": cmd_info, "plot": cmd_plot, "resume": cmd_resume}[a.cmd](a)
