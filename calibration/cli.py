"""`python -m calibration locate DEM_H5 [--config C.toml] [--out FILE]` and
`python -m calibration run DEM_H5 HOMOG_H5 HOMOG_MODULI_H5 --out DIR [--config C.toml]
[--ranks N]`.

locate: the band onset, the collapse and the compared frame of a DEM biaxial run (JSON on
stdout or to --out). run: the whole calibration of the micropolar FEM on that run: material
at onset, Cosserat moduli, internal length by FEM reruns (OUT/calibration.json and the FEM
runs OUT/fem_NN/). HOMOG_H5 holds the compared frame at an REV of one mean diameter,
HOMOG_MODULI_H5 the same frame at the moduli REV (3 diameters or more); make both with
`python -m homogenisation run DEM_H5 --frames N --rev-size D`. Options: the [calibration]
keys of docs/calibration.md in a TOML file (top-level tables onset, collapse, moduli,
internal_length, mesh, fem, overrides). Exit status: 0 done, 2 invalid input, 3 the
calibration could not finish (the reason on stderr).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from common.config import ConfigError, cli_main, load_toml
from common.schema import MISSING, Param, Parser, Schema

P = Param
SCHEMA = Schema("calibration-cli", [
    P("locate.dem_h5", MISSING, help="a 2-d biaxial dem.h5", metavar="DEM_H5"),
    P("locate.config", None, help="TOML with calibration options (docs/calibration.md)",
      flag="--config", metavar="C.toml"),
    P("locate.out", None, help="write the JSON here (default: stdout)", flag="--out",
      metavar="FILE"),
    P("run.dem_h5", MISSING, help="a 2-d biaxial dem.h5", metavar="DEM_H5"),
    P("run.homog_h5", MISSING, help="the compared frame homogenised at REV 1 d",
      metavar="HOMOG_H5"),
    P("run.homog_moduli_h5", MISSING, help="the same frame at the moduli REV (>= 3 d)",
      metavar="HOMOG_MODULI_H5"),
    P("run.out", MISSING, help="output directory", flag="--out", metavar="DIR"),
    P("run.config", None, help="TOML with calibration options (docs/calibration.md)",
      flag="--config", metavar="C.toml"),
    P("run.ranks", None, help="MPI ranks of each FEM run (default: fem.ranks of the "
      "config, 1)", lo=1, integer=True, flag="--ranks"),
], prog="python -m calibration")


def _parser() -> Parser:
    return SCHEMA.parser(
        "The micropolar FEM calibrated on a DEM biaxial test: band onset, collapse and "
        "compared frame (locate), then the material at onset, the Cosserat moduli and the "
        "internal length by FEM reruns (run).",
        ["python -m calibration locate results/paper-quick/dem_mono2d/dem.h5",
         "python -m calibration run dem.h5 h1.h5 h3.h5 --out cal --ranks 2"],
        "0 done, 2 invalid input (nothing written), 3 the calibration could not finish (the "
        "reason on stderr)", "docs/calibration.md",
        {"locate": "band onset, collapse and compared frame of a dem.h5",
         "run": "calibrate the FEM on a DEM run (FEM reruns for l)"},
        extra={"run.out": {"required": True}})


def _inputs(*paths):
    for p in paths:
        if not Path(p).is_file():
            raise ConfigError("input", str(p), "an existing file")


@cli_main
def main(argv: list[str] | None = None) -> int:
    from .api import calibrate, locate, validate

    a = _parser().parse_args(argv)
    cfg = load_toml(a.config) if a.config else {}
    if getattr(a, "ranks", None) is not None:
        cfg.setdefault("fem", {})["ranks"] = a.ranks
    cfg = validate(cfg)
    if a.cmd == "locate":
        _inputs(a.dem_h5)
        res = locate(a.dem_h5, cfg)
        text = json.dumps(res, indent=1, default=float)
        if a.out:
            Path(a.out).write_text(text)
        else:
            print(text)
        return 0
    _inputs(a.dem_h5, a.homog_h5, a.homog_moduli_h5)
    try:
        rep = calibrate(a.dem_h5, a.homog_h5, a.homog_moduli_h5, a.out, cfg,
                        log=lambda m: print(m, file=sys.stderr))
    except (RuntimeError, ValueError) as err:
        print(f"calibration stopped: {err}", file=sys.stderr)
        return 3
    il = rep["internal_length"]
    print(f"l = {il['l']:.4g} mm ({il['stop']}, width ratio DEM/FEM "
          f"{il['width_ratio'] if il['width_ratio'] is None else round(il['width_ratio'], 3)}),"
          f" phi = {rep['phi_deg']:.3g} deg, psi = {rep['psi_deg']:.3g} deg at onset "
          f"{rep['onset_axial_strain']}; FEM run {Path(a.out) / rep['fem_dir']}")
    return 0
