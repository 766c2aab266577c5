"""`python -m dem run|info|plot|resume` (thin argparse layer over dem.biaxial, dem.scene_file,
dem.checkpoint and dem.plot; options: SCHEMA below, docs/dem.md). Exit status: 0 done,
2 invalid input (nothing written) or an output folder in use by another run, 3 divergence or
broken membrane (dem.h5 keeps the frames computed so far), 4 stopped by SIGTERM/SIGINT after
a checkpoint (resumable)."""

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
    P("run.engine", None, choices=("numba", "lammps"), flag="--engine",
      help="DEM engine (default: the scene's `engine`, numba); lammps also under "
      "`mpirun -n N` (docs/dem-lammps.md)"),
    P("run.resume", False, help="continue the checkpoint in --out if there is one (refused if "
      "it belongs to another config)", flag="--resume"),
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
        "0 done, 2 invalid input (nothing written) or an output folder in use by another "
        "run, 3 divergence or broken membrane (dem.h5 keeps the frames computed so far), 4 "
        "stopped by SIGTERM/SIGINT after a checkpoint (resumable)", "docs/dem.md",
        {"run": "run a built-in scene or a scene TOML",
         "info": "summarise a dem.h5",
         "plot": "PNG of a frame (particles coloured by a field) or curves",
         "resume": "continue an interrupted run from DIR/checkpoint.npz"})


def cmd_run(a) -> int:
    from common.outdir import check_writable
    from dem.checkpoint import CHECKPOINT, load_checkpoint, run_hash
    from dem.config import load_config

    cfg = load_config(a.scene, quick=a.quick)          # validated: nothing written before
    if a.engine is not None and a.engine != cfg["engine"]:
        from dem.config import validate

        cfg["engine"] = a.engine
        validate(cfg)                                    # the engine's own refusals
    out = Path(a.out) if a.out else Path("results/dem") / (Path(a.scene).stem
                                                           + ("-quick" if a.quick else ""))
    check_writable(out, "--out")
    show = False if a.no_progress else None
    want = run_hash(cfg)
    resume = a.resume and (out / CHECKPOINT).is_file()
    if resume:
        load_checkpoint(out, expect_hash=want)         # refused before any work
    if cfg["engine"] == "lammps":
        return _run_lammps(cfg, a, out, show, resume, want)
    if cfg["scene"] == "file":
        from dem.scene_file import SceneRun, run_scene

        # the files are read and checked (overlaps, dt) before any output exists
        scene = SceneRun(cfg, out, show).prepare()
        start = lambda: run_scene(cfg, out, show, run=scene)  # noqa: E731
    else:
        from dem.biaxial import estimate_steps, run_biaxial

        est = estimate_steps(cfg)                       # refuses infeasible runs up front
        print(f"dem: {cfg.get('title') or a.scene}: dt = {est['dt']:.3g} s, density "
              f"{est['density']:.3g} t/mm³, I = {est['inertia_number']:.2g}, "
              f"~{est['n_shear_steps']} shearing steps -> {out}", file=sys.stderr)
        start = lambda: run_biaxial(cfg, out, show)  # noqa: E731
    return _launch(start, out, show, resume, want)


def resume_run(out_dir: str | Path, progress: bool | None = None,
               expect_hash: str | None = None) -> Path:
    """Continue the run of DIR/checkpoint.npz (a biaxial test or a file scene, on either
    engine) to the end, with DIR locked (a LAMMPS run: by rank 0 for all ranks); refused
    (ConfigError) if the checkpoint's inputs changed or, with expect_hash, if it belongs to
    another config (dem.checkpoint)."""
    from dem.checkpoint import load_checkpoint, run_folder

    with run_folder(out_dir, fresh=False, comm=_lammps_comm(out_dir)):
        meta, groups = load_checkpoint(out_dir, expect_hash)
        if meta.get("engine") == "lammps":
            from dem.lammps_run import resume_lammps

            run = resume_lammps(meta, groups, out_dir, progress)
        elif meta.get("scene") == "file":
            from dem.scene_file import SceneRun

            run = SceneRun.from_checkpoint(meta, groups, out_dir, progress)
        else:
            from dem.biaxial import BiaxialTest

            run = BiaxialTest.from_checkpoint(meta, groups, out_dir, progress)
        return run.run()


def _lammps_comm(out_dir):
    """MPI.COMM_WORLD when DIR's checkpoint is a LAMMPS run's, else None."""
    from dem.checkpoint import checkpoint_meta

    if (checkpoint_meta(out_dir) or {}).get("engine") != "lammps":
        return None
    from mpi4py import MPI

    return MPI.COMM_WORLD


def _run_lammps(cfg, a, out, show, resume: bool, want: str) -> int:
    """cmd_run on the LAMMPS engine: every MPI rank runs this; rank 0 reports."""
    from mpi4py import MPI

    from dem.lammps_run import run_lammps

    rank = MPI.COMM_WORLD.rank
    if cfg["scene"] == "file":
        from dem.scene_file import scene_inputs

        scene_inputs(cfg)           # the files read and checked before any output exists
    elif rank == 0:
        from dem.biaxial import estimate_steps

        est = estimate_steps(cfg)
        print(f"dem: {cfg.get('title') or a.scene} on LAMMPS ({MPI.COMM_WORLD.size} "
              f"ranks): dt = {est['dt']:.3g} s, ~{est['n_shear_steps']} shearing steps "
              f"-> {out}", file=sys.stderr)
    return _launch(lambda: run_lammps(cfg, out, show), out, show, resume, want,
                   quiet=rank != 0)


def _launch(fresh, out, show, resume: bool, want: str, quiet: bool = False) -> int:
    """fresh() or, when resuming, the checkpoint in OUT continued; SIGTERM/SIGINT pause."""
    from dem.checkpoint import stop_on_signals

    start = (lambda: resume_run(out, show, expect_hash=want)) if resume else fresh
    with stop_on_signals():
        return _guard(start, quiet=quiet)


def _guard(fn, quiet: bool = False) -> int:
    """fn()'s exit status; quiet: a LAMMPS rank other than 0 (rank 0 reports)."""
    from dem.checkpoint import EXIT_PAUSED, Paused
    from dem.engine import DivergenceError
    from dem.membrane import MembraneError

    try:
        path = fn()
    except (DivergenceError, MembraneError) as err:
        if not quiet:
            print(f"error: run stopped: {err} (frames so far kept in dem.h5)", file=sys.stderr)
        return EXIT_DIVERGED
    except Paused as err:
        if not quiet:
            print(f"dem: {err}", file=sys.stderr)
        return EXIT_PAUSED
    if not quiet:
        print(f"dem: wrote {path}", file=sys.stderr)
    return 0


def cmd_info(a) -> int:
    import numpy as np

    from common.h5meta import input_h5

    path = Path(a.file)
    with input_h5(path, "file", "dem.h5") as f:
        at = dict(f.attrs)
        r = f["particles/radius"][()]
        lines = [f"{path}: format {at.get('format_version')}, dim {at.get('dim')}, "
                 f"status {at.get('status')}, code {at.get('code_version')}",
                 f"  particles: {r.size}, radius {r.min():.4g}..{r.max():.4g} mm, "
                 f"membrane {int(np.sum(f['particles/group'][()] == 1))}",
                 f"  thickness h = {at.get('thickness', float('nan')):.4g} mm, dt = "
                 f"{at.get('dt', float('nan')):.4g} s, density "
                 f"{at.get('density_scaled', float('nan')):.4g} t/mm³"]
        names = sorted(f["frames"], key=int)
        lines.append(f"  frames: {len(names)}")
        h = f["history"]
        if len(h["t"]) and np.isfinite(h["axial_strain"][()]).any():
            e, sa, sl = h["axial_strain"][()], h["axial_stress"][()], h["lateral_stress"][()]
            k = int(np.nanargmax(sa - sl))
            lines.append(f"  final axial strain {100 * e[-1]:.2f} %, peak deviator "
                         f"{sa[k] - sl[k]:.4g} N/mm² at {100 * e[k]:.2f} %, max inertia "
                         f"number {np.nanmax(h['inertia_number'][()]):.2g}")
        if at.get("scene") == "biaxial" and len(names) > 2:
            from dem.plot import band_inclination

            b = band_inclination(path)
            if b["current"] is None:
                lines.append("  shear band (rotations, last frame): none detected")
            else:
                ref = "none" if b["reference"] is None else f"{b['reference']:.1f}°"
                lines.append(f"  shear band (rotations, last frame): {b['current']:.1f}° from "
                             f"e1, FWHM {b['width']:.3g} mm, {b['pattern']} (on the "
                             f"consolidated positions {ref})")
        lines += [f"  {key}: {at[key]}" for key in ("consolidation", "membrane_events")
                  if key in at]
    print("\n".join(lines))     # only once the whole file has read
    return 0


def cmd_plot(a) -> int:
    from common.h5meta import input_h5
    from common.outdir import check_writable
    from dem import plot

    path = Path(a.file)
    out = Path(a.out) if a.out else path.with_name(f"{path.stem}_{a.field}.png")
    check_writable(out, "--out", is_file=True)
    with input_h5(path, "file", "dem.h5") as f:
        n = len(f["frames"])
        f["particles/radius"].shape     # noqa: B018 - a dem.h5 has particles
    if not -n <= a.frame < n:
        raise ConfigError("--frame", a.frame, f"an integer in [{-n}, {n - 1}] ({n} frames)")
    with input_h5(path, "file", "dem.h5"):  # a file that fails while plotting: exit 2
        if a.field == "curves":
            plot.plot_curves(path, out)
        elif a.field == "sizes":
            plot.plot_size_distribution(path, out)
        else:
            plot.plot_frame(path, out, frame=a.frame, field=a.field)
    print(f"dem: wrote {out}", file=sys.stderr)
    return 0


def cmd_resume(a) -> int:
    from common.h5meta import input_h5
    from common.outdir import check_writable
    from dem.checkpoint import CHECKPOINT, stop_on_signals

    d = Path(a.dir)
    if not d.is_dir():
        raise ConfigError("dir", str(d), "a run directory")
    if not (d / CHECKPOINT).is_file():
        if not (d / "dem.h5").is_file():
            raise ConfigError("dir", str(d), f"a run directory holding {CHECKPOINT}")
        with input_h5(d / "dem.h5", "dir", "dem.h5") as f:
            status = str(f.attrs.get("status", "complete"))
        print(f"dem: {d} is finished ({status}); nothing to resume", file=sys.stderr)
        return 0 if status == "complete" else EXIT_DIVERGED
    check_writable(d, "dir")
    comm = _lammps_comm(d)                             # a LAMMPS run: rank 0 reports
    with stop_on_signals():
        return _guard(lambda: resume_run(d, False if a.no_progress else None),
                      quiet=comm is not None and comm.rank != 0)


@cli_main
def main(argv: list[str] | None = None) -> int:
    import dem

    a = _parser().parse_args(argv)
    dem.prefer_openmp()
    return {"run": cmd_run, "info": cmd_info, "plot": cmd_plot, "resume": cmd_resume}[a.cmd](a)
