"""The comparison of one homogenised DEM state with one FEM state (paper section 3.3).

`compare(homog_h5, fem_out, ...)`:
1. reads a homog.h5 frame (default: the last) and the fem.h5 step nearest to its axial strain;
2. puts both models in the same configuration: the REV centroids of homog.h5 are current
   positions, the FEM's fields live on its reference (mesh) points, so by default
   (`configuration="current"`) the FEM points are moved to x = X + u(X) (its own
   displacement; at 10 % axial strain the top of the quick specimen is 4 mm lower and the
   sides 1 mm further out than the mesh); `"reference"` keeps the mesh points. The DEM points
   are then translated so that their centroid is the FEM points' (lengths stay in mm);
3. detects the band pattern of each model from its indicator (band.py: one band or a
   conjugate X pair, the dominant band first) on a regular grid (the model's own grid, else
   the indicator resampled at the detection spacing);
4. samples every quantity of both models at the same cut points (default: the paper's
   horizontal cut through the DEM's dominant band, at the height of its centre, or of the
   middle of its longer arm for a pair; s = 0 at the DEM band's centre line);
5. computes the agreement metrics per quantity (metrics.py) and the band differences;
6. (`own_band_cuts`) the comparison along the cut normal to each model's own band: each model
   is sampled along the normal through its own dominant band (s = 0 on its own centre line,
   the same s for both), so a band offset or angle difference does not count against the
   profiles' shapes. If the FEM has no band on the DEM band's side of the vertical, it is
   mirrored about the specimen axis (fields.MIRROR_SIGN) - the biaxial test is symmetric and
   which of the conjugate bands wins is chance; `normal.fem_mirrored` says so. A FEM
   without a band is sampled along the DEM band's normal cut (`normal.fem_on_dem_cut`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from common.band import Band, BandPattern, NoBandError, detect_bands, mirror_band
from common.h5meta import atomic_h5, atomic_write_text, jsonable

from .cuts import (
    Cut,
    band_lines,
    cut_point,
    make_cut,
    normal_half_length,
    parse_cut,
    symmetric_normal_cut,
)
from .fields import (
    DEFAULT_QUANTITIES,
    QUANTITIES,
    ModelState,
    as_homogenised,
    indicator,
    read_fem,
    read_homog,
)
from .metrics import agreement
from .sampling import (
    DeformedGridSampler,
    GridSampler,
    ScatteredLinearSampler,
    grid_over,
    mesh_points,
)

FORMAT_VERSION = "cmp-1"


def specimen_box(fem: ModelState) -> tuple[tuple[float, float], tuple[float, float]]:
    W, H = fem.meta.get("width"), fem.meta.get("height")
    lo = fem.points.min(axis=0)
    if W is not None and H is not None and not fem.meta.get("deformed"):
        return (float(lo[0]), float(lo[1])), (float(lo[0] + W), float(lo[1] + H))
    hi = fem.points.max(axis=0)
    return (float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1]))


def align_offset(dem: ModelState, fem: ModelState) -> np.ndarray:
    """The translation of the DEM that puts the centroid of its REV centres on the centroid
    of the FEM points (both sample the material about uniformly; unlike the bounding box,
    the centroid does not follow one block that slides out at a smooth platen)."""
    return fem.points.mean(axis=0) - dem.points.mean(axis=0)


def deformed(state: ModelState) -> ModelState:
    """The FEM state on its current points x = X + u(X): a grid state is sampled through
    the inverse map (sampling.DeformedGridSampler), scattered points by linear interpolation
    on the moved points' triangulation; both exact for linear fields."""
    if "u" not in state.fields:
        raise KeyError("configuration 'current' needs the displacement u in fem.h5")
    u = np.asarray(state.fields["u"], float).reshape(len(state.points), -1)[:, :2]
    pts = state.points + u
    meta = {k: v for k, v in state.meta.items() if k != "_cache"}
    meta["deformed"] = True
    sampler = (DeformedGridSampler(state.sampler, u) if isinstance(state.sampler, GridSampler)
               else ScatteredLinearSampler(pts))
    return ModelState(state.model, pts, state.fields, sampler, state.spacing,
                      state.axial_strain, state.label, meta, None)


def indicator_grid(state: ModelState, name: str, spacing: float | None = None):
    """(xs, ys, values (ny, nx)) of a localisation indicator on a regular grid (cached on the
    state)."""
    key = ("indicator_grid", name, spacing)
    cache = state.meta.setdefault("_cache", {})
    if key not in cache:
        cache[key] = _indicator_grid(state, name, spacing)
    return cache[key]


def _indicator_grid(state, name, spacing):
    values = indicator(state, name)
    if state.grid is not None and spacing is None:
        xs, ys, index = state.grid
        return xs, ys, np.asarray(values, float)[index]
    h = spacing if spacing is not None else _detection_spacing(state)
    xs, ys = grid_over(state.points, h)
    pts = mesh_points(xs, ys)
    grid = state.sampler(values, pts).reshape(ys.size, xs.size)
    # the linear MLS fit can overshoot near the hull of the REV centres: an indicator is kept
    # within the range of the data it was sampled from
    return xs, ys, np.clip(grid, np.nanmin(values), np.nanmax(values))


def _detection_spacing(state: ModelState) -> float:
    ell = state.meta.get("kernel_length")
    return 0.5 * ell if ell else state.spacing


def find_bands(state: ModelState, name: str, spacing=None, seed=0, n_boot=200,
               scan_range=None) -> tuple[BandPattern | None, str | None]:
    """The band pattern of one model (single band or conjugate pair), or (None, why)."""
    try:
        xs, ys, v = indicator_grid(state, name, spacing)
        return detect_bands(xs, ys, v, seed=seed, n_boot=n_boot, scan_range=scan_range), None
    except (NoBandError, KeyError) as err:
        return None, str(err)


def find_band(state: ModelState, name: str, spacing=None, seed=0, n_boot=200,
              scan_range=None) -> tuple[Band | None, str | None]:
    """The dominant band of one model, or (None, why)."""
    pat, why = find_bands(state, name, spacing, seed, n_boot, scan_range)
    return (pat.dominant if pat is not None else None), why


# The indicator both models' bands are detected and measured on (widths, angles): one
# quantity of both, the in-plane shear strain (fields.QUANTITIES), seen through one window.
MATCHED_INDICATOR = "shear_strain"
WINDOWS = ("rev", "none")


def matched_states(homog_h5, fem_out, *, dem_frame=None, fem_step=None, kernel_length=None,
                   couple_source: str = "Mbar", configuration: str = "current",
                   window: str = "rev"):
    """(dem, fem, fem_points, offset): one homog.h5 frame and the fem.h5 step at its axial
    strain, in one configuration and frame of reference. `window="rev"` gives the FEM as
    the homogeniser sees it (fields.as_homogenised: REV disc average at the DEM's REV
    centres); `fem_points` is the FEM on its own points (the specimen box, maps)."""
    if configuration not in ("current", "reference"):
        raise KeyError(f"configuration {configuration!r}; allowed: current, reference")
    if window not in WINDOWS:
        raise KeyError(f"window {window!r}; allowed: {', '.join(WINDOWS)}")
    dem = read_homog(homog_h5, dem_frame, kernel_length=kernel_length,
                     couple_source=couple_source)
    if fem_step is None and np.isfinite(dem.axial_strain):
        fem_step = ("strain", dem.axial_strain)
    fem_ref = read_fem(fem_out, fem_step)
    current = (lambda st: deformed(st)) if configuration == "current" else (lambda st: st)
    # the FEM moves onto the DEM, not the DEM onto the FEM: the DEM's band must not depend
    # on which FEM run it is compared with (its detection is sensitive to round-off of the
    # grid coordinates where two bands compete)
    offset = align_offset(dem, current(fem_ref))
    fem_ref = fem_ref.shifted(-offset)
    fem_pts = current(fem_ref)
    fem = as_homogenised(fem_ref, dem, configuration) if window == "rev" else fem_pts
    return dem, fem, fem_pts, offset


def band_width(state: ModelState, seed: int = 0) -> tuple[Band | None, str | None]:
    """The dominant band of the matched indicator (its FWHM is the band width that the
    calibration matches and the verdict scores)."""
    return find_band(state, MATCHED_INDICATOR, seed=seed)


def compare(homog_h5, fem_out, *, cut: str = "horizontal", dem_frame=None, fem_step=None,
            dem_indicator: str = MATCHED_INDICATOR, fem_indicator: str = MATCHED_INDICATOR,
            quantities=DEFAULT_QUANTITIES, n_points: int = 201, kernel_length=None,
            couple_source: str = "Mbar", seed: int = 0, out=None, plot: bool = True,
            own_band_cuts: bool = True, configuration: str = "current",
            window: str = "rev", edge_margin: float | None = None) -> dict:
    """Run the comparison; with `out`, writes metrics.json, profiles.h5 and cmp_fig6.png
    (and cmp_fig6_normal.png for the cuts normal to each model's own band). The cuts stay
    `edge_margin` (default: the REV radius) inside the specimen: an REV centred closer to
    the edge than its radius holds the membrane and is cut off by the boundary."""
    cut_spec = parse_cut(cut) if isinstance(cut, str) else cut
    for q in quantities:
        if q not in QUANTITIES:
            raise KeyError(f"quantity {q!r}; allowed: {', '.join(QUANTITIES)}")
    dem, fem, fem_pts, offset = matched_states(
        homog_h5, fem_out, dem_frame=dem_frame, fem_step=fem_step,
        kernel_length=kernel_length, couple_source=couple_source,
        configuration=configuration, window=window)
    box = specimen_box(fem_pts)
    m = edge_margin if edge_margin is not None else float(dem.meta.get("rev_radius") or 0.0)
    m = m if np.isfinite(m) else 0.0
    box = ((box[0][0] + m, box[0][1] + m), (box[1][0] - m, box[1][1] - m))

    pat_dem, why_dem = find_bands(dem, dem_indicator, seed=seed)
    pat_fem, why_fem = find_bands(fem, fem_indicator, seed=seed)
    band_dem = pat_dem.dominant if pat_dem else None
    band_fem = pat_fem.dominant if pat_fem else None
    ref_pat = pat_dem if pat_dem is not None else pat_fem
    ref = ref_pat.dominant if ref_pat is not None else None
    if ref is None and cut_spec["kind"] != "line" and cut_spec.get("y") is None:
        cut_spec = {"kind": "horizontal", "y": 0.5 * (box[0][1] + box[1][1])}
    point = cut_point(ref_pat, box) if ref_pat is not None else None
    the_cut = make_cut(cut_spec, box, ref, n_points, point)
    s = the_cut.s
    profiles, metrics = _sample_pair(dem, fem, quantities, the_cut, the_cut)
    normal = None
    if own_band_cuts and pat_dem is not None:
        normal = own_band_comparison(dem, fem, pat_dem, pat_fem, box, quantities, n_points)

    result = {
        "format_version": FORMAT_VERSION,
        "dem": {"file": str(dem.meta["file"]), "state": dem.label,
                "axial_strain": dem.axial_strain, "indicator": dem_indicator,
                "sampling": dem.meta.get("sampling"), "kernel_length": dem.meta.get("kernel_length"),
                "couple_stress": couple_source, "alignment_offset": offset.tolist(),
                "band": band_dem.to_json() if band_dem else None, "band_error": why_dem,
                "pattern": pat_dem.to_json() if pat_dem else None},
        "fem": {"file": str(fem.meta["file"]), "state": fem.label,
                "axial_strain": fem.axial_strain, "indicator": fem_indicator,
                "configuration": configuration, "window": window,
                "band": band_fem.to_json() if band_fem else None, "band_error": why_fem,
                "pattern": pat_fem.to_json() if pat_fem else None},
        "cut_box": [list(box[0]), list(box[1])], "edge_margin": m,
        "cut": the_cut.to_json(),
        "band_agreement": band_agreement(band_dem, band_fem),
        "quantities": metrics,
        "normal": ({k: v for k, v in normal.items() if not k.startswith("_")}
                   if normal else None),
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "metrics.json", json.dumps(jsonable(result), indent=2))
        with atomic_h5(out / "profiles.h5", FORMAT_VERSION, config=result["cut"]) as h:
            h["s"] = s
            h["points"] = the_cut.points
            for q, (d, f) in profiles.items():
                h[f"dem/{q}"] = d
                h[f"fem/{q}"] = f
            if normal:   # own-band cuts: same s, each model's own points
                h["normal/s"] = normal["_cut_dem"].s
                h["normal/points_dem"] = normal["_cut_dem"].points
                h["normal/points_fem"] = normal["_cut_fem_drawn"].points
                for q, (d, f) in normal["_profiles"].items():
                    h[f"normal/dem/{q}"] = d
                    h[f"normal/fem/{q}"] = f
        if plot:
            from .plot import plot_fig6
            plot_fig6(out / "cmp_fig6.png", dem, fem, pat_dem, pat_fem, the_cut, profiles,
                      metrics, dem_indicator, fem_indicator)
            result["figure"] = str(out / "cmp_fig6.png")
            if normal:
                plot_fig6(out / "cmp_fig6_normal.png", dem, fem, pat_dem, pat_fem,
                          normal["_cut_dem"], normal["_profiles"], normal["quantities"],
                          dem_indicator, fem_indicator, cut_fem=normal["_cut_fem_drawn"],
                          title=("cut normal to the DEM band (the FEM has no band)"
                                 if normal["fem_on_dem_cut"] else
                                 "cuts normal to each model's own band"
                                 + (" (FEM mirrored)" if normal["fem_mirrored"] else "")))
                result["figure_normal"] = str(out / "cmp_fig6_normal.png")
    result["_profiles"] = {"s": s, **profiles}
    result["_cut"] = the_cut
    return result


def _sample_pair(dem, fem, quantities, cut_dem: Cut, cut_fem: Cut, mirror_x=None):
    """Profiles (dem, fem) and metrics per quantity; the FEM mirrored about x = mirror_x."""
    profiles, metrics = {}, {}
    for q in quantities:
        try:
            d = dem.sample(q, cut_dem.points)
            f = (fem.sample(q, cut_fem.points) if mirror_x is None
                 else fem.sample_mirrored(q, cut_fem.points, mirror_x))
        except KeyError as err:
            metrics[q] = {"error": str(err)}
            continue
        profiles[q] = (d, f)
        metrics[q] = agreement(cut_dem.s, d, f, smooth=_smoothing_length(dem))
    return profiles, metrics


def _smoothing_length(dem) -> float | None:
    """The grain scale of the homogenised fields: the REV radius (mm), for the smoothed
    correlation (metrics.py)."""
    r = dem.meta.get("rev_radius")
    return float(r) if r is not None and np.isfinite(r) and r > 0 else None


def band_normal_profile(state: ModelState, q: str, band: Band, others, box, s: np.ndarray,
                        mirror_x=None, n_lines: int = 15) -> np.ndarray:
    """The mean profile of quantity q across `band` against the normal distance s: the
    average over `n_lines` normal cuts spread along the band (cuts.band_lines), each point
    kept only inside `box` and away from the other bands of the pattern (|d| > their FWHM,
    so an X's conjugate does not enter) - the band-normal coordinates in which the width
    is measured too."""
    points, _, _, _ = band_lines(band, box, float(np.max(np.abs(s))), n_lines)
    P = points(s)
    flat = P.reshape(-1, 2)
    (x0, y0), (x1, y1) = box
    keep = (flat[:, 0] >= x0) & (flat[:, 0] <= x1) & (flat[:, 1] >= y0) & (flat[:, 1] <= y1)
    for o in others:
        keep &= np.abs((flat - np.asarray(o.centre)) @ o.normal) > o.width
    v = np.full(len(flat), np.nan)
    if keep.any():
        v[keep] = (state.sample(q, flat[keep]) if mirror_x is None
                   else state.sample_mirrored(q, flat[keep], mirror_x))
    v = v.reshape(P.shape[:2])
    count = np.isfinite(v).sum(axis=0)
    with np.errstate(invalid="ignore"):
        mean = np.nanmean(np.where(np.isfinite(v), v, np.nan), axis=0) if v.size else v
    return np.where(count >= max(3, n_lines // 3), mean, np.nan)


def _mean_pair(dem, fem, quantities, bd, others_d, bf, others_f, box, s, mirror_x):
    profiles, metrics = {}, {}
    for q in quantities:
        try:
            d = band_normal_profile(dem, q, bd, others_d, box, s)
            # the cut box is symmetric about the specimen axis: also the mirrored FEM's box
            f = band_normal_profile(fem, q, bf, others_f, box, s, mirror_x)
        except KeyError as err:
            metrics[q] = {"error": str(err)}
            continue
        profiles[q] = (d, f)
        metrics[q] = agreement(s, d, f, smooth=_smoothing_length(dem))
    return profiles, metrics


def own_band_comparison(dem, fem, pat_dem: BandPattern, pat_fem: BandPattern | None, box,
                        quantities, n_points: int) -> dict:
    """Each model's mean profile across its own dominant band (module docstring, 6.;
    band_normal_profile); a FEM without a band is sampled across the DEM band."""
    bd = pat_dem.dominant
    pd = cut_point(pat_dem, box)
    others_d = pat_dem.bands[1:]
    if pat_fem is None:
        cut = symmetric_normal_cut(bd, pd, box, n_points, _half_length(bd, None, pd, box))
        profiles, metrics = _mean_pair(dem, fem, quantities, bd, others_d, bd, others_d, box,
                                       cut.s, None)
        return {"fem_mirrored": False, "fem_band_index": None, "fem_on_dem_cut": True,
                "half_length": float(np.linalg.norm(cut.p1 - cut.origin)),
                "cut_dem": cut.to_json(), "cut_fem": cut.to_json(), "band_agreement": None,
                "quantities": metrics, "_profiles": profiles, "_cut_dem": cut,
                "_cut_fem": cut, "_cut_fem_drawn": cut}
    side = bd.inclination_deg - 90.0
    same = [k for k, b in enumerate(pat_fem.bands) if (b.inclination_deg - 90.0) * side > 0]
    x_axis = 0.5 * (box[0][0] + box[1][0])
    mirrored = not same
    k = same[0] if same else 0
    bf, pf = pat_fem.bands[k], cut_point(pat_fem, box, k)
    if mirrored:
        bf = mirror_band(bf, x_axis)
        pf = np.array([2 * x_axis - pf[0], pf[1]])
    L = min(_half_length(bd, bf, pd, box), normal_half_length(bf, pf, box))
    cut_d = symmetric_normal_cut(bd, pd, box, n_points, L)
    cut_f = symmetric_normal_cut(bf, pf, box, n_points, L)
    others_f = [mirror_band(o, x_axis) if mirrored else o
                for j, o in enumerate(pat_fem.bands) if j != k]
    profiles, metrics = _mean_pair(dem, fem, quantities, bd, others_d, bf, others_f, box,
                                   cut_d.s, x_axis if mirrored else None)
    drawn = cut_f   # on the FEM's own map (unmirrored)
    if mirrored:
        p0, p1 = cut_f.p0.copy(), cut_f.p1.copy()
        p0[0], p1[0] = 2 * x_axis - p0[0], 2 * x_axis - p1[0]
        drawn = Cut("normal", p0, p1, cut_f.n, cut_f.origin)
    return {"fem_mirrored": mirrored, "fem_band_index": k, "fem_on_dem_cut": False,
            "half_length": L,
            "cut_dem": cut_d.to_json(), "cut_fem": drawn.to_json(),
            "band_agreement": band_agreement(bd, bf), "quantities": metrics,
            "_profiles": profiles, "_cut_dem": cut_d, "_cut_fem": cut_f,
            "_cut_fem_drawn": drawn}


def _half_length(bd: Band, bf: Band | None, point, box) -> float:
    """Half length of the band-normal profiles: three FWHM of the wider band (the band and
    its far field), at most the room inside the box at `point`."""
    w = max(bd.width, bf.width if bf is not None else 0.0)
    return float(min(3.0 * w, normal_half_length(bd, point, box)))


def band_agreement(bd: Band | None, bf: Band | None) -> dict | None:
    if bd is None or bf is None:
        return None
    dn = bf.normal
    return {
        "angle_dem_deg": bd.angle_deg, "angle_fem_deg": bf.angle_deg,
        "angle_difference_deg": bd.angle_deg - bf.angle_deg,
        "inclination_difference_deg": ((bd.inclination_deg - bf.inclination_deg + 90) % 180) - 90,
        "width_ratio": bd.width / bf.width if bf.width > 0 else None,
        "centre_offset": float((np.asarray(bd.centre) - np.asarray(bf.centre)) @ dn),
    }
