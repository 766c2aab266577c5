"""`python -m dem run|info|plot|resume` (thin argparse layer over dem.biaxial, dem.scene_file,
dem.checkpoint and dem.plot). Exit status: 0 done, 2 invalid input (nothing written),
3 divergence or broken membrane (dem.h5 keeps the frames computed so far)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common.config import ConfigError, cli_main

EXIT_DIVERGED = 3


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m dem", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a built-in scene or a TOML config")
    r.add_argument("scene", help="biaxial-2d-mono | biaxial-2d-poly | biaxial-3d-mono | FILE.toml")
    r.add_argument("--out", default=None, help="output directory (default results/dem/SCENE)")
    r.add_argument("--quick", action="store_true", help="the scene's small [quick] size")
    r.add_argument("--no-progress", action="store_true")
    r.add_argument("--engine", choices=("numba", "lammps"), default=None,
                   help="DEM engine (default: the scene's `engine`, numba); lammps also "
                   "under `mpirun -n N` (docs/dem-lammps.md)")
    i = sub.add_parser("info", help="summarise a dem.h5")
    i.add_argument("file")
    p = sub.add_parser("plot", help="PNG of a frame (particles coloured by a field) or curves")
    p.add_argument("file")
    p.add_argument("--frame", type=int, default=-1)
    p.add_argument("--field", default="rotation",
                   help="rotation | dissipation | displacement | velocity | group | curves | sizes")
    p.add_argument("--out", default=None, help="PNG path (default next to the file)")
    s = sub.add_parser("resume", help="continue an interrupted run from DIR/checkpoint.npz")
    s.add_argument("dir")
    s.add_argument("--no-progress", action="store_true")
    return ap


def cmd_run(a) -> int:
    from dem.config import load_config

    cfg = load_config(a.scene, quick=a.quick)          # validated: nothing written before
    out = Path(a.out) if a.out else Path("results/dem") / (Path(a.scene).stem
                                                           + ("-quick" if a.quick else ""))
    show = False if a.no_progress else None
    if a.engine is not None and a.engine != cfg["engine"]:
        from dem.config import validate

        cfg["engine"] = a.engine
        validate(cfg)                                    # the engine's own refusals
    if cfg["engine"] == "lammps":
        return _run_lammps(cfg, a, out, show)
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


def _run_lammps(cfg, a, out, show) -> int:
    from mpi4py import MPI

    from dem.lammps_run import run_lammps

    if cfg["scene"] == "file":
        from dem.scene_file import read_particles, read_walls

        read_particles(cfg["file"]["particles"], cfg["dim"], cfg["material"]["density"])
        read_walls(cfg["file"]["walls"], cfg["dim"], cfg["file"]["particles"])
    else:
        from dem.biaxial import estimate_steps

        est = estimate_steps(cfg)
        if MPI.COMM_WORLD.rank == 0:
            print(f"dem: {cfg.get('title') or a.scene} on LAMMPS ({MPI.COMM_WORLD.size} "
                  f"ranks): dt = {est['dt']:.3g} s, ~{est['n_shear_steps']} shearing steps "
                  f"-> {out}", file=sys.stderr)
    return _guard(lambda: run_lammps(cfg, out, show), quiet=MPI.COMM_WORLD.rank != 0)


def _guard(fn, quiet: bool = False) -> int:
    from dem.engine import DivergenceError
    from dem.membrane import MembraneError

    try:
        path = fn()
    except (DivergenceError, MembraneError) as err:
        if not quiet:
            print(f"error: run stopped: {err} (frames so far kept in dem.h5)", file=sys.stderr)
        return EXIT_DIVERGED
    if not quiet:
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
    if a.field not in plot.FIELDS + ("curves", "sizes"):
        raise ConfigError("--field", a.field, "one of " + ", ".join(plot.FIELDS + ("curves",
                                                                                   "sizes")))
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
    comm = getattr(test, "comm", None)            # a LAMMPS run: rank 0 reports
    return _guard(test.run, quiet=comm is not None and comm.rank != 0)


@cli_main
def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    return {"run": cmd_run, "info": cmd_info, "plot": cmd_plot, "resume": cmd_resume}[a.cmd](a)
