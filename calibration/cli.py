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

import argparse
import json
import sys
from pathlib import Path

from common.config import ConfigError, cli_main, load_toml


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m calibration", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    lo = sub.add_parser("locate", help="band onset, collapse and compared frame of a dem.h5")
    lo.add_argument("dem_h5")
    lo.add_argument("--config", default=None, help="TOML with calibration options")
    lo.add_argument("--out", default=None, help="write the JSON here (default: stdout)")
    r = sub.add_parser("run", help="calibrate the FEM on a DEM run (FEM reruns for l)")
    r.add_argument("dem_h5")
    r.add_argument("homog_h5", help="the compared frame homogenised at REV 1 d")
    r.add_argument("homog_moduli_h5", help="the same frame at the moduli REV (>= 3 d)")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--config", default=None, help="TOML with calibration options")
    r.add_argument("--ranks", type=int, default=None,
                   help="MPI ranks of each FEM run (default: fem.ranks of the config, 1)")
    return p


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
