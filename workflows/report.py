"""report.html: one self-contained page (figures embedded as base64 PNG) with the paper's
figures, the parameters, per-stage wall times, the comparison metrics and the benchmarks'
speed-against-error tables (benchmarks/results/*.md)."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from common.h5meta import atomic_write_text, code_version

ROOT = Path(__file__).resolve().parent.parent

# every figure the report promises: (id, caption)
FIGURES = (
    ("fig1", "Fig. 1: 2-d monodisperse packing, rotations at the last frame (shear bands)"),
    ("fig2", "Fig. 2: polydisperse particle-size distributions before and after inflation"),
    ("fig3_rotation", "Fig. 3: 2-d polydisperse packing, rotations"),
    ("fig3_dissipation", "Fig. 3: 2-d polydisperse packing, dissipated frictional energy"),
    ("fig5", "Fig. 5: homogenised fields of the 2-d monodisperse packing (last frame)"),
    ("fig6", "Fig. 6: continuum (FEM, top) vs homogenised (DEM, middle) along the paper's "
             "horizontal cut, normalised overlay (bottom)"),
    ("fig6_normal", "Fig. 6 along the cut normal to each model's own dominant band (s = 0 on "
                    "each band's centre line; the FEM mirrored if it chose the other "
                    "conjugate)"),
    ("fig_fem", "FEM fields (micropolar continuum, last step)"),
    ("check3d", "3-d monodisperse plane-strain check: rotations about e3"),
    ("stress_strain", "Stress-strain and volumetric curves of the DEM runs and the FEM"),
    ("band_angles", "Band angles against 60°/45° and the Mohr-Coulomb / Roscoe / Arthur "
                    "predictions from each model's own friction and dilatancy angles"),
)


def _img(path: Path) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return f'<img src="data:image/png;base64,{data}" style="max-width:100%">'


def _table(rows: list[dict], cols: list[str] | None = None) -> str:
    if not rows:
        return "<p><i>none</i></p>"
    cols = cols or list(rows[0])
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(r.get(c))}</td>" for c in cols) + "</tr>"
                   for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict | list):
        return html.escape(json.dumps(v, default=str)[:300])
    return html.escape(str(v))


def markdown_table_to_html(md: str) -> str:
    """Pipe tables to <table>; other lines to paragraphs (the benchmarks' result files)."""
    out, rows = [], []

    def flush():
        if rows:
            head, *body = rows
            out.append("<table><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in head)
                       + "</tr>" + "".join("<tr>" + "".join(
                           f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in body)
                       + "</table>")
            rows.clear()

    for line in md.splitlines():
        s = line.strip()
        if s.startswith("|"):
            cells = [c.strip() for c in s.strip("|").split("|")]
            if all(set(c) <= set("-: ") for c in cells):
                continue
            rows.append(cells)
        else:
            flush()
            if s.startswith("#"):
                out.append(f"<h4>{html.escape(s.lstrip('#').strip())}</h4>")
            elif s:
                out.append(f"<p>{html.escape(s)}</p>")
    flush()
    return "\n".join(out)


def make_figures(out: Path, inputs: dict, figdir: Path) -> tuple[dict, list[dict]]:
    """Render every figure it can; returns ({id: path or error text}, band-angle rows)."""
    from .figures import band_predictions, fem_summary, plot_band_angles, plot_stress_strain
    figdir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, Path | str] = {}

    def f(dep, name):
        rec = inputs.get(dep)
        return Path(rec["dir"]) / rec["summary"]["files"][name] if rec else None

    mono, poly, m3d = (f("dem_mono2d", "dem_h5"), f("dem_poly2d", "dem_h5"),
                       f("dem_mono3d", "dem_h5"))
    homog = f("homog_mono2d", "homog_h5")
    fem = f("fem", "fem_h5")
    metrics = f("compare", "metrics")
    cmp_png = f("compare", "figure")
    cmp_normal = (Path(inputs["compare"]["dir"]) / "cmp_fig6_normal.png"
                  if "compare" in inputs else None)

    def attempt(key, fn):
        try:
            figs[key] = Path(fn())
        except Exception as err:  # noqa: BLE001 - a missing figure is listed, not fatal
            figs[key] = f"not produced: {type(err).__name__}: {err}"

    from dem.plot import plot_frame, plot_size_distribution
    attempt("fig1", lambda: plot_frame(mono, figdir / "fig1.png", -1, "rotation"))
    attempt("fig2", lambda: plot_size_distribution(poly, figdir / "fig2.png"))
    attempt("fig3_rotation", lambda: plot_frame(poly, figdir / "fig3_rot.png", -1, "rotation"))
    attempt("fig3_dissipation",
            lambda: plot_frame(poly, figdir / "fig3_diss.png", -1, "dissipation"))

    def fig5():
        from homogenisation.plot import plot_maps
        return plot_maps(homog, ["skew_stress", "couple_stress", "eps_dev", "curvature"],
                         out=figdir / "fig5.png")
    attempt("fig5", fig5)
    def existing(path, why):
        if path is None or not path.is_file():
            raise FileNotFoundError(why)
        return path
    attempt("fig6", lambda: existing(cmp_png, "compare stage has no figure"))
    attempt("fig6_normal", lambda: existing(
        cmp_normal, "no own-band cuts (a model without a detected band)"))

    def fig_fem():
        from micropolar_fem.plot import plot_run
        paths = [Path(p) for p in plot_run(fem, figdir / "fem")]
        return next(p for p in paths if p.suffix == ".png")
    attempt("fig_fem", fig_fem)
    attempt("check3d", lambda: plot_frame(m3d, figdir / "check3d.png", -1, "rotation"))
    attempt("stress_strain", lambda: plot_stress_strain(
        figdir / "stress_strain.png",
        {k: v for k, v in (("2-d mono", mono), ("2-d poly", poly), ("3-d mono", m3d)) if v},
        fem))
    from .figures import band_json, particle_band
    rows = []
    for label, dep, path in (("DEM 2-d mono", "dem_mono2d", mono),
                             ("DEM 2-d poly", "dem_poly2d", poly),
                             ("DEM 3-d mono", "dem_mono3d", m3d)):
        s = inputs.get(dep, {}).get("summary", {})
        try:   # detected here (not cached with the DEM run) so detector changes apply
            b = band_json(particle_band(path)) or {}
        except Exception:  # noqa: BLE001
            b = {}
        pred = (band_predictions(s["phi_peak_deg"], s["psi_deg"])
                if "phi_peak_deg" in s and "psi_deg" in s else None)
        rows.append({"model": label, "angle": b.get("angle_deg"), "sigma": b.get("sigma_deg"),
                     "width": b.get("width"), "phi": s.get("phi_peak_deg"),
                     "psi": s.get("psi_deg"), "pred": pred})
    try:   # the band of the homogenised fields (the comparison's DEM side)
        mb = json.loads(Path(metrics).read_text())["dem"]["band"]
        mono_row = next(r for r in rows if r["model"] == "DEM 2-d mono")
        rows.insert(1, {"model": "DEM 2-d mono (homog.)", "angle": mb["angle_deg"],
                        "sigma": mb["sigma_inclination_deg"], "width": mb["width"],
                        "phi": mono_row["phi"], "psi": mono_row["psi"],
                        "pred": mono_row["pred"]})
    except Exception:  # noqa: BLE001 - no comparison or no band: the row is left out
        pass
    try:
        fs = fem_summary(fem, metrics)
        b = fs.get("band") or {}
        rows.append({"model": "FEM", "angle": b.get("angle_deg"), "sigma": b.get("sigma_deg"),
                     "width": b.get("width"), "phi": fs["phi_peak_deg"], "psi": fs["psi_deg"],
                     "pred": band_predictions(fs["phi_peak_deg"], fs["psi_deg"])})
    except Exception as err:  # noqa: BLE001
        rows.append({"model": "FEM", "error": str(err)})
    attempt("band_angles", lambda: plot_band_angles(figdir / "band_angles.png", rows))
    return figs, rows


def write_report(out: Path, inputs: dict, stage_dir: Path, cfg: dict) -> Path:
    out = Path(out)
    figs, rows = make_figures(out, inputs, stage_dir / "figures")
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>paper workflow report"
             "</title><style>body{font-family:sans-serif;max-width:1300px;margin:auto}"
             "table{border-collapse:collapse;margin:6px 0}td,th{border:1px solid #bbb;"
             "padding:2px 6px;font-size:13px}figure{margin:14px 0}</style></head><body>",
             "<h1>Bidier &amp; Ehlers: DEM, homogenisation and micropolar FEM</h1>",
             f"<p>size: <b>{html.escape(str(cfg.get('size')))}</b>, code "
             f"{html.escape(code_version())}, output {html.escape(str(out.resolve()))}</p>"]
    # stages
    srows = [{"stage": n, "wall time [s]": r.get("wall_s"), "key": r.get("key"),
              "finished": r.get("finished")} for n, r in inputs.items()]
    total = sum(r.get("wall_s") or 0 for r in inputs.values())
    parts += ["<h2>Stages</h2>", _table(srows), f"<p>total {total:.1f} s (cached stages show "
              "the wall time of the run that produced them)</p>"]
    # figures
    parts.append("<h2>Figures</h2>")
    for key, cap in FIGURES:
        v = figs.get(key, "not produced")
        parts.append(f"<figure id='{key}'><figcaption><b>{html.escape(cap)}</b></figcaption>")
        parts.append(_img(v) if isinstance(v, Path) and v.is_file()
                     else f"<p><i>{html.escape(str(v))}</i></p>")
        parts.append("</figure>")
    # band angles
    parts.append("<h2>Shear-band angles</h2>")
    trows = []
    for r in rows:
        p = r.get("pred") or {}
        trows.append({"model": r["model"], "angle [°]": r.get("angle"),
                      "σ [°]": r.get("sigma"), "width FWHM [mm]": r.get("width"),
                      "φ_peak [°]": r.get("phi"), "ψ [°]": r.get("psi"),
                      "Mohr-Coulomb 45+φ/2": p.get("mohr_coulomb"),
                      "Roscoe 45+ψ/2": p.get("roscoe"), "Arthur 45+(φ+ψ)/4": p.get("arthur"),
                      "paper": 45.0 if "poly" in r["model"] else 60.0})
    parts.append(_table(trows))
    # parameters
    parts.append("<h2>Parameters</h2>")
    cal = inputs.get("calibrate", {}).get("summary", {}).get("calibration")
    if cal:
        parts.append("<h3>FEM calibration from the DEM curves</h3>")
        parts.append(_table([{k: v for k, v in cal.items() if k != "material"}]))
        parts.append(_table([cal["material"]]))
    for name in ("dem_mono2d", "dem_poly2d", "dem_mono3d"):
        rec = inputs.get(name)
        if rec:
            parts.append(f"<h3>{name}</h3><pre>{html.escape(json.dumps(rec['config'], indent=1))}"
                         "</pre>")
            parts.append(_table([{k: v for k, v in rec["summary"].items()
                                  if k not in ("files", "band")}]))
    # metrics
    mrec = inputs.get("compare")
    if mrec:
        m = json.loads((Path(mrec["dir"]) / "metrics.json").read_text())
        parts.append("<h2>Comparison metrics (homogenised DEM vs FEM)</h2>")
        parts.append(f"<p>DEM {html.escape(str(m['dem']['state']))} (axial strain "
                     f"{_fmt(m['dem']['axial_strain'])}), FEM {html.escape(str(m['fem']['state']))}"
                     f" (axial strain {_fmt(m['fem']['axial_strain'])}); cut "
                     f"{html.escape(json.dumps(m['cut']))}</p>")
        parts.append(_table([m["band_agreement"]]) if m.get("band_agreement") else
                     "<p><i>band agreement unavailable: "
                     f"{html.escape(str(m['dem'].get('band_error')))} / "
                     f"{html.escape(str(m['fem'].get('band_error')))}</i></p>")
        prow = []
        for side in ("dem", "fem"):
            pat = m[side].get("pattern")
            for k, b in enumerate((pat or {}).get("bands", [])):
                prow.append({"model": side, "pattern": pat["kind"],
                             "band": "dominant" if k == 0 else "conjugate",
                             "angle [°]": b["angle_deg"], "inclination [°]": b["inclination_deg"],
                             "σ [°]": b["sigma_inclination_deg"], "FWHM [mm]": b["width"],
                             "σ_w [mm]": b["sigma_width"], "centre": b["centre"],
                             "scan lines": b["n_lines"]})
            if not pat:
                prow.append({"model": side, "pattern": m[side].get("band_error")})
        parts.append("<h3>Band patterns</h3>" + _table(prow))
        keys = ("peak_offset", "lag", "width_ratio", "correlation", "l2", "peak_sign_agrees",
                "correlation_dem_smoothed")
        parts.append("<h3>Paper's horizontal cut</h3>")
        parts.append(_table([{"quantity": q, **{k: v.get(k) for k in keys}}
                             for q, v in m["quantities"].items()]))
        nrm = m.get("normal")
        if nrm:
            parts.append("<h3>Cut normal to the DEM band, FEM at the same points (the FEM "
                         "has no band)</h3>" if nrm.get("fem_on_dem_cut") else
                         "<h3>Cuts normal to each model's own band (same s, s = 0 on each "
                         f"centre line; FEM mirrored: {nrm['fem_mirrored']})</h3>")
            parts.append(_table([{"quantity": q, **{k: v.get(k) for k in keys}}
                                 for q, v in nrm["quantities"].items()]))
    # benchmarks
    parts.append("<h2>Speed against error (benchmarks/results/*.md)</h2>")
    mds = sorted((ROOT / "benchmarks" / "results").glob("*.md"))
    if not mds:
        parts.append("<p><i>no benchmark results yet (make bench)</i></p>")
    for md in mds:
        parts.append(f"<h3>{html.escape(md.name)}</h3>" + markdown_table_to_html(md.read_text()))
    parts.append("</body></html>")
    path = out / "report.html"
    atomic_write_text(path, "\n".join(parts))
    return path
