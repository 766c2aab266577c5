"""CLI:  python -m micropolar_fem run biaxial [--quick] [--out DIR]
           python -m micropolar_fem run CONFIG.toml [--out DIR]
           python -m micropolar_fem run --mesh FILE.msh --config CONFIG.toml [--out DIR]
           python -m micropolar_fem resume RUN_DIR [--max-steps N]
           python -m micropolar_fem plot RUN_DIR_OR_FEM_H5 [--step N] [--out DIR]

Checkpoints every output.checkpoint_every steps (RUN_DIR/checkpoint/); `resume RUN_DIR` (the
config stored in the checkpoint) or `run ... --resume` (the same config, refused if it
differs) continues a killed or stopped run. --max-steps N stops after N accepted steps with a
checkpoint, and so does SIGTERM (a batch system's notice before the kill). Exit status: 0 done,
2 invalid input (an unreadable file, an output that cannot be written or that another run is
writing; nothing written), 3 stopped with a diagnosis, 4 paused by --max-steps or SIGTERM
(resumable). The output folder is locked for the run.

Parallel: .venv/bin/mpirun -n 2 .venv/bin/python -m micropolar_fem run ... (NUMBA_NUM_THREADS=1).
Config keys, probes and outputs: docs/micropolar_fem.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

import dolfinx_solver  # noqa: F401  (loads the MPI library before petsc4py/dolfinx)

from common.config import ConfigError, cli_main
from common.schema import MISSING, Param, Parser, Schema

P = Param
SCHEMA = Schema("micropolar_fem-cli", [
    P("run.what", None, help='"biaxial" or a config TOML (docs/micropolar_fem.md)',
      metavar="WHAT"),
    P("run.quick", False, help="coarse, short biaxial run", flag="--quick"),
    P("run.mesh", None, help="gmsh .msh with named physical groups (selects problem = mesh)",
      flag="--mesh", metavar="FILE.msh"),
    P("run.config", None, help="config TOML (with --mesh, or for the biaxial test)",
      flag="--config", metavar="FILE.toml"),
    P("run.out", None, help="output directory (default: results/fem-biaxial[-quick] or "
      "results/fem-mesh)", flag="--out", metavar="DIR"),
    P("run.resume", False, help="continue from the checkpoint in --out if there is one "
      "(refused if the config differs)", flag="--resume"),
    P("run.max_steps", None, help="stop after this many accepted steps with a checkpoint "
      "(exit 4)", lo=1, integer=True, flag="--max-steps"),
    P("run.quiet", False, help="no per-step log", flag="--quiet"),
    P("resume.run_dir", MISSING, help="run directory holding checkpoint/", metavar="RUN_DIR"),
    P("resume.max_steps", None, help="stop after this many accepted steps with a checkpoint "
      "(exit 4)", lo=1, integer=True, flag="--max-steps"),
    P("resume.quiet", False, help="no per-step log", flag="--quiet"),
    P("plot.source", MISSING, help="run directory or fem.h5", metavar="SOURCE"),
    P("plot.step", None, help="step number (default: the last)", integer=True, flag="--step"),
    P("plot.out", None, help="directory for the PNGs (default: beside the source)",
      flag="--out", metavar="DIR"),
], prog="python -m micropolar_fem")


def _parser() -> Parser:
    return SCHEMA.parser(
        "Micropolar (Cosserat) elasto-plastic FEM with Ehlers' yield function in dolfinx: the "
        "biaxial test of the paper or any gmsh mesh -> fem.h5 and XDMF/VTX fields.",
        ["python -m micropolar_fem run biaxial --quick",
         "python -m micropolar_fem run my_config.toml --out results/my_fem",
         "python -m micropolar_fem run --mesh plate.msh --config plate.toml",
         "python -m micropolar_fem resume results/fem-biaxial --max-steps 10",
         "python -m micropolar_fem plot results/fem-biaxial-quick",
         ".venv/bin/mpirun -n 2 .venv/bin/python -m micropolar_fem run biaxial "
         "(NUMBA_NUM_THREADS=1)"],
        "0 done, 2 invalid input (nothing written), 3 stopped with a diagnosis (steps so "
        "far kept), 4 paused by --max-steps or SIGTERM (resume continues it). Checkpoints "
        "every output.checkpoint_every steps in RUN_DIR/checkpoint/.", "docs/micropolar_fem.md",
        {"run": "solve the biaxial test or a mesh problem",
         "resume": "continue a run from its checkpoint (its stored config)",
         "plot": "PNG maps (paper Fig. 6 top row), the load curve and the probes"},
        extra={"run.what": {"nargs": "?", "default": None}})


@cli_main
def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.cmd == "plot":
        from common.h5meta import check_input_h5
        from common.outdir import check_writable
        from micropolar_fem.plot import plot_run

        src = Path(args.source)
        fem_h5 = src / "fem.h5" if src.is_dir() else src
        check_input_h5(fem_h5, "source", "fem.h5", ("steps", "points", "load_curve"))
        check_writable(args.out or fem_h5.parent, "--out")   # nothing created before
        for path in plot_run(args.source, args.out, args.step):
            print(path)
        return 0
    from mpi4py import MPI

    from micropolar_fem.config import build_config, load_config

    if args.max_steps is not None:
        SCHEMA["run.max_steps"].check_value(args.max_steps, "--max-steps")
    if args.cmd == "resume":
        from micropolar_fem import checkpoint

        folder = checkpoint.latest(Path(args.run_dir), MPI.COMM_WORLD)
        if folder is None:
            raise ConfigError("run_dir", args.run_dir, "a run directory with a checkpoint "
                              "(a completed run removes its checkpoint)")
        _check_checkpoint(folder)
        cfg = build_config(checkpoint.stored_config(folder))
        return _solve(cfg, args.run_dir, args, resume=True)
    if args.mesh is not None:
        if args.what is not None:
            raise ConfigError("what", args.what, "nothing when --mesh is given")
        cfg = load_config(args.config, args.quick, mesh_file=args.mesh)
        default_out = "results/fem-mesh"
    elif args.what == "biaxial" or args.what is None:
        cfg = load_config(args.config, args.quick)
        default_out = "results/fem-biaxial" + ("-quick" if args.quick else "")
    else:
        cfg = load_config(args.what, args.quick)
        default_out = "results/fem-" + cfg["problem"]
    if cfg["problem"] == "mesh":  # named groups checked before any solve
        from micropolar_fem.mesh import check_user_groups, msh_physical_names

        check_user_groups(msh_physical_names(cfg["mesh"]["file"]), cfg["mesh"]["file"])
    return _solve(cfg, args.out or default_out, args, resume=args.resume)


def _check_checkpoint(folder: Path) -> None:
    """Every file of a checkpoint folder reads back (exit 2 naming the file otherwise)."""
    from common.h5meta import check_input_h5

    check_input_h5(folder / "state.h5", "checkpoint", "FEM checkpoint file")
    for f in sorted(folder.glob("rank-*.h5")):
        check_input_h5(f, "checkpoint", "FEM checkpoint file")


def _solve(cfg: dict, out: str, args, resume: bool) -> int:
    import signal

    from mpi4py import MPI

    from common.outdir import check_writable, hold_on_rank0
    from micropolar_fem import checkpoint
    from micropolar_fem.checkpoint import request_stop
    from micropolar_fem.run import run

    check_writable(out, "--out")
    comm = MPI.COMM_WORLD
    with hold_on_rank0(Path(out), comm):
        if resume and (folder := checkpoint.latest(Path(out), comm)) is not None:
            _check_checkpoint(folder)
        signal.signal(signal.SIGTERM, request_stop)  # stop at the next step with a checkpoint
        try:
            res = run(cfg, out, comm, verbose=not args.quiet, resume=resume,
                      max_steps=args.max_steps)
        except ConfigError:
            raise
        except BaseException:
            if comm.size > 1:   # an error on one rank: the others would wait in their
                import traceback  # next collective for ever (and mpirun with them)

                traceback.print_exc()
                sys.stderr.flush()
                comm.Abort(1)
            raise
    state = "completed" if res.completed else "paused" if res.stopped else "STOPPED"
    if MPI.COMM_WORLD.rank == 0:
        print(f"{state}: {len(res.curve['step']) - 1} steps, {res.n_dofs} dofs, "
              f"{res.wall_s:.1f} s -> {out}")
        if res.stopped:
            mpi = f"mpirun -n {MPI.COMM_WORLD.size} " if MPI.COMM_WORLD.size > 1 else ""
            print(f"resume with: {mpi}python -m micropolar_fem resume {out}")
    return 0 if res.completed else 4 if res.stopped else 3


if __name__ == "__main__":
    sys.exit(main())
