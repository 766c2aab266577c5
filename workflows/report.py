"""report.html: one self-contained page (figures embedded as base64 PNG) that opens with the
verdict, then the numbers behind it, then the paper's figures.

Sections: verdict (one row per paper figure: reproduced?, the number, the verdict and why;
the quantitative targets); each run's band angles, width ratio and profile metrics along
the band normals and the paper's horizontal cut; the calibration (every parameter with its
unit and source, the internal-length iterations); the figures; the stages' wall times.
Metrics are tables with units; benchmark results live in docs/performance.md.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from common.h5meta import atomic_write_text, code_version

ROOT = Path(__file__).resolve().parent.parent

# every figure the report promises: (id, caption)
FIGURES = (
    ("fig1", "Fig. 1: 2-d monodisperse packing, particle rotations at the compared frame"),
    ("fig2", "Fig. 2: polydisperse particle-size distributions before and after inflation"),
    ("fig3_rotation", "Fig. 3: 2-d polydisperse packing, rotations at the compared frame"),
    ("fig3_dissipation", "Fig. 3: 2-d polydisperse packing, dissipated frictional energy"),
    ("fig5", "Fig. 5: homogenised fields of the 2-d monodisperse packing (compared frame)"),
    ("fig6_normal", "Fig. 6, mono: cuts normal to each model's own band (s = 0 on each "
                    "centre line; the FEM mirrored if it chose the other conjugate)"),
    ("fig6", "Fig. 6, mono: the paper's horizontal cut through the DEM band"),
    ("fig6_poly", "Fig. 6 for the polydisperse run: cuts normal to each model's own band"),
    ("dissipation", "Dissipation maps: DEM frictional work density (homogenised) and FEM "
                    "plastic dissipation, mono, compared state"),
    ("onset", "Band onset and collapse: strain concentration over a 0.5 % window and stress ratio"),
    ("rev_study", "REV-size study on the compared mono frame: fitted moduli and correlations"),
    ("stress_strain", "Stress-strain and volumetric curves of the DEM runs and their FEMs"),
    ("band_angles", "Band angles against the Mohr-Coulomb / Roscoe / Arthur predictions"),
    ("fig_fem", "FEM fields (mono, calibrated, compared state)"),
    ("check3d", "3-d monodisperse plane-strain check: rotations about e3"),
)
QUANTITY_UNITS = {"eps11": "-", "eps22": "-", "eps12": "-", "phi": "rad", "kappa1": "1/mm",
                  "kappa2": "1/mm", "skew_stress": "N/mm²", "m1": "N/mm", "m2": "N/mm"}


def _img(path: Path) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return f'<img src="data:image/png;base64,{data}" style="max-width:100%">'


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list | tuple):
        return ", ".join(_fmt(x) for x in v)
    return html.escape(str(v))


def _table(rows: list[dict], cols: list[str] | None = None) -> str:
    if not rows:
        return "<p><i>none</i></p>"
    cols = cols or list(rows[0])
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(r.get(c))}</td>" for c in cols) + "</tr>"
                   for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _file(inputs, stage, key):
    rec = inputs.get(stage)
    if not rec or key not in rec["summary"].get("files", {}):
        return None
    p = Path(rec["dir"]) / rec["summary"]["files"][key]
    return p if p.exists() else None


def make_figures(inputs: dict, figdir: Path) -> dict:
    """Render every figure it can; {id: path or the reason it is missing}."""
    from dem.plot import plot_frame, plot_size_distribution

    from .figures import (
        plot_band_angles,
        plot_dissipation_maps,
        plot_onset,
        plot_stress_strain,
    )
    figdir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, Path | str] = {}

    def attempt(key, fn):
        try:
            figs[key] = Path(fn())
        except Exception as err:  # noqa: BLE001 - a missing figure is listed, not fatal
            figs[key] = f"not produced: {type(err).__name__}: {err}"

    def frame(run):
        return int(inputs[f"locate_{run}"]["summary"]["compared_frame"])

    def existing(path, why):
        if path is None or not Path(path).is_file():
            raise FileNotFoundError(why)
        return path

    mono, poly = _file(inputs, "dem_mono2d", "dem_h5"), _file(inputs, "dem_poly2d", "dem_h5")
    m3d = _file(inputs, "dem_mono3d", "dem_h5")
    attempt("fig1", lambda: plot_frame(mono, figdir / "fig1.png", frame("mono2d"), "rotation"))
    attempt("fig2", lambda: plot_size_distribution(poly, figdir / "fig2.png"))
    attempt("fig3_rotation", lambda: plot_frame(poly, figdir / "fig3_rot.png",
                                                frame("poly2d"), "rotation"))
    attempt("fig3_dissipation", lambda: plot_frame(poly, figdir / "fig3_diss.png",
                                                   frame("poly2d"), "dissipation"))

    def fig5():
        from homogenisation.plot import plot_maps
        return plot_maps(_file(inputs, "homog_mono2d", "homog_h5"),
                         ["skew_stress", "couple_stress", "eps_dev", "curvature"],
                         out=figdir / "fig5.png")
    attempt("fig5", fig5)
    attempt("fig6", lambda: existing(_file(inputs, "compare_mono2d", "figure"),
                                     "compare stage has no figure"))
    attempt("fig6_normal", lambda: existing(_file(inputs, "compare_mono2d", "figure_normal"),
                                            "no own-band cuts (a model without a band)"))
    attempt("fig6_poly", lambda: existing(_file(inputs, "compare_poly2d", "figure_normal"),
                                          "no own-band cuts (a model without a band)"))
    fem_mono = _file(inputs, "calibrate_mono2d", "fem_h5")
    attempt("dissipation", lambda: plot_dissipation_maps(
        figdir / "dissipation.png", _file(inputs, "homog_mono2d", "homog_h5"), fem_mono))
    attempt("onset", lambda: plot_onset(figdir / "onset.png", {
        run: (_file(inputs, f"dem_{run}", "dem_h5"), _file(inputs, f"locate_{run}", "located"))
        for run in ("mono2d", "poly2d")}))
    attempt("rev_study", lambda: existing(_file(inputs, "revstudy_mono2d", "figure"),
                                          "no REV study"))
    attempt("stress_strain", lambda: plot_stress_strain(
        figdir / "stress_strain.png",
        {k: v for k, v in (("2-d mono", mono), ("2-d poly", poly), ("3-d mono", m3d)) if v},
        {k: v for k, v in (("mono", fem_mono),
                           ("poly", _file(inputs, "calibrate_poly2d", "fem_h5"))) if v}))
    attempt("band_angles", lambda: plot_band_angles(figdir / "band_angles.png",
                                                    band_rows(inputs)))

    def fig_fem():
        from micropolar_fem.plot import plot_run
        paths = [Path(p) for p in plot_run(fem_mono, figdir / "fem")]
        return next(p for p in paths if p.suffix == ".png")
    attempt("fig_fem", fig_fem)
    attempt("check3d", lambda: plot_frame(m3d, figdir / "check3d.png", -1, "rotation"))
    return figs


def band_rows(inputs: dict) -> list[dict]:
    """Per model: band angle, width, its own φ, ψ and the classical predictions."""
    from .figures import band_predictions
    rows = []
    for run, label in (("mono2d", "2-d mono"), ("poly2d", "2-d poly")):
        m = _file(inputs, f"compare_{run}", "metrics")
        c = _file(inputs, f"calibrate_{run}", "calibration")
        if m is None:
            continue
        m, c = json.loads(m.read_text()), json.loads(c.read_text()) if c else {}
        for side in ("dem", "fem"):
            b = m[side].get("band") or {}
            phi = c.get("phi_target_deg" if side == "dem" else "phi_deg")
            psi = c.get("psi_target_deg" if side == "dem" else "psi_deg")
            rows.append({"model": f"{side.upper()} {label}", "angle": b.get("angle_deg"),
                         "sigma": b.get("sigma_inclination_deg"), "width": b.get("width"),
                         "phi": phi, "psi": psi,
                         "pred": band_predictions(phi, psi) if None not in (phi, psi)
                         else None})
    return rows


def verdict_section(v: dict) -> list[str]:
    parts = ["<h2>Verdict</h2>",
             "<p>Each paper figure judged by one rule (below the table); the numbers are "
             "this run's.</p>"]
    rows = [{"paper figure": f["figure"],
             "reproduced?": {"agree": "yes", "partly": "partly", "disagree": "no"}
             [f["verdict"]], "number": f["metric"], "verdict": f["verdict"],
             "why": f["why"]} for f in v["figures"]]
    parts.append(_table(rows))
    parts.append("<ul>" + "".join(f"<li><b>{html.escape(k)}</b>: {html.escape(r)}</li>"
                                  for k, r in v.get("rules", {}).items()) + "</ul>")
    parts.append("<h3>Quantitative targets</h3>")
    parts.append(_table([{"target": t["name"], "value": t["value"], "allowed": t["allowed"],
                          "met": t["met"], "why not, measured": t.get("evidence", "")}
                         for t in v["targets"]]))
    return parts


def run_section(run: str, v: dict, cal: dict | None) -> list[str]:
    from .verdict import RUN_KEYS
    r = v["runs"].get(RUN_KEYS[run]) or {}
    parts = [f"<h2>{'Monodisperse' if run == 'mono2d' else 'Polydisperse'} run: "
             "own-band metrics</h2>"]
    parts.append(_table([{
        "DEM band angle [°]": r.get("angle_dem_deg"), "FEM band angle [°]":
        r.get("angle_fem_deg"), "width ratio DEM/FEM [-]": r.get("width_ratio"),
        "FEM mirrored": r.get("fem_mirrored"), "DEM axial strain [-]":
        r.get("axial_strain_dem"), "FEM axial strain [-]": r.get("axial_strain_fem")}]))
    for key, title in (("profiles", "along the normal to each model's own band"),
                       ("profiles_horizontal", "along the paper's horizontal cut")):
        rows = [{"quantity": q, "unit": QUANTITY_UNITS.get(q, ""), "r [-]": m["r"],
                 "amplitude ratio DEM/FEM [-]": m["amplitude_ratio"],
                 "width ratio DEM/FEM [-]": m["width_ratio"],
                 "centre offset [mm]": m["centre_offset"]}
                for q, m in (r.get(key) or {}).items()]
        parts += [f"<h3>Profiles {title}</h3>", _table(rows)]
    if cal:
        parts += calibration_tables(cal)
    return parts


def calibration_tables(cal: dict) -> list[str]:
    mat = cal["material"]
    mu, B = cal["mu_c"], cal["couple_modulus"]
    il = cal["internal_length"]
    src_fit = "fit to the DEM curves at onset"
    rows = [
        {"parameter": "band onset axial strain", "value": cal["onset_axial_strain"],
         "unit": "-", "source": cal["calibration_point"]},
        {"parameter": "compared axial strain", "value": cal["compared_strain"], "unit": "-",
         "source": "last frame before the collapse" if cal.get("collapse_strain") else
         "last frame"},
        {"parameter": "collapse axial strain", "value": cal.get("collapse_strain"),
         "unit": "-", "source": "deviator drop"},
        {"parameter": "E (plane strain slope)", "value": cal["E"], "unit": "N/mm²",
         "source": "initial slope"},
        {"parameter": "ν", "value": cal["nu"], "unit": "-", "source": "initial lateral strain"},
        {"parameter": "φ at onset (FEM / DEM target)", "value":
         [cal["phi_deg"], cal["phi_target_deg"]], "unit": "°", "source": src_fit},
        {"parameter": "ψ at onset (FEM / DEM target)", "value":
         [cal["psi_deg"], cal["psi_target_deg"]], "unit": "°", "source": src_fit},
        {"parameter": "softening", "value": cal["softening"], "unit": "", "source":
         f"φ at the compared strain {cal['phi_end_target_deg']:.3g}°"},
        {"parameter": "μc", "value": mu["value"], "unit": "N/mm²",
         "source": f"fit (r = {mu['r']:.2f})" if mu["source"] == "fit" else mu["why"]},
        {"parameter": "couple modulus B", "value": B["value"] if B["source"] == "fit" else
         None, "unit": "N", "source": f"fit (r = {B['r']:.2f})" if B["source"] == "fit" else
         B["why"]},
        {"parameter": "c_m", "value": cal["c_m"]["value"], "unit": "-",
         "source": cal["c_m"]["why"]},
        {"parameter": "internal length l", "value": il["l"], "unit": "mm",
         "source": f"rule {il['rule']}: {il['stop']}"
         + (f" ({il['fallback']})" if il.get("fallback") else "")},
        {"parameter": "element size h", "value": cal.get("fem_h"), "unit": "mm",
         "source": "DEM band width / elements_per_band, within [min_h, max_h]"},
    ]
    parts = ["<h3>Calibration</h3>", _table(rows, ["parameter", "value", "unit", "source"])]
    parts.append("<h4>Internal length iterations (FEM reruns; target: the DEM band width "
                 f"{_fmt((cal.get('dem_band') or {}).get('width'))} mm)</h4>")
    parts.append(_table([{"iteration": k + 1, "l [mm]": i["l"], "FEM band width [mm]":
                          i.get("width"), "width ratio DEM/FEM [-]": i.get("width_ratio"),
                          "FEM band angle [°]": (i.get("band") or {}).get("angle_deg")}
                         for k, i in enumerate(il["iterations"])]))
    parts.append("<h4>Material of the compared FEM run</h4>")
    parts.append(_table([{"parameter": k, "value": v} for k, v in mat.items()
                         if k not in ("tol", "max_iter", "max_substeps")]))
    return parts


def write_report(out: Path, inputs: dict, stage_dir: Path, cfg: dict) -> Path:
    out = Path(out)
    figs = make_figures(inputs, stage_dir / "figures")
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>paper workflow report"
             "</title><style>body{font-family:sans-serif;max-width:1300px;margin:auto}"
             "table{border-collapse:collapse;margin:6px 0}td,th{border:1px solid #bbb;"
             "padding:2px 6px;font-size:13px}figure{margin:14px 0}</style></head><body>",
             "<h1>Bidier &amp; Ehlers: DEM, homogenisation and micropolar FEM</h1>",
             f"<p>size: <b>{html.escape(str(cfg.get('size')))}</b>, code "
             f"{html.escape(code_version())}</p>"]
    vpath = _file(inputs, "verdict", "verdict")
    v = json.loads(vpath.read_text()) if vpath else None
    if v:
        parts += verdict_section(v)
        for run in ("mono2d", "poly2d"):
            c = _file(inputs, f"calibrate_{run}", "calibration")
            parts += run_section(run, v, json.loads(c.read_text()) if c else None)
    parts.append("<h2>Figures</h2>")
    for key, cap in FIGURES:
        val = figs.get(key, "not produced")
        parts.append(f"<figure id='{key}'><figcaption><b>{html.escape(cap)}</b></figcaption>")
        parts.append(_img(val) if isinstance(val, Path) and val.is_file()
                     else f"<p><i>{html.escape(str(val))}</i></p>")
        parts.append("</figure>")
    srows = [{"stage": n, "wall time [s]": r.get("wall_s"), "finished": r.get("finished")}
             for n, r in inputs.items()]
    total = sum(r.get("wall_s") or 0 for r in inputs.values())
    parts += ["<h2>Stages</h2>", _table(srows), f"<p>total {total:.1f} s of stage time "
              "(cached stages show the wall time of the run that produced them)</p>",
              "</body></html>"]
    path = out / "report.html"
    atomic_write_text(path, "\n".join(parts))
    return path
