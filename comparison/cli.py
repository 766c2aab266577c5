"""`python -m comparison run HOMOG_H5 FEM_OUT [--cut ...] [--out DIR]` (options: SCHEMA below,
docs/comparison.md)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from common.config import ConfigError, cli_main
from common.schema import MISSING, Param, Parser, Schema

from .cuts import parse_cut
from .fields import DEFAULT_QUANTITIES, INDICATORS, QUANTITIES

P = Param
SCHEMA = Schema("comparison", [
    P("run.homog_h5", MISSING, help="homog.h5 of the DEM (python -m homogenisation run)",
      metavar="HOMOG_H5"),
    P("run.fem_out", MISSING, help="fem.h5 or the run directory that holds it",
      metavar="FEM_OUT"),
    P("run.cut", "horizontal", "mm", "the sampling line: horizontal[:y=Y], normal[:y=Y] "
      "(normal to the DEM band) or line:X0,Y0,X1,Y1", flag="--cut",
      allowed="horizontal[:y=Y], normal[:y=Y], line:X0,Y0,X1,Y1"),
    P("run.out", None, help="output directory (default: comparison/ next to homog.h5)",
      flag="--out", metavar="DIR"),
    P("run.dem_frame", None, help="homog.h5 frame (default: the last)", flag="--dem-frame",
      integer=True, allowed="a stored frame number"),
    P("run.fem_step", None, help="fem.h5 step (default: the one nearest the DEM frame's "
      "axial strain)", flag="--fem-step", integer=True, allowed="a stored step number"),
    P("run.dem_indicator", "rotation", choices=INDICATORS["dem"], flag="--dem-indicator",
      help="DEM field that marks the band"),
    P("run.fem_indicator", "plastic_strain", choices=INDICATORS["fem"],
      flag="--fem-indicator", help="FEM field that marks the band"),
    P("run.quantities", ",".join(DEFAULT_QUANTITIES), flag="--quantities",
      help="comma-separated quantities sampled along the cut",
      allowed="comma-separated names of: " + ", ".join(QUANTITIES)),
    P("run.n_points", 201, "", "sample points along the cut", lo=5, hi=100000, integer=True,
      flag="--n-points"),
    P("run.kernel_length", None, "mm", "MLS kernel width over the REV centres (default: half "
      "the REV radius, rev_radius/2)", lo=0, lo_open=True, flag="--kernel-length"),
    P("run.couple_stress", "Mbar", choices=("Mbar", "M"), flag="--couple-stress",
      help="DEM couple stress: Mbar (the paper's eq. 19) or M (eq. 17)"),
    P("run.seed", 0, help="bootstrap seed of the band uncertainties", integer=True,
      flag="--seed"),
    P("run.configuration", "current", choices=("current", "reference"),
      flag="--configuration", help="FEM points: current (moved by u, as the DEM's REV "
      "centroids) or reference (the mesh points)"),
], prog="python -m comparison")


def _parser() -> Parser:
    return SCHEMA.parser(
        "Compare homogenised DEM fields (homog.h5) with micropolar FEM fields (fem.h5): "
        "shear bands, a cut through them, metrics and the paper's Fig. 6.",
        ["python -m comparison run results/paper-quick/homog_mono2d/homog.h5 "
         "results/paper-quick/fem --cut normal"],
        "0 done, 2 invalid input (nothing written)", "docs/comparison.md",
        {"run": "detect the bands, sample a cut, write metrics.json, profiles.h5 and "
                "cmp_fig6.png"})


def _validate(a) -> dict:
    for name in ("homog_h5", "fem_out"):
        path = Path(getattr(a, name))
        if not path.exists():
            raise ConfigError(name, str(path), "an existing file")
    fem = Path(a.fem_out)
    if fem.is_dir() and not (fem / "fem.h5").is_file():
        raise ConfigError("fem_out", str(fem), "fem.h5 or a directory containing fem.h5")
    spec = parse_cut(a.cut)
    qs = [q for q in a.quantities.split(",") if q]
    for q in qs:
        if q not in QUANTITIES:
            raise ConfigError("quantities", q, ", ".join(QUANTITIES))
    SCHEMA["run.n_points"].check_value(a.n_points, "n_points")
    if a.kernel_length is not None:
        SCHEMA["run.kernel_length"].check_value(a.kernel_length, "kernel_length")
    fem_h5 = fem / "fem.h5" if fem.is_dir() else fem
    from common.h5meta import input_h5

    from .fields import check_format
    for field, path, kind in (("homog_h5", a.homog_h5, "homog"), ("fem_out", fem_h5, "fem")):
        with input_h5(path, field, f"{kind}.h5") as f:   # before --out is made
            check_format(f, path, kind)
    for field, path, group, value in (("dem_frame", a.homog_h5, "frames", a.dem_frame),
                                      ("fem_step", fem_h5, "steps", a.fem_step)):
        _check_stored(field, path, group, value)
    return {"cut": spec, "quantities": qs}


def _check_stored(field: str, path, group: str, value) -> None:
    """`value` (None: default) must be a number stored under /`group` of `path`."""
    from common.h5meta import input_h5

    with input_h5(path, field.split("_")[0] + "_file", f"HDF5 file with /{group}") as f:
        nums = sorted(int(k) for k in f[group]) if group in f else []
    if not nums:
        raise ConfigError(field, value, f"a file with stored /{group} ({path} has none)")
    if value is not None and value not in nums:
        shown = ", ".join(map(str, nums)) if len(nums) <= 8 else \
            f"{nums[0]}, {nums[1]}, ..., {nums[-1]}"
        raise ConfigError(field, value, f"one of the numbers stored in {path}:/{group}: {shown}")


@cli_main
def main(argv: list[str] | None = None) -> int:
    from common.outdir import check_writable, hold

    a = _parser().parse_args(argv)
    checked = _validate(a)
    from .compare import compare

    out = Path(a.out) if a.out else Path(a.homog_h5).resolve().parent / "comparison"
    check_writable(out, "--out")
    with hold(out):
        res = compare(a.homog_h5, a.fem_out, cut=checked["cut"], dem_frame=a.dem_frame,
                      fem_step=a.fem_step, dem_indicator=a.dem_indicator,
                      fem_indicator=a.fem_indicator, quantities=checked["quantities"],
                      n_points=a.n_points, kernel_length=a.kernel_length,
                      couple_source=a.couple_stress, seed=a.seed, out=out,
                      configuration=a.configuration)
    summary = {k: res[k] for k in ("band_agreement",)}
    for side in ("dem", "fem"):
        b = res[side]["band"]
        summary[f"{side}_band"] = (
            {k: b[k] for k in ("angle_deg", "sigma_inclination_deg", "width", "sigma_width")}
            if b else res[side]["band_error"])
    print(json.dumps(summary, indent=1, default=str))
    print(f"wrote {out / 'metrics.json'}, {out / 'profiles.h5'}, {out / 'cmp_fig6.png'}",
          file=sys.stderr)
    return 0
