"""Shear-band measures on the regular sampling grid of fem.h5 (no dolfinx needed).

Band width along horizontal cuts (as the paper's Fig. 6 cut): on each cut y = const in the
window, the full width at half maximum of the profile d(x) around its maximum, with d the
accumulated plastic strain gained after a reference step (the peak), which removes the
diffuse pre-peak plasticity. The band width is the median over the cuts. The default window
(0.55 - 0.85 H) crosses the single band of the default specimen (smooth top platen) away from
the trigger zone and the platens; with two rough platens it crosses the upper arms of the band
pair where they are apart, so the width is that of the dominant arm. The width is measured
along x: the band's normal width is this times sin(inclination).

`normal_band_width` measures at the quadrature points instead (no sampling grid, no cell
averages): a line x = x0 + c y through the band's profile maxima, the points' normal distances
to it, and the half-maximum width of the profile binned finely along the normal, in a few
segments along the band (each re-centred on its own peak, so a slightly curved band is not
widened by the straight fit). This resolves a band one or two elements wide, which the
cell averages on a 0.5 mm grid turn into a staircase.
"""

from __future__ import annotations

import numpy as np


def participation_width(profile: np.ndarray, dx: float) -> float:
    d = np.clip(np.nan_to_num(profile), 0.0, None)
    s2 = float(np.sum(d * d))
    return float(np.sum(d) ** 2 / s2 * dx) if s2 > 0 else float("nan")


def half_max_width(profile: np.ndarray, dx: float, k: int | None = None) -> float:
    """Width of the contiguous run of samples around the maximum (or around sample k) with
    d >= d[k]/2, with the half-maximum crossings interpolated linearly between samples."""
    d = np.nan_to_num(profile)
    k = int(np.argmax(d)) if k is None else int(k)
    half = 0.5 * d[k]
    if half <= 0:
        return float("nan")
    lo = k
    while lo > 0 and d[lo - 1] >= half:
        lo -= 1
    hi = k
    while hi < len(d) - 1 and d[hi + 1] >= half:
        hi += 1
    left = lo - ((d[lo] - half) / (d[lo] - d[lo - 1]) if lo > 0 else 0.5)
    right = hi + ((d[hi] - half) / (d[hi] - d[hi + 1]) if hi < len(d) - 1 else 0.5)
    return float((right - left) * dx)


def half_max_runs(profile: np.ndarray) -> int:
    """Number of separate runs of samples with d >= max/2 (1: one band crosses the cut)."""
    d = np.nan_to_num(profile)
    above = d >= 0.5 * d.max() if d.max() > 0 else np.zeros(len(d), bool)
    return int(np.count_nonzero(above[1:] & ~above[:-1]) + above[0])


def band_inclination(field: np.ndarray, xs: np.ndarray, ys: np.ndarray, height: float,
                     window: tuple[float, float] = (0.55, 0.85)) -> float:
    """Angle of the band to the horizontal (degrees, 90 = vertical) from a straight-line fit
    x(y) through the profile maxima of the cuts in the window."""
    rows = [i for i, y in enumerate(ys) if window[0] * height <= y <= window[1] * height]
    if len(rows) < 2:
        return float("nan")
    xm = np.array([xs[int(np.argmax(np.nan_to_num(field[i])))] for i in rows])
    slope = np.polyfit(ys[rows], xm, 1)[0]  # dx/dy
    return float(np.degrees(np.arctan2(1.0, abs(slope))))


def horizontal_band_width(field: np.ndarray, ys: np.ndarray, spacing: float, height: float,
                          window: tuple[float, float] = (0.55, 0.85)) -> float:
    """Median half-maximum width of the rows of `field` (shape (ny, nx)) in the window."""
    rows = [half_max_width(field[i], spacing) for i, y in enumerate(ys)
            if window[0] * height <= y <= window[1] * height]
    rows = [w for w in rows if np.isfinite(w)]
    return float(np.median(rows)) if rows else float("nan")


def _binned_mean(coord: np.ndarray, values: np.ndarray, lo: float, hi: float,
                 width: float, min_count: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Centres and mean values of bins of `width` over [lo, hi]; a bin with fewer than
    min_count points (a few points would make a spike) takes the value interpolated between
    its neighbours (NaN when no bin has enough)."""
    n = max(int(np.ceil((hi - lo) / width)), 1)
    k = np.clip(((coord - lo) / width).astype(np.int64), 0, n - 1)
    tot = np.bincount(k, weights=values, minlength=n)
    cnt = np.bincount(k, minlength=n)
    centres = lo + (np.arange(n) + 0.5) * width
    ok = cnt >= max(min_count, 1)
    if not ok.any():
        return centres, np.full(n, np.nan)
    mean = np.interp(centres, centres[ok], tot[ok] / cnt[ok])
    return centres, mean


def band_line(points: np.ndarray, values: np.ndarray, window: tuple[float, float],
              bin_width: float, slab: float) -> tuple[float, float]:
    """(x0, c) of the centre line x = x0 + c y of a steep band: in slabs of thickness `slab`
    across the y-window, the x of the maximum of the binned profile; a straight fit, refitted
    once without the slabs more than 3 median deviations off (a second band's slab)."""
    x, y, v = points[:, 0], points[:, 1], np.nan_to_num(values)
    ym, xm = [], []
    for a in np.arange(window[0], window[1] - 0.5 * slab, slab):
        sel = (y >= a) & (y < a + slab)
        if sel.sum() < 3:
            continue
        c, m = _binned_mean(x[sel], v[sel], x.min(), x.max(), bin_width, min_count=3)
        if np.all(~np.isfinite(m)) or np.nanmax(m) <= 0:
            continue
        ym.append(a + 0.5 * slab)
        xm.append(c[int(np.nanargmax(m))])
    if len(ym) < 2:
        raise ValueError("fewer than two slabs with a profile maximum in the window")
    ym, xm = np.array(ym), np.array(xm)
    c, x0 = np.polyfit(ym, xm, 1)
    r = np.abs(xm - (x0 + c * ym))
    keep = r <= 3 * max(np.median(r), bin_width)
    if keep.sum() >= 2 and not keep.all():
        c, x0 = np.polyfit(ym[keep], xm[keep], 1)
    return float(x0), float(c)


def normal_band_width(points: np.ndarray, values: np.ndarray, window: tuple[float, float],
                      bin_width: float, n_segments: int = 4, slab: float | None = None,
                      half_range: float | None = None, min_count: int = 4) -> dict:
    """Half-maximum width normal to the band of a scattered field (quadrature points).

    points (n, 2) and values (n,), e.g. the plastic strain gained since the peak; window: the
    y-range (mm) crossed by the band away from its ends; bin_width: the resolution of the
    normal profile (h/4 resolves a band of one element). The window is cut into n_segments
    along the band; each segment's profile (mean of the values in normal-distance bins within
    ±half_range of the line, default half the specimen's width; bins with fewer than
    min_count points interpolated) is re-centred on its maximum within ±half_range/2 and its
    half-maximum width taken; the result is the median. Returns width, the segment widths,
    inclination_deg (to the horizontal) and the line (x0, c)."""
    points, values = np.asarray(points, float), np.nan_to_num(np.asarray(values, float))
    span = window[1] - window[0]
    x0, c = band_line(points, values, window, bin_width, slab or max(span / 12, 2 * bin_width))
    root = np.hypot(1.0, c)
    d = (points[:, 0] - x0 - c * points[:, 1]) / root  # signed normal distance
    R = half_range or 0.5 * (points[:, 0].max() - points[:, 0].min())
    widths = []
    edges = np.linspace(window[0], window[1], n_segments + 1)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (points[:, 1] >= a) & (points[:, 1] < b) & (np.abs(d) <= R)
        if sel.sum() < 10:
            continue
        c_bins, m = _binned_mean(d[sel], values[sel], -R, R, bin_width, min_count)
        m = np.nan_to_num(m)
        central = np.flatnonzero(np.abs(c_bins) <= 0.5 * R)
        widths.append(half_max_width(m, bin_width, central[int(np.argmax(m[central]))]))
    widths = [w for w in widths if np.isfinite(w)]
    return {"width": float(np.median(widths)) if widths else float("nan"),
            "segment_widths": widths,
            "inclination_deg": float(np.degrees(np.arctan2(1.0, abs(c)))),
            "line": (x0, c)}


def band_window(points: np.ndarray, values: np.ndarray, width: float, height: float,
                trigger: float, bin_width: float) -> tuple[float, float]:
    """The y-range where the centre line of a band from the top-left weak zone runs inside
    the specimen away from its ends: below 1.5 trigger sizes from the top, its x within
    15-85 % of the width, above 5 % of the height."""
    x0, c = band_line(points, values, (0.1 * height, height - trigger), bin_width, 2.0)
    ys = np.linspace(0.05 * height, height - 1.5 * trigger, 400)
    xs = x0 + c * ys
    inside = ys[(xs > 0.15 * width) & (xs < 0.85 * width)]
    if inside.size < 2:
        return (0.3 * height, 0.8 * height)
    return (float(inside.min()), float(inside.max()))


EPS_P_SLOT = 7  # return_map history slot: accumulated equivalent plastic strain


class PlasticStrainRecorder:
    """`run.run(cfg, out, on_step=rec)` hook: the accumulated plastic strain at the quadrature
    points after every converged step, and the load curve's axial stress and strain (one
    rank's points: use it in serial runs). `rec.band(...)` then measures the band at the
    points, without the cell averages of fem.h5."""

    def __init__(self):
        self.points: np.ndarray | None = None
        self.eps: list[np.ndarray] = []
        self.stress: list[float] = []
        self.strain: list[float] = []

    def __call__(self, step, row, setup):
        s = setup.solver
        self.points = s.qpoints
        self.eps.append(s.hist_old[:, EPS_P_SLOT].copy())
        self.stress.append(float(row.get("axial_stress", np.nan)))
        self.strain.append(float(row.get("axial_strain", np.nan)))

    def band(self, width: float, height: float, trigger: float, bin_width: float,
             active: float = 0.01) -> dict:
        """Normal half-maximum widths (`normal_band_width`) of the plastic strain gained
        since the peak of the axial stress (`since_peak`), over the last `active` of axial
        strain (`active`, the band still deforming) and of the accumulated plastic strain
        (`total`, the comparison module's indicator); each a dict with width,
        inclination_deg, segment_widths and window, or width NaN and the error."""
        k = int(np.nanargmax(self.stress))
        e = np.asarray(self.strain)
        late = np.flatnonzero(e <= e[-1] - active + 1e-12)
        j = int(late[-1]) if late.size and late[-1] >= k else k
        out = {"peak_step": k}
        for name, v in (("since_peak", self.eps[-1] - self.eps[k]),
                        ("active", self.eps[-1] - self.eps[j]), ("total", self.eps[-1])):
            try:
                win = band_window(self.points, v, width, height, trigger, bin_width)
                m = normal_band_width(self.points, v, win, bin_width)
                out[name] = {"width": m["width"], "inclination_deg": m["inclination_deg"],
                             "segment_widths": m["segment_widths"], "window": win}
            except ValueError as err:
                out[name] = {"width": float("nan"), "inclination_deg": float("nan"),
                             "error": str(err)}
        return out


def localisation_index(field: np.ndarray) -> float:
    """Fraction of the total of `field` carried by its top 20 % of points (0.2 uniform)."""
    v = np.sort(np.clip(np.nan_to_num(field.ravel()), 0, None))[::-1]
    tot = v.sum()
    return float(v[: max(1, len(v) // 5)].sum() / tot) if tot > 0 else float("nan")


def rotation_coherence(phi: np.ndarray) -> float:
    """|sum phi| / sum |phi|: 1 when the grains all turn one way (one band, one sense of
    shear), near 0 for the crossed band pair of a specimen held at both ends (its four
    lobes of micro-rotation alternate in sign)."""
    a = np.nan_to_num(phi)
    tot = float(np.sum(np.abs(a)))
    return abs(float(np.sum(a))) / tot if tot > 0 else float("nan")


def band_from_h5(path, ref_step: str | None = None, step: str | None = None,
                 active: float = 0.01) -> dict:
    """Band measures of the plastic-strain increment between ref_step (default: the peak of
    the load curve) and step (default: last): half-maximum width, inclination, number of
    bands per cut, localisation index of it and of |phi|, rotation coherence. `active_width` is the width of
    the increment over the last `active` of axial strain (the band that is still
    deforming; it narrows after the peak while the since-peak width remembers the early
    diffuse post-peak flow)."""
    import h5py

    with h5py.File(path, "r") as f:
        steps = sorted(f["steps"])
        shape = tuple(int(v) for v in f.attrs["grid_shape"])
        H = float(f.attrs["height"])
        sp = float(f["points"].attrs["spacing"])
        ys = f["points"][:, 1].reshape(shape)[:, 0]
        xs = f["points"][:, 0].reshape(shape)[0]
        if ref_step is None:
            lc = f["load_curve"]
            k_peak = int(lc["step"][int(np.argmax(lc["axial_stress"][:]))])
            cand = [s for s in steps if int(s) <= k_peak]
            ref_step = cand[-1] if cand else steps[0]
        step = step or steps[-1]

        def eps_p(k):
            return f["steps"][k]["eps_p_eq"][:].reshape(shape)

        def strain_of(k):
            a = f["steps"][k].attrs
            return float(a["axial_strain"]) if "axial_strain" in a else float("nan")

        d = eps_p(step) - eps_p(ref_step)
        phi_signed = f["steps"][step]["phi"][:].reshape(shape)
        phi = np.abs(phi_signed)
        strain = strain_of(step)
        late = [k for k in steps if k >= ref_step and strain_of(k) <= strain - active + 1e-12]
        d_active = eps_p(step) - eps_p(late[-1]) if late else d
    cuts = [i for i, y in enumerate(ys) if 0.55 * H <= y <= 0.85 * H]
    return {"width": horizontal_band_width(d, ys, sp, H),
            "active_width": horizontal_band_width(d_active, ys, sp, H),
            "inclination_deg": band_inclination(d, xs, ys, H),
            "bands_per_cut": float(np.median([half_max_runs(d[i]) for i in cuts])),
            "participation_width": float(np.nanmedian([participation_width(d[i], sp)
                                                       for i in cuts])),
            "localisation": localisation_index(d),
            "rotation_localisation": localisation_index(phi),
            "rotation_coherence": rotation_coherence(phi_signed),
            "ref_step": ref_step,
            "step": step, "axial_strain": strain}


# Band width against the internal length on the paper workflow's quick DEM specimen
# (20.2 x 39.4 mm, p = 20 N/mm², the material workflows/calibrate.py fits to the quick mono DEM
# curves, smooth top platen, trigger square 4 mm, 20 steps to 9.9 %): half-maximum width
# normal to the band of the plastic strain gained since the peak, at the quadrature points
# (benchmarks/fem_band_scaling.py, benchmarks/results/fem_band_scaling.md). Mesh-objective:
# h = 0.5 and 0.7 mm agree to 3 % (l = 0.25) and 0.1 % (l = 0.125), h = 0.5 to 1 mm to 1 %
# (l = 0.05). Not proportional to l: FWHM / l = 69, 43, 29 at l = 0.05, 0.125, 0.25 mm, a
# power law FWHM ∝ l^0.46 (l = 0: 2.4 mm at h = 1, set by the mesh). From l ~ 0.5 mm the
# band is no single one on this 20 mm wide specimen (a diffuse wedge from the weak corner).
# the conditions of the table: workflows/calibrate.py on a quick mono DEM run
# (level peak_dilatancy: phi_p 33.1 deg, psi 12.3 deg fitted; the softening law the FEM
# biaxial default's shape), a user config for config.build_config(..., quick=True)
DEM_QUICK_SPECIMEN = {
    "geometry": {"width": 20.225594, "height": 39.438746},
    "material": {"lam": 561.0679472299614, "mu": 560.0018557630127,
                 "mu_c": 140.00046394075318, "p0": 20.0, "beta": 0.18205140944674642,
                 "psi2": 0.4406604591199373, "beta0": 0.13522853069396204,
                 "beta_res": 0.1183249643572168, "eta": 0.02},
    "loading": {"axial_strain": 0.09942736008519854},
}


def dem_quick_config(l: float, h: float, trigger: float = 4.0, n_steps: int = 20) -> dict:
    """The validated run config of BAND_WIDTH_TABLE's conditions with internal length l, element
    size h and trigger square side (mm); no field files or checkpoints (studies)."""
    from micropolar_fem.config import build_config

    user = {k: dict(v) for k, v in DEM_QUICK_SPECIMEN.items()}
    user["geometry"]["h"] = h
    user["material"]["l"] = l
    user["loading"]["n_steps"] = n_steps
    user.update(trigger={"size": trigger}, output={"grid_spacing": 0.5, "fields": False,
                                                   "checkpoint_every": 0})
    return build_config(user, quick=True)


BAND_WIDTH_TABLE = ((0.05, 3.44), (0.125, 5.32), (0.25, 7.24))  # (l mm, FWHM mm) measured
ELEMENTS_ACROSS_BAND = 7.0  # h <= FWHM / 7: within 3 % of the finer mesh (measured)


def _band_width_law() -> tuple[float, float]:
    """(a, n) of the least-squares power law FWHM = a l^n through BAND_WIDTH_TABLE."""
    l, w = np.log(np.array(BAND_WIDTH_TABLE)).T
    n, ln_a = np.polyfit(l, w, 1)
    return float(np.exp(ln_a)), float(n)


def band_width_for_internal_length(l: float) -> float:
    """FWHM (mm) of the FEM band for internal length l (mm) on the DEM-sized quick specimen:
    the power law through BAND_WIDTH_TABLE (n = 0.46, the table's points within 1 %), valid
    for l within the measured range (0.05-0.25 mm) widened by 20 % / 33 %."""
    lo, hi = 0.8 * BAND_WIDTH_TABLE[0][0], 4 / 3 * BAND_WIDTH_TABLE[-1][0]
    if not lo * (1 - 1e-9) <= l <= hi * (1 + 1e-9):
        raise ValueError(f"internal length {l} mm outside the measured range [{lo:.3g}, "
                         f"{hi:.3g}] mm of BAND_WIDTH_TABLE")
    a, n = _band_width_law()
    return float(a * l**n)


def internal_length_for_band_width(fwhm: float) -> float:
    """Internal length l (mm) whose FEM band on the DEM-sized quick specimen has this FWHM
    (mm), e.g. the DEM's band width: the inverse of `band_width_for_internal_length`. Raises
    ValueError outside the measured single-band range (about 3.1-8.3 mm)."""
    a, n = _band_width_law()
    l = float((fwhm / a) ** (1 / n))
    band_width_for_internal_length(l)  # range check
    return l


def element_size_for_band(fwhm: float) -> float:
    """Element size (mm) that resolves a band of this FWHM (mm) mesh-objectively:
    FWHM / ELEMENTS_ACROSS_BAND (measured: l = 0.25 mm, h = 0.5 and 0.7 mm agree to 3 %;
    l = 1 mm on the 40.5 mm specimen, h = 1 and 2 mm, to 1.4 %)."""
    return float(fwhm / ELEMENTS_ACROSS_BAND)
