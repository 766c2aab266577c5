"""Calibration of the micropolar FEM on one DEM biaxial test, as an inverse problem.

Steps (each documented in its module):

1. `locate` (onset.py): the band onset from the concentration of the strain over a window, the
   collapse from the deviator, and the compared frame (the last before the collapse);
2. `calibrate`:
   - material (material.py): E, ν from the initial slope; φ, ψ at onset; softening from the
     curve after onset;
   - Cosserat moduli (moduli.py) from the homogenised compared frame at an REV of
     `moduli.rev_size` ≥ 3 diameters: μc from the skew stress against φ − ω, B from M̄
     against κ in the band; a fit that is not significant falls back to its default;
   - internal length (inverse.py): FEM reruns until the FEM's band is as wide as the DEM's,
     both measured by `comparison.band_width` at the compared strain. Rule "inverse"
     (default); "fixed" (l = `internal_length.l0`, one FEM run); "grain_diameter"
     (l = `internal_length.factor` × the mean diameter, one FEM run).

Every FEM run lives in OUT/fem_NN/ with its fem.toml; a run whose fem.toml is unchanged and
whose fem.h5 is complete is reused, so an interrupted calibration resumes where it stopped.
The FEM of the chosen l is the calibrated result (`fem_dir`). Units mm, N, s.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np

from common import lifeline
from common.config import ConfigError, deep_merge
from common.h5meta import atomic_write_text, jsonable
from common.schema import Param, Schema

from .inverse import solve_internal_length
from .moduli import band_mask, fit_cosserat_moduli
from .onset import band_onset, collapse_strain, compared_frame, strain_concentration

RULES = ("inverse", "fixed", "grain_diameter")
EXIT_PAUSED = 4      # a tool stopped by SIGTERM after its checkpoint
TOP_PLATENS = ("dem", "rough", "smooth")
P = Param
# The calibration options (the workflow's calibrate_* stages take them under `calibration`;
# docs/calibration.md has the table generated from here). l0 = 0: automatic (l from the
# fitted couple modulus if significant, else w_DEM / width_per_length, the FEM's measured
# band width per l on this specimen).
SCHEMA = Schema("calibration", [
    P("calibration.onset.rev_size", 1.0, "mean diameters", "REV of the windowed strain",
      lo=0.5, hi=10),
    P("calibration.onset.window", 0.005, "axial strain", "strain window of each "
      "concentration (at least one frame interval)", lo=0, hi=0.1),
    P("calibration.onset.persist", 2, "windows", "windows at the half level in a row",
      lo=1, hi=10, integer=True),
    P("calibration.onset.min_rise", 1.5, "", "C_hi / C_lo below which there is no onset",
      lo=1, hi=100),
    P("calibration.collapse.drop", 0.3, "", "deviator loss that is a collapse", lo=0, hi=1,
      lo_open=True, hi_open=True),
    P("calibration.collapse.window", 0.005, "axial strain", "within this much strain", lo=0,
      hi=1, lo_open=True),
    P("calibration.collapse.min_level", 0.5, "", "from a deviator of at least this x the "
      "test's largest", lo=0, hi=1),
    P("calibration.dilatancy_window", 0.01, "axial strain", "ψ's slope window after onset",
      lo=0, hi=0.2, lo_open=True),
    P("calibration.moduli.rev_size", 3.0, "mean diameters", "REV of the homog_moduli file "
      "(informative)", lo=0.5, hi=20),
    P("calibration.moduli.alpha", 0.01, "", "significance level of the fits", lo=0, hi=0.5,
      lo_open=True),
    P("calibration.internal_length.rule", "inverse", choices=RULES, help="how l is set: FEM "
      "reruns (inverse), l0 (fixed) or factor x the mean diameter (grain_diameter)"),
    P("calibration.internal_length.l0", 0.0, "mm", "start (inverse) or value (fixed); 0: "
      "automatic", lo=0, hi=1e3, allowed="number in [0, 1000.0] (> 0 with rule fixed)"),
    P("calibration.internal_length.width_per_length", 12.0, "", "start l0 = w_DEM / this "
      "when B is not fitted", lo=0, hi=1e3, lo_open=True),
    P("calibration.internal_length.factor", 1.0, "", "l = factor x mean diameter "
      "(grain_diameter)", lo=0, hi=1e3, lo_open=True),
    P("calibration.internal_length.tol", 0.05, "", "|w_FEM/w_DEM - 1| that stops the loop",
      lo=0, hi=1, lo_open=True),
    P("calibration.internal_length.max_iter", 4, "FEM runs", "iteration cap", lo=1, hi=20,
      integer=True),
    P("calibration.internal_length.exponent", 0.46, "", "a of w ∝ l^a for the first step",
      lo=0, hi=1e3, lo_open=True),
    P("calibration.internal_length.min", 0.02, "mm", "lower bound of l", lo=0, hi=1e3,
      lo_open=True, allowed="number in (0, 1000.0], < max"),
    P("calibration.internal_length.max", 5.0, "mm", "upper bound of l", lo=0, hi=1e3,
      lo_open=True),
    P("calibration.mesh.elements_per_band", 12.0, "", "element size h = w_DEM / this ...",
      lo=1, hi=1e3),
    P("calibration.mesh.min_h", 0.5, "mm", "... not below this", lo=0, hi=1e3, lo_open=True),
    P("calibration.mesh.max_h", 1.0, "mm", "... nor above this", lo=0, hi=1e3, lo_open=True),
    P("calibration.fem.n_steps", 20, "", "FEM load steps to the compared strain", lo=2,
      hi=10000, integer=True),
    P("calibration.fem.grid_spacing", 0.5, "mm", "fem.h5 sampling grid", lo=0, hi=100,
      lo_open=True),
    P("calibration.fem.ranks", 1, "", "MPI ranks per FEM run (at most; as many as are free)",
      lo=1, hi=4096, integer=True),
    P("calibration.fem.newton_rtol", 1e-6, "", "the FEM's Newton tolerance (its load curve "
      "agrees with 1e-9's to 1e-9, in 12 % fewer iterations)", lo=0, hi=1e-3, lo_open=True),
    P("calibration.fem.top_platen", "dem", choices=TOP_PLATENS,
      help="FEM top platen (dem: the DEM's platens)"),
    P("calibration.fem.trigger_fraction", 0.2, "", "weak corner square, fraction of W",
      lo=0, hi=1, lo_open=True),
    P("calibration.overrides", {}, help="FEM config sections merged last into every FEM "
      "config", allowed="a table of FEM sections"),
], title="calibration options ([calibration] / --config)")
DEFAULTS = SCHEMA.defaults()["calibration"]
_ORDER = ("onset.rev_size", "onset.window", "onset.persist", "onset.min_rise",
          "collapse.drop", "collapse.window", "collapse.min_level", "dilatancy_window",
          "moduli.rev_size", "moduli.alpha",
          "internal_length.rule", "internal_length.l0", "internal_length.width_per_length",
          "internal_length.factor", "internal_length.exponent", "internal_length.min",
          "internal_length.max", "internal_length.tol", "internal_length.max_iter")


def validate(cfg: dict) -> dict:
    """Defaults merged and every field checked (ConfigError names it) before any work."""
    cfg = dict(cfg or {})
    over = cfg.pop("overrides", {})    # FEM sections: the FEM's validation checks them
    c = deep_merge(DEFAULTS, cfg, "calibration.")
    c["overrides"] = over
    w = {"calibration": c}
    for key in _ORDER:
        SCHEMA.check(w, "calibration." + key)
    if c["internal_length"]["min"] >= c["internal_length"]["max"]:
        raise ConfigError("calibration.internal_length.min", c["internal_length"]["min"],
                          f"< internal_length.max = {c['internal_length']['max']}")
    if c["internal_length"]["rule"] == "fixed" and not c["internal_length"]["l0"] > 0:
        raise ConfigError("calibration.internal_length.l0", c["internal_length"]["l0"],
                          "> 0 (mm) with rule 'fixed'")
    for key in ("mesh.elements_per_band", "mesh.min_h", "mesh.max_h", "fem.n_steps",
                "fem.grid_spacing", "fem.ranks", "fem.newton_rtol", "fem.top_platen",
                "fem.trigger_fraction"):
        SCHEMA.check(w, "calibration." + key)
    if not isinstance(c["overrides"], dict):
        raise ConfigError("calibration.overrides", c["overrides"], "a table of FEM sections")
    return c


# ---------------------------------------------------------------- 1. where to calibrate


def locate(dem_h5, cfg: dict | None = None) -> dict:
    """Onset, collapse and the compared frame of one DEM run (onset.py)."""
    from common.demh5 import frame_strains, shearing_curves

    c = validate(cfg or {})
    curves = shearing_curves(dem_h5)
    collapse = collapse_strain(curves, c["collapse"]["drop"], c["collapse"]["window"],
                               c["collapse"]["min_level"])
    conc = strain_concentration(dem_h5, c["onset"]["rev_size"], window=c["onset"]["window"])
    on = band_onset(conc["strain"], conc["concentration"], end_strain=collapse,
                    persist=c["onset"]["persist"], min_rise=c["onset"]["min_rise"],
                    ends=conc["strain_end"])
    strains = frame_strains(dem_h5)
    frame = compared_frame(strains, collapse, on.strain)
    out = {"onset": on.to_json(), "collapse_strain": collapse, "compared_frame": frame,
           "compared_strain": strains[frame],
           "concentration": {k: v.tolist() for k, v in conc.items()}}
    if on.strain is None:   # no localisation: calibrate at the peak of the stress ratio
        e = curves["axial_strain"]
        keep = e <= strains[frame]
        R = curves["axial_stress"][keep] / curves["lateral_stress"][keep]
        out["calibration_strain"] = float(e[keep][int(np.argmax(R))])
        out["calibration_point"] = "peak stress ratio (no band onset detected)"
    else:
        out["calibration_strain"] = on.strain
        out["calibration_point"] = "band onset"
    return out


# ---------------------------------------------------------------- 2. the FEM


def fem_config(dem_h5, located: dict, material: dict, ell: float, c: dict,
               band_width: float | None = None) -> dict:
    """The FEM biaxial config of the DEM specimen: W × H of the consolidated frame, p, the
    DEM's platen friction, the axial strain of the compared frame, the trigger (weak corner
    square) `trigger_fraction` of the width. The element size resolves the DEM's band,
    h = `band_width` / elements_per_band within [min_h, max_h] (min_h without a band), and
    is the same for every l, so the loop's width law measures l and not the mesh. Fields
    are written at the compared strain only (the last step): nothing reads the others."""
    from common.demh5 import run_config, specimen_extent

    geo = specimen_extent(dem_h5)
    platen = c["fem"]["top_platen"]
    if platen == "dem":
        platen = str(run_config(dem_h5).get("specimen", {}).get("platens", "rough"))
    m = c["mesh"]
    h = m["min_h"]
    if band_width is not None and np.isfinite(band_width) and band_width > 0:
        h = min(max(band_width / m["elements_per_band"], m["min_h"]), m["max_h"])
    h = min(h, min(geo["width"], geo["height"]) / 4)
    n_steps = int(c["fem"]["n_steps"])
    fem = {"geometry": {"width": round(geo["width"], 6), "height": round(geo["height"], 6),
                        "h": round(h, 6)},
           "material": {**material, "l": float(ell), "p0": geo["pressure"]},
           "trigger": {"size": round(c["fem"]["trigger_fraction"] * geo["width"], 6)},
           "bc": {"top_platen": platen},
           "newton": {"rtol": float(c["fem"]["newton_rtol"])},
           "loading": {"axial_strain": float(max(located["compared_strain"], 0.002)),
                       "n_steps": n_steps},
           "output": {"grid_spacing": float(c["fem"]["grid_spacing"]), "every": n_steps}}
    return deep_merge(fem, c["overrides"], "calibration.overrides.") if c["overrides"] else fem


def run_fem(config: dict, out: Path, ranks: int = 1, log=print) -> Path:
    """`python -m micropolar_fem run biaxial --config out/fem.toml --out out` (under the
    venv's mpirun on up to `ranks` ranks: as many cores as common.cores hands it); a run
    with the same config and a complete fem.h5 is reused. Returns out; RuntimeError with
    the log's tail if the FEM failed to start."""
    from common.cores import CORES
    from common.tomlw import dumps

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    text = dumps(config)
    cfg_path = out / "fem.toml"
    if cfg_path.is_file() and cfg_path.read_text() == text and _fem_complete(out / "fem.h5"):
        log(f"[calibration] reusing {out.name} (same config, complete fem.h5)")
        return out
    atomic_write_text(cfg_path, text)
    cmd = [sys.executable, "-m", "micropolar_fem", "run", "biaxial", "--config",
           str(cfg_path), "--out", str(out), "--quiet"]
    env = dict(os.environ)
    with CORES.take(ranks) as n, (out / "log.txt").open("a") as fh:
        if n > 1:
            cmd = [str(Path(sys.executable).parent / "mpirun"), "-n", str(n)] + cmd
            env["NUMBA_NUM_THREADS"] = "1"
        fh.write("$ " + " ".join(cmd) + "\n")
        fh.flush()
        # its own process group, ended with this process (a killed workflow leaves no FEM)
        code = lifeline.wait(lifeline.spawn(cmd, stdout=fh, stderr=subprocess.STDOUT,
                                            env=env))
    if code == EXIT_PAUSED or code < 0:     # stopped by a signal after its checkpoint
        raise KeyboardInterrupt(f"micropolar_fem stopped ({code}) in {out}")
    if code not in (0, 3) or not (out / "fem.h5").is_file():
        tail = "".join((out / "log.txt").read_text().splitlines(keepends=True)[-12:])
        raise RuntimeError(f"micropolar_fem exited with {code} in {out}:\n{tail}")
    return out


def _fem_complete(path: Path) -> bool:
    import h5py
    if not path.is_file():
        return False
    try:
        with h5py.File(path, "r") as f:
            return str(f.attrs.get("status", "complete")) == "complete" and "steps" in f
    except OSError:
        return False


def fem_band(homog_h5, fem_dir, frame: int | None = None):
    """(DEM band, FEM band, FEM state) of the matched indicator at the DEM frame's strain."""
    from comparison.compare import band_width, matched_states

    dem, fem, _, _ = matched_states(homog_h5, fem_dir, dem_frame=frame)
    bd, _ = band_width(dem)
    bf, _ = band_width(fem)
    return bd, bf, fem


# ---------------------------------------------------------------- 3. the calibration


def calibrate(dem_h5, homog_h5, homog_moduli_h5, out, cfg: dict | None = None,
              located: dict | None = None, log=print, lock=None) -> dict:
    """Run the calibration (module docstring) into `out`; returns the report (also written
    to out/calibration.json), whose `fem_dir` holds the calibrated FEM run. `lock` (a
    context manager) is held around the in-process HDF5 work, not during the FEM runs."""
    lock = lock if lock is not None else threading.Lock()
    with lock:
        return _calibrate(dem_h5, homog_h5, homog_moduli_h5, out, cfg, located, log, lock)


def _calibrate(dem_h5, homog_h5, homog_moduli_h5, out, cfg, located, log, lock) -> dict:
    from common.demh5 import shearing_curves, specimen_extent
    from comparison.fields import read_homog
    from micropolar_fem.config import DEFAULTS as FEM_DEFAULTS
    from micropolar_fem.config import material_names
    from micropolar_fem.ehlers import EhlersParams

    from .material import fit_at_onset

    c = validate(cfg or {})
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    located = located or locate(dem_h5, c)
    frame = int(located["compared_frame"])
    curves = shearing_curves(dem_h5)
    geo = specimen_extent(dem_h5)

    # the DEM's band at the compared frame (matched indicator; the FEM is matched to it)
    from comparison.compare import band_width
    dem_state = read_homog(homog_h5, frame)
    band_dem, no_band = band_width(dem_state)

    # material at onset (l is set below; the material fit does not depend on it)
    base = EhlersParams(**{k: v for k, v in FEM_DEFAULTS["material"].items() if k != "model"})
    prm, fit = fit_at_onset(curves, located["calibration_strain"], located["compared_strain"],
                            geo["pressure"], base.l, base, c["dilatancy_window"])
    mat = {k: v for k, v in prm.as_dict().items() if k in material_names()}

    # Cosserat moduli at the larger REV
    rev = _rev_fields(homog_moduli_h5, frame)
    bands = read_band_pattern(homog_moduli_h5, frame)
    moduli = fit_cosserat_moduli(rev, prm.mu, alpha=c["moduli"]["alpha"],
                                 in_band=band_mask(rev["x"], bands) if bands else None)
    mat["mu_c"] = float(moduli["mu_c"]["value"])

    # internal length
    il = dict(c["internal_length"])
    if band_dem is None and il["rule"] == "inverse":   # nothing to match: the default length
        il["rule"] = "grain_diameter"
        il["fallback"] = f"the DEM shows no band at frame {frame} ({no_band})"
    target = band_dem.width if band_dem is not None else float("nan")
    if il["rule"] == "fixed":
        l0, l0_rule = float(il["l0"]), "given (rule fixed)"
    elif il["rule"] == "grain_diameter":
        l0, l0_rule = il["factor"] * geo["mean_diameter"], "factor x mean grain diameter"
    elif il["l0"] > 0 and il["rule"] == "inverse":
        l0, l0_rule = float(il["l0"]), "given start"
    elif moduli["l_from_B"] is not None:
        l0, l0_rule = float(moduli["l_from_B"]), "sqrt(B / 4 mu) of the fitted couple modulus"
    else:
        l0, l0_rule = target / il["width_per_length"], "w_DEM / width_per_length"
    l0 = float(min(max(l0, il["min"]), il["max"]))
    runs: dict[float, dict] = {}

    def width_of(ell: float) -> float:
        k = len(runs) + 1
        fem_cfg = fem_config(dem_h5, located, mat, ell, c, target)
        lock.release()   # held by the caller: free while the FEM runs
        try:
            d = run_fem(fem_cfg, out / f"fem_{k:02d}", c["fem"]["ranks"], log)
        finally:
            lock.acquire()
        bd, bf, _ = fem_band(homog_h5, d, frame)
        runs[ell] = {"dir": d.name, "band": None if bf is None else _band_summary(bf),
                     "h": fem_cfg["geometry"]["h"]}
        return float(bf.width) if bf is not None else float("nan")

    if il["rule"] == "inverse":
        loop = solve_internal_length(target, width_of, l0, tol=il["tol"],
                                     max_iter=il["max_iter"], exponent=il["exponent"],
                                     bounds=(il["min"], il["max"]), log=log)
    else:
        w = width_of(l0)
        ratio = target / w if w > 0 and np.isfinite(target) else None
        loop = {"l": l0, "width": w, "width_ratio": ratio, "converged": None,
                "stop": f"rule {il['rule']}: one FEM run",
                "iterations": [{"l": l0, "width": w, "width_ratio": ratio}]}
    for it in loop["iterations"]:
        it.update(runs.get(it["l"], {}))
    ell = float(loop["l"])
    mat["l"] = ell
    fem_dir = out / runs[ell]["dir"]
    report = {
        "format_version": "calibration-1",
        "dem_h5": str(dem_h5), "homog_h5": str(homog_h5),
        "homog_moduli_h5": str(homog_moduli_h5),
        "located": {k: v for k, v in located.items() if k != "concentration"},
        "onset_axial_strain": located["onset"]["strain"],
        "calibration_strain": located["calibration_strain"],
        "calibration_point": located["calibration_point"],
        "compared_frame": frame, "compared_strain": located["compared_strain"],
        "collapse_strain": located["collapse_strain"],
        "E": fit["E"], "nu": fit["nu"],
        "phi_deg": fit["phi_fit_deg"], "psi_deg": fit["psi_fit_deg"],
        "phi_target_deg": fit["targets"]["phi"], "psi_target_deg": fit["targets"]["psi"],
        "phi_end_target_deg": fit["targets"]["phi_end"],
        "softening": ("beta_res fitted to the friction at the compared strain"
                      if fit.get("fitted_softening") else
                      "none after onset (beta_res = beta): the DEM curve does not soften"
                      if math.isclose(prm.beta_res, prm.beta) else
                      "the FEM default's softening shape (the fit fell back)"),
        "fit_level": fit["level"], "fit_converged": fit["converged"],
        "mu_c": moduli["mu_c"], "couple_modulus": moduli["couple_modulus"],
        "l_from_couple_modulus": moduli["l_from_B"],
        "c_m": {"value": prm.c_m, "source": "default",
                "why": "couple stress kept elastic in the yield function (c_m = 0)"},
        "internal_length": {"rule": il["rule"], "fallback": il.get("fallback"), "l0": l0,
                            "l0_rule": l0_rule, **loop},
        "dem_band": None if band_dem is None else _band_summary(band_dem),
        "fem_band": runs[ell]["band"],
        "fem_dir": fem_dir.name,
        "fem_h": runs[ell]["h"],
        "material": mat,
        "specimen": geo,
    }
    atomic_write_text(out / "calibration.json", json.dumps(jsonable(report), indent=1))
    return report


def _band_summary(b) -> dict:
    return {"angle_deg": b.angle_deg, "inclination_deg": b.inclination_deg, "width": b.width,
            "sigma_width": b.sigma_width, "centre": list(b.centre)}


def _rev_fields(homog_h5, frame: int) -> dict:
    import h5py
    with h5py.File(homog_h5, "r") as f:
        g = next(f["frames"][k] for k in f["frames"] if int(k) == int(frame))
        return {k: g[k][()] for k in ("x", "T", "eps", "Mbar", "kappa", "valid") if k in g}


def read_band_pattern(homog_h5, frame: int):
    """The bands of the matched indicator in one homog.h5 frame (list, may be empty)."""
    from comparison.compare import MATCHED_INDICATOR, find_bands
    from comparison.fields import read_homog

    pat, _ = find_bands(read_homog(homog_h5, frame), MATCHED_INDICATOR)
    return [] if pat is None else list(pat.bands)
