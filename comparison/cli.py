"""`python -m comparison run HOMOG_H5 FEM_OUT [--cut ...] [--out DIR]`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from common.config import ConfigError, cli_main

from .cuts import parse_cut
from .fields import DEFAULT_QUANTITIES, INDICATORS, QUANTITIES


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m comparison",
                                description="Compare homogenised DEM and micropolar FEM fields "
                                            "along a cut through the shear band.")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="detect bands, sample a cut, write metrics and a figure")
    r.add_argument("homog_h5")
    r.add_argument("fem_out", help="fem.h5 or the directory that holds it")
    r.add_argument("--cut", default="horizontal",
                   help="horizontal[:y=Y] | normal[:y=Y] | line:X0,Y0,X1,Y1 (mm)")
    r.add_argument("--out", default=None, help="output directory (default: next to homog.h5)")
    r.add_argument("--dem-frame", type=int, default=None, help="homog.h5 frame (default last)")
    r.add_argument("--fem-step", type=int, default=None,
                   help="fem.h5 step (default: nearest axial strain to the DEM frame)")
    r.add_argument("--dem-indicator", default="rotation")
    r.add_argument("--fem-indicator", default="plastic_strain")
    r.add_argument("--quantities", default=",".join(DEFAULT_QUANTITIES))
    r.add_argument("--n-points", type=int, default=201)
    r.add_argument("--kernel-length", type=float, default=None,
                   help="MLS kernel width over REV centres, mm (default rev_radius/2, the REV radius in mm)")
    r.add_argument("--couple-stress", default="Mbar", help="Mbar (default) or M")
    r.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    r.add_argument("--configuration", default="current",
                   help="current (FEM points moved by its u, as the DEM's REV centroids; "
                        "default) | reference (the FEM mesh points)")
    return p


def _validate(a) -> dict:
    for name in ("homog_h5", "fem_out"):
        path = Path(getattr(a, name))
        if not path.exists():
            raise ConfigError(name, str(path), "an existing file")
    fem = Path(a.fem_out)
    if fem.is_dir() and not (fem / "fem.h5").is_file():
        raise ConfigError("fem_out", str(fem), "fem.h5 or a directory containing fem.h5")
    spec = parse_cut(a.cut)
    if a.dem_indicator not in INDICATORS["dem"]:
        raise ConfigError("dem_indicator", a.dem_indicator, ", ".join(INDICATORS["dem"]))
    if a.fem_indicator not in INDICATORS["fem"]:
        raise ConfigError("fem_indicator", a.fem_indicator, ", ".join(INDICATORS["fem"]))
    qs = [q for q in a.quantities.split(",") if q]
    for q in qs:
        if q not in QUANTITIES:
            raise ConfigError("quantities", q, ", ".join(QUANTITIES))
    if not 5 <= a.n_points <= 100000:
        raise ConfigError("n_points", a.n_points, "an integer in [5, 100000]")
    if a.kernel_length is not None and not a.kernel_length > 0:
        raise ConfigError("kernel_length", a.kernel_length, "a number in (0, inf)")
    if a.couple_stress not in ("Mbar", "M"):
        raise ConfigError("couple_stress", a.couple_stress, "'Mbar', 'M'")
    if a.configuration not in ("current", "reference"):
        raise ConfigError("configuration", a.configuration, "current, reference")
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
