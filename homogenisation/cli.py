"""CLI: `python -m homogenisation run DEM_H5 ...`, `plot FILE ...`, `study DEM_H5 --frame N`.

Every input is validated before any work; a bad one (an unreadable or corrupt file, an
output path that cannot be written) gets `invalid config: FIELD = VALUE; allowed: ...` and
exit status 2 (common.config.cli_main), with nothing written. The output file is locked for
the run: a second run writing the same homog.h5 is refused (exit 2).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from common.config import ConfigError, cli_main
from common.outdir import check_writable, hold


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m homogenisation",
                                description="Particle-centre homogenisation of dem.h5 frames "
                                "(Bidier & Ehlers §3) into homog.h5.")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="homogenise frames of a dem.h5")
    r.add_argument("dem_h5")
    r.add_argument("--rev-size", type=float, default=1.0,
                   help="REV radius d in mean diameters (>= 0.5; default 1)")
    r.add_argument("--frames", default="all",
                   help="all | first | last | comma-separated frame numbers (negative from "
                   "the end)")
    r.add_argument("--centres", default="all",
                   help="all | interior | every:K | grid:S (mm) | comma-separated indices")
    r.add_argument("--grid", type=float, default=None,
                   help="also interpolate onto a regular grid of this spacing (mm)")
    r.add_argument("--grid-width", type=float, default=None,
                   help="Gaussian kernel width s (mm; default the grid spacing)")
    r.add_argument("--reference", default="first",
                   help="first (total u, phi) | previous (increments) | x0 | frame number")
    r.add_argument("--volume", default="polygon",
                   help="polygon (the paper's V_R, default) | tessellation (unbiased)")
    r.add_argument("--out", default=None, help="output homog.h5 (default: beside the input)")
    r.add_argument("--quiet", action="store_true")
    q = sub.add_parser("plot", help="maps of homogenised fields (paper Fig. 5 style)")
    q.add_argument("homog_h5")
    q.add_argument("--field", default="skew_stress,couple_stress,eps_dev,curvature",
                   help="comma-separated scalar fields (derived names or components, e.g. "
                   "T[0,1], Mbar[0])")
    q.add_argument("--frame", type=int, default=None, help="frame number (default: last)")
    q.add_argument("--grid", action="store_true", help="plot the stored grid fields")
    q.add_argument("--out", default=None, help="PNG (default: FILE_<frame>.png)")
    q.add_argument("--dpi", type=int, default=110)
    st = sub.add_parser("study", help="REV-size study of one frame (table + plot)")
    st.add_argument("dem_h5")
    st.add_argument("--frame", type=int, required=True)
    st.add_argument("--sizes", default="1,1.5,2,3,4", help="REV sizes in mean diameters")
    st.add_argument("--reference", default="first")
    st.add_argument("--volume", default="polygon")
    st.add_argument("--out", default=None, help="output prefix (default: beside the input)")
    return p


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
