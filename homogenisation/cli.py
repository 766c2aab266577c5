"""CLI: `python -m homogenisation run DEM_H5 ...`, `plot FILE ...`, `study DEM_H5 --frame N`
(options: SCHEMA below, docs/homogenisation.md).

Every input is validated before any work; a bad one (an unreadable or corrupt file, an
output path that cannot be written) gets `invalid config: FIELD = VALUE; allowed: ...` and
exit status 2 (common.config.cli_main), with nothing written. The output file is locked for
the run: a second run writing the same homog.h5 is refused (exit 2).
"""

from __future__ import annotations

import re
from pathlib import Path

from common.config import ConfigError, cli_main
from common.outdir import check_writable, hold
from common.schema import MISSING, Param, Parser, Schema

from .averaging import VOLUMES

P = Param
_REF = ("first (u, phi since the first frame), previous (increments since the frame "
        "before), x0 (u = x - /particles/x0) or a frame number")
SCHEMA = Schema("homogenisation", [
    P("run.dem_h5", MISSING, help="dem.h5 to homogenise (the dem.h5 contract; any DEM code)",
      metavar="DEM_H5"),
    P("run.rev_size", 1.0, "mean diameters", "REV radius d", lo=0.5, flag="--rev-size",
      allowed="number >= 0.5"),
    P("run.frames", "all", help="frames to homogenise", flag="--frames",
      allowed="all, first, last or comma-separated frame numbers (negative: from the end)"),
    P("run.centres", "all", help="REV centre particles", flag="--centres",
      allowed="all, interior, every:K, grid:S (mm) or comma-separated particle indices"),
    P("run.grid", None, "mm", "also interpolate onto a regular grid of this spacing",
      lo=0, lo_open=True, flag="--grid"),
    P("run.grid_width", None, "mm", "Gaussian kernel width s of the grid (default: the grid "
      "spacing; needs --grid)", lo=0, lo_open=True, flag="--grid-width"),
    P("run.reference", "first", help="reference of the displacement and rotation",
      flag="--reference", allowed=_REF),
    P("run.volume", "polygon", choices=VOLUMES, flag="--volume",
      help="REV volume: polygon (the paper's V_R) or tessellation (unbiased)"),
    P("run.out", None, help="output homog.h5 (default: homog.h5 beside the input)",
      flag="--out", metavar="FILE"),
    P("run.quiet", False, help="no progress line", flag="--quiet"),
    P("plot.homog_h5", MISSING, help="homog.h5 to plot", metavar="HOMOG_H5"),
    P("plot.field", "skew_stress,couple_stress,eps_dev,curvature", flag="--field",
      help="comma-separated scalar fields: derived names or components such as T[0,1], "
      "Mbar[0]"),
    P("plot.frame", None, help="frame number (default: the last)", integer=True,
      flag="--frame"),
    P("plot.grid", False, help="plot the stored grid fields", flag="--grid"),
    P("plot.out", None, help="PNG (default: FILE_<frame>.png)", flag="--out", metavar="PNG"),
    P("plot.dpi", 110, help="resolution of the PNG", integer=True, lo=1, flag="--dpi"),
    P("study.dem_h5", MISSING, help="dem.h5 of the study", metavar="DEM_H5"),
    P("study.frame", MISSING, help="frame number", integer=True, flag="--frame"),
    P("study.sizes", "1,1.5,2,3,4", "mean diameters", "REV sizes", flag="--sizes",
      allowed="comma-separated numbers >= 0.5"),
    P("study.reference", "first", help="reference of the displacement and rotation",
      flag="--reference", allowed=_REF),
    P("study.volume", "polygon", choices=VOLUMES, flag="--volume",
      help="REV volume: polygon or tessellation"),
    P("study.out", None, help="output prefix (default: rev_size_<frame> beside the input)",
      flag="--out", metavar="PREFIX"),
], prog="python -m homogenisation")


def _parser() -> Parser:
    return SCHEMA.parser(
        "Particle-centre homogenisation (Bidier & Ehlers §3) of dem.h5 frames into homog.h5: "
        "stress, couple stress, strain, curvature and dissipation per REV.",
        ["python -m homogenisation run results/dem/biaxial-2d-mono-quick/dem.h5 --rev-size 2",
         "python -m homogenisation plot results/dem/biaxial-2d-mono-quick/homog.h5",
         "python -m homogenisation study results/dem/biaxial-2d-mono-quick/dem.h5 --frame 5"],
        "0 done, 2 invalid input (nothing written)", "docs/homogenisation.md",
        {"run": "homogenise frames of a dem.h5 into homog.h5",
         "plot": "maps of homogenised fields (paper Fig. 5 style)",
         "study": "REV-size study of one frame (table and plot)"},
        extra={"study.frame": {"required": True}})


@cli_main
def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.cmd == "run":
        from .output import run, validate_run
        out = Path(args.out or Path(args.dem_h5).with_name("homog.h5"))
        check_writable(out, "--out", is_file=True)
        kw = dict(rev_size=args.rev_size, frames=args.frames, centres=args.centres,
                  grid=args.grid, reference=args.reference, volume=args.volume,
                  grid_width=args.grid_width)
        validate_run(args.dem_h5, **kw)
        with hold(out, "--out", is_file=True):
            path = run(args.dem_h5, out, progress=not args.quiet, **kw)
        print(path)
        return 0
    if args.cmd == "study":
        from .study import rev_size_study, write_study
        try:
            sizes = [float(t) for t in args.sizes.split(",")]
        except ValueError as err:
            raise ConfigError("--sizes", args.sizes, "comma-separated numbers >= 0.5") from err
        prefix = Path(args.out or Path(args.dem_h5).with_name(f"rev_size_{args.frame:06d}"))
        check_writable(prefix, "--out", is_file=True)
        rows = rev_size_study(args.dem_h5, args.frame, sizes, args.reference, args.volume)
        with hold(prefix, "--out", is_file=True):
            paths = write_study(rows, str(prefix), f"{Path(args.dem_h5).name}, frame "
                                f"{args.frame}")
        for path in paths:
            print(path)
        return 0
    from .output import read_homog
    from .plot import plot_maps
    fields = [f for f in re.split(r",(?![^\[]*\])", args.field) if f]  # T[0,1] stays whole
    if not fields:
        raise ConfigError("--field", args.field, "one or more field names")
    read_homog(args.homog_h5, args.frame)    # a bad file: exit 2 before any output
    check_writable(args.out or Path(args.homog_h5).parent, "--out", is_file=bool(args.out))
    print(plot_maps(args.homog_h5, fields, frame=args.frame, out=args.out, grid=args.grid,
                    dpi=args.dpi))
    return 0
