"""verdict.json: where, and how well, the micropolar continuum reproduces the assembly.

Written at the workflow's output root from the stages' files (docs/workflows.md has the
schema). Per run (`mono`, `poly`: the 2-d runs): the band angles of DEM and FEM and the band-width ratio
DEM/FEM (the matched indicator, comparison.MATCHED_INDICATOR), and per compared quantity
the correlation r of the normalised profiles, the amplitude ratio DEM/FEM, the width ratio
and the centre offset, along the cut normal to each model's own band (`profiles`) and along
the paper's horizontal cut (`profiles_horizontal`). The calibration: its iterations, μc,
B, the onset strain and the calibrated angles. The paper's figures, each judged by one
documented rule (`FIGURE_RULES`): agree | partly | disagree, the metric and why. `targets`
lists the quantitative goals with their values and whether each is met.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from common.h5meta import atomic_write_text

RUN_KEYS = {"mono2d": "mono", "poly2d": "poly"}    # workflow run -> verdict.json key
QUANTITIES = ("eps11", "eps22", "eps12", "phi", "kappa1", "kappa2", "skew_stress", "m1", "m2")
# the quantitative goals of the comparison (mono: the band-normal profiles)
TARGETS = {"r_min": 0.9, "r_quantities": ("eps11", "eps22", "phi", "kappa2"),
           "width_ratio": (0.85, 1.15), "poly_angle_deg": 5.0,
           "amplitude_ratio": (0.67, 1.5), "amplitude_quantities": ("eps11", "eps22", "eps12",
                                                                    "phi")}
FIGURE_RULES = {
    "Fig. 1": "mono DEM band angle within 3° of the paper's 60° (agree), within 7° (partly)",
    "Fig. 2": "the inflated packing reaches its target mean coordination (the paper's "
              "dense, regular contact network) (agree), else partly; the two size "
              "distributions are shown with their coefficients of variation",
    "Fig. 3": "poly DEM band angle within 5° of 45° and frictional dissipation concentrated "
              "in the band (> 2x outside): both (agree), one (partly)",
    "Fig. 5": "homogenised |skew stress| and |couple stress| concentrated in the band "
              "(mean > 1.5x outside): both (agree), one (partly)",
    "Fig. 6": "mono band-normal r >= 0.9 for eps11, eps22, phi, kappa2, width ratio in "
              "0.85-1.15 and amplitude ratios of the strains and phi in 0.67-1.5: all "
              "(agree), at least half (partly)",
}


def _file(inputs, stage, key):
    rec = inputs.get(stage)
    if not rec:
        return None
    p = Path(rec["dir"]) / rec["summary"]["files"][key]
    return p if p.exists() else None


def _json(path):
    return json.loads(Path(path).read_text()) if path is not None else None


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def profile_metrics(quantities: dict) -> dict:
    return {q: {"r": _clean(m.get("correlation")), "amplitude_ratio": _clean(
        m.get("amplitude_ratio")), "width_ratio": _clean(m.get("width_ratio")),
        "centre_offset": _clean(m.get("peak_offset"))}
            for q, m in quantities.items() if q in QUANTITIES}


def run_verdict(metrics: dict | None, cal: dict | None) -> dict:
    """The per-run block of verdict.json."""
    out = {"angle_dem_deg": None, "angle_fem_deg": None, "width_ratio": None,
           "profiles": {}, "profiles_horizontal": {}}
    if metrics:
        nrm = metrics.get("normal") or {}
        ba = nrm.get("band_agreement") or metrics.get("band_agreement") or {}
        out.update(angle_dem_deg=_clean(ba.get("angle_dem_deg")),
                   angle_fem_deg=_clean(ba.get("angle_fem_deg")),
                   width_ratio=_clean(ba.get("width_ratio")),
                   fem_mirrored=nrm.get("fem_mirrored"),
                   axial_strain_dem=metrics["dem"]["axial_strain"],
                   axial_strain_fem=metrics["fem"]["axial_strain"],
                   profiles=profile_metrics(nrm.get("quantities") or {}),
                   profiles_horizontal=profile_metrics(metrics.get("quantities") or {}))
    if cal:
        out["calibration"] = calibration_block(cal)
    return out


def calibration_block(cal: dict) -> dict:
    il = cal["internal_length"]
    return {"iterations": [{"l": i["l"], "width_ratio": i["width_ratio"]}
                           for i in il["iterations"]],
            "internal_length": il["l"], "converged": il["converged"], "stop": il["stop"],
            "mu_c": cal["mu_c"]["value"], "mu_c_source": cal["mu_c"]["source"],
            "couple_modulus": cal["couple_modulus"]["value"]
            if cal["couple_modulus"]["source"] == "fit" else None,
            "couple_modulus_fit": cal["couple_modulus"].get("fit_value"),
            "couple_modulus_r": cal["couple_modulus"].get("r"),
            "onset_axial_strain": cal["onset_axial_strain"],
            "compared_axial_strain": cal["compared_strain"],
            "phi_deg": cal["phi_deg"], "psi_deg": cal["psi_deg"]}


def targets(runs: dict) -> list[dict]:
    """Each quantitative goal: name, value, allowed, met (None: not measurable)."""
    rows = []
    mono, poly = runs.get("mono", {}), runs.get("poly", {})
    for q in TARGETS["r_quantities"]:
        r = (mono.get("profiles", {}).get(q) or {}).get("r")
        rows.append({"name": f"mono band-normal r({q})", "value": r,
                     "allowed": f">= {TARGETS['r_min']}",
                     "met": None if r is None else r >= TARGETS["r_min"]})
    lo, hi = TARGETS["width_ratio"]
    for name, run in (("mono", mono), ("poly", poly)):
        w = run.get("width_ratio")
        rows.append({"name": f"{name} band width ratio DEM/FEM", "value": w,
                     "allowed": f"{lo}-{hi}", "met": None if w is None else lo <= w <= hi})
    a, b = poly.get("angle_dem_deg"), poly.get("angle_fem_deg")
    d = None if a is None or b is None else abs(a - b)
    rows.append({"name": "poly band angle |DEM - FEM| [deg]", "value": d,
                 "allowed": f"<= {TARGETS['poly_angle_deg']}",
                 "met": None if d is None else d <= TARGETS["poly_angle_deg"]})
    lo, hi = TARGETS["amplitude_ratio"]
    for q in TARGETS["amplitude_quantities"]:
        v = (mono.get("profiles", {}).get(q) or {}).get("amplitude_ratio")
        rows.append({"name": f"mono amplitude ratio DEM/FEM {q}", "value": v,
                     "allowed": f"{lo}-{hi}", "met": None if v is None else lo <= v <= hi})
    return rows


def dem_dilatancy_before(dem_h5, strain: float, window: float = 0.01) -> float | None:
    """ψ (deg) of a DEM run over the `window` of axial strain before `strain`."""
    from calibration.material import dilatancy_at
    from common.demh5 import shearing_curves

    try:
        return dilatancy_at(shearing_curves(dem_h5), max(strain - window, 0.0), window)
    except (OSError, KeyError, ValueError):
        return None


def rev_correlations(study_json, quantity: str) -> dict[float, float]:
    """REV size (mean diameters) -> band-normal r of `quantity` in the REV study ({} if
    there is none)."""
    rows = (_json(study_json) or {}).get("rows", [])
    return {float(r["rev_size"]): float(r["correlation"][quantity]) for r in rows
            if r.get("correlation", {}).get(quantity) is not None}


def target_evidence(rows: list[dict], runs: dict, inputs: dict) -> list[dict]:
    """Add to each unmet target the measured reason this model misses it, where one is
    known: the band angles against the continuum's own Roscoe / Arthur / Coulomb angles,
    the dilatancy the FEM keeps from onset against the DEM's before the compared strain
    (normal strains; φ shares their deficit), ε12's share cos 2θ of the shear across bands
    of different angle, the loop's stop, a correlation that the REV study shows reached at
    larger REVs."""
    from functools import cache

    from workflows.figures import band_predictions

    mono, poly = runs.get("mono", {}), runs.get("poly", {})

    @cache      # dem.h5 read once, and only if a normal-strain target is missed
    def late_dilatancy(strain):
        dem = _file(inputs, "dem_mono2d", "dem_h5")
        return dem_dilatancy_before(dem, strain) if dem and strain else None

    for t in rows:
        if t["met"] is not False:
            continue
        name, ev = t["name"], None
        if name.startswith("poly band angle"):
            c = poly.get("calibration", {})
            phi, psi = c.get("phi_deg"), c.get("psi_deg")
            if phi is not None and psi is not None:
                pred = band_predictions(phi, psi)
                angles = {"Roscoe": pred["roscoe"], "Arthur": pred["arthur"],
                          "Coulomb": pred["mohr_coulomb"]}
                a, b = poly["angle_dem_deg"], poly["angle_fem_deg"]
                near_fem, near_dem = (min(angles, key=lambda k, x=x: abs(angles[k] - x))
                                      for x in (b, a))
                ev = (f"the FEM band ({b:.1f}°) lies nearest {near_fem}'s angle of its own "
                      f"φ = {phi:.1f}°, ψ = {psi:.1f}° ("
                      + ", ".join(f"{k} {v:.1f}°" for k, v in angles.items())
                      + f"); the DEM's ({a:.1f}°) nearest {near_dem}'s")
        elif "band width ratio" in name:
            run = mono if name.startswith("mono") else poly
            c = run.get("calibration", {})
            ev = (f"the internal-length loop stopped ({c.get('stop')}) at l = "
                  f"{_num(c.get('internal_length'))} mm after "
                  f"{len(c.get('iterations') or [])} FEM runs")
        elif name.split()[-1] in ("eps11", "eps22") and name.startswith("mono amplitude"):
            c = mono.get("calibration", {})
            psi_on = c.get("psi_deg")
            late = late_dilatancy(c.get("compared_axial_strain"))
            if psi_on is not None and late is not None:
                ev = (f"the FEM keeps the dilatancy of the onset (ψ = {psi_on:.1f}°) to the "
                      f"compared strain; the DEM's is {late:.1f}° over the 1 % before it")
        elif name.startswith("mono band-normal r("):
            q = name[len("mono band-normal r("):-1]
            sizes = rev_correlations(_file(inputs, "revstudy_mono2d", "study"), q)
            larger = {k: v for k, v in sizes.items() if k > 1.0}
            if larger and max(larger.values()) >= TARGETS["r_min"]:
                ev = (f"at the REV of one diameter the homogenised {q} carries grain-scale "
                      f"scatter: r = " + ", ".join(f"{v:.2f} at {k:g} d̄"
                                                  for k, v in sorted(sizes.items()))
                      + " (REV study)")
        elif name == "mono amplitude ratio DEM/FEM phi":
            prof = mono.get("profiles", {})
            normal = [(prof.get(k) or {}).get("amplitude_ratio") for k in ("eps11", "eps22")]
            if None not in normal and (prof.get("phi") or {}).get("r") is not None:
                ev = (f"the same deficit as the normal strains' (ε11 {normal[0]:.2f}, ε22 "
                      f"{normal[1]:.2f}) with the same profile (r = {prof['phi']['r']:.2f}): "
                      "the FEM band carries more of the deformation at the compared strain, "
                      "not more rotation per shear")
        elif name == "mono amplitude ratio DEM/FEM eps12":
            a, b = mono.get("angle_dem_deg"), mono.get("angle_fem_deg")
            if a is not None and b is not None and abs(math.cos(math.radians(2 * b))) > 1e-3:
                k = math.cos(math.radians(2 * a)) / math.cos(math.radians(2 * b))
                ev = (f"ε12 = (γ/2) cos 2θ across a band at θ: the two band angles alone give "
                      f"a ratio {abs(k):.2f}")
        if ev:
            t["evidence"] = ev
    return rows


def _num(v) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def _grade(score: float) -> str:
    return "agree" if score >= 1.0 else "partly" if score >= 0.5 else "disagree"


def band_concentration(homog_h5, frame=None) -> dict:
    """Mean |skew stress|, |couple stress| and dissipation density inside the band (within
    one FWHM of a detected band's centre line) over the mean outside, over the REVs at
    least two REV radii from the specimen's edge."""
    from calibration.api import read_band_pattern
    from calibration.moduli import band_mask
    from comparison.fields import read_homog

    st = read_homog(homog_h5, frame)
    frame = st.meta["frame"]
    bands = read_band_pattern(homog_h5, frame)
    if not bands:
        return {}
    m = band_mask(st.points, bands)
    # REVs nearer the specimen's edge than two REV radii hold membrane grains: left out
    lo, hi = st.points.min(0), st.points.max(0)
    edge = 2.0 * float(st.meta.get("rev_radius") or 0.0)
    interior = np.all((st.points > lo + edge) & (st.points < hi - edge), axis=1)
    T, M = st.fields["T"], st.fields["M"]
    vals = {"skew_stress": np.abs(0.5 * (T[:, 0, 1] - T[:, 1, 0])),
            "couple_stress": np.linalg.norm(M.reshape(len(M), -1), axis=1)}
    if "dissipation" in st.fields:
        vals["dissipation"] = np.abs(st.fields["dissipation"])
    out = {}
    for k, v in vals.items():
        inside, outside = np.nanmean(v[m & interior]), np.nanmean(v[~m & interior])
        out[k] = float(inside / outside) if outside > 0 else None
    return out


def figure_verdicts(inputs: dict, runs: dict) -> list[dict]:
    import h5py

    figs = []
    a = runs.get("mono", {}).get("angle_dem_deg")
    if a is None:
        figs.append({"figure": "Fig. 1", "verdict": "disagree", "metric": "no DEM band",
                     "why": "the homogenised mono DEM shows no band at the compared frame"})
    else:
        d = abs(a - 60.0)
        figs.append({"figure": "Fig. 1", "verdict": "agree" if d <= 3 else "partly" if d <= 7
                     else "disagree", "metric": f"mono band angle {a:.1f}° (paper 60°)",
                     "why": "a hexagonal lattice slips along its 60° rows" if d <= 3 else
                     f"{d:.1f}° from the lattice's 60° rows"})
    poly = _file(inputs, "dem_poly2d", "dem_h5")
    try:
        with h5py.File(poly, "r") as f:
            d0, d1 = f["history/packing_d_drawn"][()], f["history/packing_d_final"][()]
            pk = json.loads(f.attrs.get("packing", "{}"))
            target = json.loads(f.attrs.get("config", "{}")).get("packing", {}).get(
                "target_coordination")
        cv0, cv1 = float(d0.std() / d0.mean()), float(d1.std() / d1.mean())
        z = pk.get("coordination")
        reached = z is not None and target is not None and z >= target
        figs.append({"figure": "Fig. 2", "verdict": "agree" if reached else "partly",
                     "metric": f"coefficient of variation of the diameters {cv0:.3f} drawn, "
                               f"{cv1:.3f} inflated; mean coordination {_num(z)} (target "
                               f"{_num(target)})",
                     "why": "the paper shows the two distributions and asks of the packing a "
                            "dense, regular contact network; "
                     + ("the inflation reached its target coordination" if reached else
                        "the inflation stopped below its target coordination")})
    except (OSError, KeyError, TypeError, ValueError) as err:
        figs.append({"figure": "Fig. 2", "verdict": "disagree", "metric": "n/a",
                     "why": f"no size distributions in dem.h5 ({err})"})
    pa = runs.get("poly", {}).get("angle_dem_deg")
    conc = band_concentration(_file(inputs, "homog_poly2d", "homog_h5")) if _file(
        inputs, "homog_poly2d", "homog_h5") else {}
    ok_angle = pa is not None and abs(pa - 45.0) <= 5.0
    ok_diss = (conc.get("dissipation") or 0) > 2.0
    figs.append({"figure": "Fig. 3", "verdict": _grade((ok_angle + ok_diss) / 2),
                 "metric": (f"poly band angle {pa:.1f}° (paper → 45°)" if pa is not None
                            else "no poly band") + (
                     f", dissipation in band {conc['dissipation']:.2f}x outside"
                     if conc.get("dissipation") else ""),
                 "why": "; ".join(filter(None, (
                     "angle near 45°" if ok_angle else "angle not within 5° of 45°",
                     "dissipation concentrates in the band" if ok_diss else
                     "dissipation not concentrated (> 2x) in the band")))})
    h = _file(inputs, "homog_mono2d", "homog_h5")
    conc = band_concentration(h) if h else {}
    ok = [(conc.get(k) or 0) > 1.5 for k in ("skew_stress", "couple_stress")]
    figs.append({"figure": "Fig. 5", "verdict": _grade(sum(ok) / 2),
                 "metric": ", ".join(f"{k.replace('_', ' ')} in band {conc[k]:.2f}x outside"
                                     for k in ("skew_stress", "couple_stress") if conc.get(k))
                 or "no band",
                 "why": "skew and couple stresses concentrate in the shear band" if all(ok)
                 else "not every micropolar quantity concentrates in the band (> 1.5x)"})
    tg = [t for t in targets(runs) if t["name"].startswith("mono")]
    met = [t["met"] for t in tg if t["met"] is not None]
    score = (sum(met) / len(tg)) if tg else 0.0
    failed = [t["name"] for t in tg if t["met"] is False]
    figs.append({"figure": "Fig. 6", "verdict": _grade(score),
                 "metric": f"{sum(met)} of {len(tg)} mono targets met",
                 "why": "every target met" if not failed else "not met: " + ", ".join(failed)})
    return figs


def write_verdict(out: Path, inputs: dict) -> dict:
    """Build verdict.json from the stage records and write it to OUT/verdict.json."""
    runs = {}
    for run, key in RUN_KEYS.items():
        runs[key] = run_verdict(_json(_file(inputs, f"compare_{run}", "metrics")),
                                _json(_file(inputs, f"calibrate_{run}", "calibration")))
    cal = runs["mono"].get("calibration", {})
    v = {"format_version": "verdict-1", "runs": runs, "calibration": cal,
         "targets": target_evidence(targets(runs), runs, inputs),
         "figures": figure_verdicts(inputs, runs),
         "rules": FIGURE_RULES}
    atomic_write_text(Path(out) / "verdict.json", json.dumps(v, indent=1))
    return v
