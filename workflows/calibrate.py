"""The FEM material from the DEM's curves (docs/design.md §8 [decision]: both models describe the
same material).

- DEM curves: /history of dem.h5 (compression positive), shearing stage only (history
  `stage` = 1), strains re-zeroed at the start of shearing; the lateral strain of the 2-d
  plane-strain specimen is ε_lat = ε_v − ε_ax. A collapse (the deviator losing > 30 % of
  its maximum between two history rows, `truncate_at_collapse`) ends the fitted curve.
- Elastic constants, peak friction angle φ_p (sin φ = (R − 1)/(R + 1), R = σ_ax/σ_lat at
  the peak) and dilatancy angle ψ (sin ψ = −dε_v/(2 dε_ax − dε_v) at the end of the test):
  `micropolar_fem.calibration.fit_ehlers_to_curves` fits λ, μ from the initial
  slope and lateral strain, β and ψ2 by integrating the Ehlers model's own plane-strain path
  until it reproduces φ_p and ψ; the other Ehlers parameters keep their defaults.
- the hardening/softening law (β0/β, β_res/β, ξ_h, ξ_s) is the FEM biaxial default's
  (the FEM biaxial test's, tuned to localise) unless `fit_softening`; the element size and the trigger
  square follow the specimen's width (`localisation_scaled`).
- internal length l (`internal_length`): rule "band_width" (default) sets l so that the
  FEM's band is as wide as the DEM's: l = w_DEM / `band_width_per_length`, w_DEM the FWHM of
  the DEM's dominant band measured by comparison's detector on the homogenised rotation
  (the width that the compare stage reports), the ratio w_FEM / l measured on the FEM of the
  DEM-sized specimen; the element size follows l
  (h = `h_per_length` × l, not below `min_h`). Rule "grain_diameter" (the old one, and the
  fallback when the DEM has no band): l = `internal_length_factor` × the mean grain diameter.
- FEM top platen (`top_platen`): "dem" (default) = the DEM scene's `specimen.platens`
  (rough: the DEM's platens carry friction, and the FEM's smooth default lets the upper
  block slide off along one wide band, which the DEM specimen cannot do), or rough/smooth.
- specimen W × H from the consolidated DEM specimen (particle extent, in mm) = the first
  frame whose `stage` attribute is "shearing" (`consolidated_frame`; frame 0 is the
  as-packed state before consolidation), p from the DEM config; the FEM axial strain range
  is the DEM's (at most 10 %).
"""

from __future__ import annotations

import json
import math

import h5py
import numpy as np

from common.schema import Param, Schema

INTERNAL_LENGTH_RULES = ("band_width", "grain_diameter")
TOP_PLATENS = ("dem", "rough", "smooth")
# The calibrate stage's options (paper.py merges a user's overrides on them: an unknown key is
# a ConfigError). band_width_per_length: FWHM of the FEM's accumulated plastic strain (the
# compare stage's detector) per internal length, measured on the quick DEM specimen with
# rough platens and h = 0.5 mm: l = 0.25 mm -> 3.74 mm (15.0 l), l = 0.35 mm -> 3.98 mm
# (11.4 l); docs/workflows.md has the table. h_per_length = 2: micropolar_fem's band width
# is mesh-objective to 1.4 % at h = 2 l (l = 1 mm; h = 2, 1.5, 1 mm).
CALIBRATION_SCHEMA = Schema("calibrate", [
    Param("calibrate.quick", True, help="the FEM's quick mesh and load steps (set by the "
          "workflow size: false for full)"),
    Param("calibrate.fit_softening", False, help="also fit the hardening/softening law "
          "(β0/β, β_res/β, ξ_h, ξ_s) instead of the FEM biaxial default's"),
    Param("calibrate.internal_length", "band_width", choices=INTERNAL_LENGTH_RULES,
          help="rule for l: \"band_width\" (the FEM band as wide as the DEM's) or "
               "\"grain_diameter\" (l = internal_length_factor x mean diameter)"),
    Param("calibrate.internal_length_factor", 1.0, "", "l per mean grain diameter "
          "(grain_diameter rule, and the fallback when the DEM has no band)", lo=0, hi=100.0,
          lo_open=True),
    Param("calibrate.band_width_per_length", 12.0, "", "FEM band width (FWHM) per internal "
          "length: l = w_DEM / this", lo=0, hi=1e3, lo_open=True),
    Param("calibrate.h_per_length", 2.0, "", "FEM element size per internal length", lo=0,
          hi=10.0, lo_open=True),
    Param("calibrate.min_h", 0.5, "mm", "smallest FEM element size (bounds the cost)", lo=0,
          hi=1e3, lo_open=True),
    Param("calibrate.top_platen", "dem", choices=TOP_PLATENS,
          help="FEM top platen: \"dem\" (the DEM scene's specimen.platens), \"rough\" or "
               "\"smooth\""),
    Param("calibrate.fem", {}, help="further micropolar_fem config overrides (TOML tables), "
          "merged last", allowed="micropolar_fem config keys"),
], title="python -m workflows run paper --set calibrate.KEY=VALUE")
CALIBRATION_DEFAULTS = CALIBRATION_SCHEMA.defaults()["calibrate"]


def validate_calibration(cfg: dict) -> None:
    """Every calibrate option checked before any work (ConfigError names the field)."""
    c = {"calibrate": {**CALIBRATION_DEFAULTS, **cfg}}
    for name in ("internal_length", "top_platen", "internal_length_factor",
                 "band_width_per_length", "h_per_length", "min_h", "fit_softening"):
        CALIBRATION_SCHEMA.check(c, "calibrate." + name)


def mesh_size_for_length(ell: float, h_per_length: float, min_h: float, max_h: float) -> float:
    """Element size for internal length l: h_per_length × l, within [min_h, max_h] (min_h
    bounds the cost; max_h is the specimen-scaled size of the grain-diameter rule)."""
    return float(min(max(h_per_length * ell, min_h), max_h))


def dem_band(homog_h5, indicator: str = "rotation", seed: int = 0) -> tuple[dict | None, str]:
    """The DEM's dominant band (comparison's detector on the last homogenised frame, as the
    compare stage measures it), or (None, why not)."""
    from comparison.compare import find_bands
    from comparison.fields import read_homog

    pat, why = find_bands(read_homog(homog_h5), indicator, seed=seed)
    if pat is None:
        return None, why or "no band"
    b = pat.dominant
    return {"kind": pat.kind, "angle_deg": b.angle_deg, "width": b.width,
            "sigma_width": b.sigma_width, "inclination_deg": b.inclination_deg}, ""


def dem_platens(dem_h5) -> str:
    """The DEM scene's platen friction (`specimen.platens`; older dem.h5 files without the
    key had friction at both platens: rough)."""
    with h5py.File(dem_h5, "r") as f:
        cfg = json.loads(f.attrs.get("config", "{}"))
    return str(cfg.get("specimen", {}).get("platens", "rough"))


def consolidated_frame(dem_h5) -> int:
    """Number of the consolidated frame: the first whose `stage` attribute is "shearing"
    (frame 0 is written before consolidation). The homogenisation reference and the FEM
    specimen are taken there."""
    with h5py.File(dem_h5, "r") as f:
        for name in sorted(f["frames"], key=int):
            if f["frames"][name].attrs.get("stage", "") == "shearing":
                return int(name)
    raise ValueError(f"{dem_h5}: no frame with stage 'shearing' (consolidation unfinished?)")


def _frame(f, number: int):
    return f["frames"][next(k for k in f["frames"] if int(k) == number)]


def dem_curves(dem_h5) -> dict:
    """Shearing-stage curves of a dem.h5 (compression positive, re-zeroed at the
    consolidated frame)."""
    n0 = consolidated_frame(dem_h5)
    with h5py.File(dem_h5, "r") as f:
        h = f["history"]
        e1 = h["axial_strain"][()]
        sa, sl = h["axial_stress"][()], h["lateral_stress"][()]
        ev = h["volumetric_strain"][()]
        st = h["stage"][()] if "stage" in h else np.ones_like(e1)
        t0 = float(_frame(f, n0).attrs.get("t", -np.inf)) if "t" in h else -np.inf
        t = h["t"][()] if "t" in h else np.zeros_like(e1)
    # the shearing stage, from the consolidated frame on (history rows at its time or later)
    sel = (st >= 1) & (t >= t0 - 1e-9 * max(abs(t0), 1.0))
    if sel.sum() < 5:
        sel = np.ones_like(e1, bool)
    e1, sa, sl, ev = e1[sel], sa[sel], sl[sel], ev[sel]
    e1, ev = e1 - e1[0], ev - ev[0]
    return {"axial_strain": e1, "axial_stress": sa, "lateral_stress": sl,
            "volumetric_strain": ev, "lateral_strain": ev - e1}


def truncate_at_collapse(c: dict, drop: float = 0.3) -> tuple[dict, float | None]:
    """The curves up to a collapse: the first sample where the deviator σ_ax − σ_lat falls
    by more than `drop` × its running maximum in one history row (a quasi-static specimen
    cannot lose a third of its strength between two rows: the quick mono DEM run drops from
    R = 3.40 to 1.16 at ε_ax = 9.0 %, a DEM event, not material softening). Returns the
    curves and the strain of the first dropped row (None if none)."""
    q = c["axial_stress"] - c["lateral_stress"]
    qmax = np.maximum.accumulate(np.maximum(q, 0.0))
    jump = np.flatnonzero(q[1:] - q[:-1] < -drop * qmax[:-1]) + 1
    if jump.size == 0 or jump[0] < 5:
        return c, None
    k = int(jump[0])
    return {key: v[:k] for key, v in c.items()}, float(c["axial_strain"][k])


def friction_dilatancy(e1, sa, sl, ev) -> tuple[float, float]:
    """(φ_peak, ψ) in degrees from compression-positive curves."""
    from micropolar_fem.calibration import dilatancy_angle, peak_friction_angle
    R = np.asarray(sa) / np.where(np.abs(sl) > 0, sl, np.nan)
    R = R[np.isfinite(R)]
    return peak_friction_angle(R), dilatancy_angle(e1, ev, "biaxial")


def specimen_geometry(dem_h5) -> dict:
    """W × H (particle extent) of the consolidated frame, mean diameter, pressure."""
    n0 = consolidated_frame(dem_h5)
    with h5py.File(dem_h5, "r") as f:
        r = f["particles/radius"][()]
        x = _frame(f, n0)["x"][()]
        cfg = json.loads(f.attrs.get("config", "{}"))
    lo, hi = (x[:, :2] - r[:, None]).min(0), (x[:, :2] + r[:, None]).max(0)
    p = float(cfg.get("loading", {}).get("pressure", 20.0))
    return {"width": float(hi[0] - lo[0]), "height": float(hi[1] - lo[1]),
            "mean_diameter": float(2 * r.mean()), "pressure": p, "frame": n0}


def closed_form_fit(c: dict, R: np.ndarray, p: float, ell: float, base=None):
    """Fallback: E, ν from the first 30 % of the deviator's rise (plane strain:
    −dε_lat/dε_ax = ν/(1 − ν), dq/dε_ax = E/(1 − ν²)), β from the triaxial closed form of
    the cone's friction angle, the rest the Ehlers defaults (no fit of ψ)."""
    from micropolar_fem.calibration import dilatancy_angle, peak_friction_angle
    from micropolar_fem.ehlers import EhlersParams, beta_for_friction_angle, default_sand

    base = base or default_sand()
    e1, q = c["axial_strain"], p * (R - 1.0)
    ipk = int(np.argmax(q))
    sel = np.flatnonzero(q[: ipk + 1] <= 0.3 * q[ipk])
    sel = sel if sel.size >= 2 else np.arange(min(4, e1.size))
    slope = float(np.polyfit(e1[sel], q[sel], 1)[0])
    dnu = -float(np.polyfit(e1[sel], c["lateral_strain"][sel], 1)[0])
    nu = min(max(dnu / (1.0 + dnu), 0.0), 0.49)
    E = slope * (1.0 - nu**2)
    phi, psi = peak_friction_angle(R), dilatancy_angle(e1, c["volumetric_strain"], "biaxial")
    b = beta_for_friction_angle(phi, base.alpha, base.gamma, base.m)
    kw = base.as_dict()
    mu = E / (2 * (1 + nu))
    kw.update(lam=E * nu / ((1 + nu) * (1 - 2 * nu)), mu=mu, mu_c=base.mu_c / base.mu * mu,
              l=ell, p0=p, beta=b, beta0=base.beta0 / base.beta * b,
              beta_res=base.beta_res / base.beta * b)
    prm = EhlersParams(**kw)
    prm.validate()
    return prm, {"E": E, "nu": nu, "phi_target_deg": phi, "psi_target_deg": psi,
                 "phi_fit_deg": None, "psi_fit_deg": None}


def fem_biaxial_base():
    """The FEM biaxial test's own default material (micropolar_fem.config.DEFAULTS: fem-
    material's default_sand with the FEM biaxial test's softening law, tuned so that the FEM localises
    under displacement control). The fit starts from it and, unless `fit_softening`, keeps
    its hardening/softening shape (β0/β, β_res/β, ξ_h, ξ_s): the quick DEM curves harden up
    to their end (peak at 8.9 %), and fitting ξ_h to that puts the FEM's peak at the end of
    the test, where no band can form."""
    from micropolar_fem.config import DEFAULTS
    from micropolar_fem.ehlers import EhlersParams

    return EhlersParams(**{k: v for k, v in DEFAULTS["material"].items() if k != "model"})


def localisation_scaled(width: float, quick: bool) -> dict:
    """Element size and trigger zone of the FEM biaxial defaults (the FEM biaxial test's, tuned on its
    40.5 mm wide specimen: quick h = 2 mm, trigger square 8 mm) scaled to the DEM specimen's
    width, so the FEM sees the same number of elements across and the same relative weak
    zone (unscaled, the quick DEM specimen, 20.2 mm, had 10 elements across and a trigger
    40 % of its width)."""
    from micropolar_fem.config import DEFAULTS, QUICK

    s = width / DEFAULTS["geometry"]["width"]
    h = (QUICK if quick else DEFAULTS)["geometry"]["h"]
    return {"geometry": {"h": round(h * s, 6)},
            "trigger": {"size": round(DEFAULTS["trigger"]["size"] * s, 6)}}


def internal_length_and_mesh(cfg: dict, geo: dict, homog_h5=None) -> dict:
    """l, h and how they were chosen (module docstring: rule "band_width" with the DEM's
    band from homog.h5, else or as its fallback "grain_diameter")."""
    h_scaled = localisation_scaled(geo["width"], bool(cfg["quick"]))["geometry"]["h"]
    band, why = None, ""
    if cfg["internal_length"] == "band_width":
        band, why = (dem_band(homog_h5) if homog_h5 is not None
                     else (None, "no homogenised DEM fields given"))
    if band is not None:
        # l = w / (w_FEM / l), the ratio measured on the FEM of this specimen (the rough-platen
        # X; micropolar_fem.band's own law is for the smooth-platen single band)
        ell = float(band["width"]) / float(cfg["band_width_per_length"])
        return {"internal_length": ell, "internal_length_rule": "band_width",
                "h": mesh_size_for_length(ell, cfg["h_per_length"], cfg["min_h"], h_scaled),
                "dem_band_width": band["width"], "dem_band_sigma_width": band["sigma_width"],
                "dem_band_angle_deg": band["angle_deg"], "dem_band_kind": band["kind"]}
    rule = "grain_diameter" + (f" (fallback: {why})" if why else "")
    return {"internal_length": cfg["internal_length_factor"] * geo["mean_diameter"],
            "internal_length_rule": rule, "h": h_scaled, "dem_band_width": None}


def calibrate_fem(dem_h5, cfg: dict, homog_h5=None) -> tuple[dict, dict]:
    """(FEM config dict for `micropolar_fem run biaxial --config`, calibration report);
    `homog_h5` (the homogenised DEM) for the internal length rule "band_width"."""
    from micropolar_fem.calibration import fit_ehlers_to_curves
    from micropolar_fem.config import material_names

    cfg = {**CALIBRATION_DEFAULTS, **cfg}
    validate_calibration(cfg)
    full = dem_curves(dem_h5)
    c, collapse = truncate_at_collapse(full)
    geo = specimen_geometry(dem_h5)
    p = geo["pressure"]
    R = c["axial_stress"] / c["lateral_stress"]
    length = internal_length_and_mesh(cfg, geo, homog_h5)
    ell = length["internal_length"]
    fit_error = None
    base = fem_biaxial_base()
    try:
        prm, rep = fit_ehlers_to_curves(c["axial_strain"], R, c["volumetric_strain"], p,
                                        kind="biaxial", lateral_strain=c["lateral_strain"],
                                        internal_length=ell, base=base,
                                        fit_softening=cfg["fit_softening"])
    except (RuntimeError, ValueError, FloatingPointError, np.linalg.LinAlgError) as err:
        # the fit integrates the model's own biaxial path and falls back within itself (to
        # the base hardening shape, then to no softening); only if every level failed, the
        # closed forms: elasticity from the initial slope, beta from the triaxial cone angle
        fit_error = f"{type(err).__name__}: {err}"
        prm, rep = closed_form_fit(c, R, p, ell, base)
        rep.update(level="closed form", fitted=["lam", "mu", "mu_c", "beta", "beta0",
                                                "beta_res"], attempts=[], converged=False)
    rep["fit_error"] = fit_error
    mat = {k: v for k, v in prm.as_dict().items() if k in material_names()}
    fem = {"geometry": {"width": round(geo["width"], 6), "height": round(geo["height"], 6)},
           "material": mat,
           # the DEM test's whole strain range (also past a collapse: the DEM frames that
           # comparison reads are there)
           "loading": {"axial_strain": float(min(max(full["axial_strain"][-1], 0.005), 0.10))}}
    fem["geometry"]["h"] = round(length["h"], 6)
    fem["trigger"] = localisation_scaled(geo["width"], bool(cfg["quick"]))["trigger"]
    platen = dem_platens(dem_h5) if cfg["top_platen"] == "dem" else cfg["top_platen"]
    fem["bc"] = {"top_platen": platen}
    over = cfg.get("fem", {})
    for sec, vals in over.items():
        fem.setdefault(sec, {}).update(vals)
    # the quick/tiny mesh size must leave 4 elements across the specimen (FEM validation)
    if "h" in fem["geometry"]:
        fem["geometry"]["h"] = min(fem["geometry"]["h"],
                                   min(geo["width"], geo["height"]) / 4)
    report = {"method": f"fit_ehlers_to_curves, level {rep['level']}" if fit_error is None
              else "closed-form fallback (" + fit_error + ")",
              "level": rep["level"], "fitted": rep["fitted"], "converged": rep["converged"],
              "attempts": rep["attempts"], "collapse_strain": collapse,
              "softening_law": ("fitted (beta_res, xi_h)" if rep.get("fitted_softening")
                                or rep.get("fitted_peak_strain") else
                                "micropolar_fem biaxial defaults (beta0/beta, beta_res/beta, "
                                "xi_h, xi_s)"),
              "fem_h": fem["geometry"].get("h"), "trigger_size": fem["trigger"]["size"],
              "fem_h_per_l": fem["geometry"].get("h", float("nan")) / ell if ell > 0 else None,
              "top_platen": fem["bc"]["top_platen"],
              **{k: v for k, v in length.items() if k not in ("h", "internal_length")},
              "band_width_per_length": (cfg["band_width_per_length"]
                                        if length["internal_length_rule"] == "band_width"
                                        else None),
              "E": rep["E"], "nu": rep["nu"], "phi_peak_dem_deg": rep["phi_target_deg"],
              "psi_dem_deg": rep["psi_target_deg"], "phi_peak_fit_deg": rep["phi_fit_deg"],
              "psi_fit_deg": rep["psi_fit_deg"], "fit_error": fit_error, "internal_length": ell,
              "pressure": p, **{f"specimen_{k}": v for k, v in geo.items()},
              "material": mat}
    if not all(math.isfinite(float(v)) for v in mat.values()):
        raise ValueError(f"calibration produced a non-finite parameter: {mat}")
    return fem, report
