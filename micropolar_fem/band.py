"""Shear-band measures on the regular sampling grid of fem.h5 (no dolfinx needed).

Band width along horizontal cuts (as the paper's Fig. 6 cut): on each cut y = const in the
window, the full width at half maximum of the profile d(x) around its maximum, with d the
accumulated plastic strain gained after a reference step (the peak), which removes the
diffuse pre-peak plasticity. The band width is the median over the cuts. The default window
(0.55 - 0.85 H) crosses the single band of the default specimen (smooth top platen) away from
the trigger zone and the platens; with two rough platens it crosses the upper arms of the band
pair where they are apart, so the width is that of the dominant arm. The width is measured
along x: the band's normal width is this times sin(inclination).
"""

from __future__ import annotations

import numpy as np


def participation_width(profile: np.ndarray, dx: float) -> float:
    d = np.clip(np.nan_to_num(profile), 0.0, None)
    s2 = float(np.sum(d * d))
    return float(np.sum(d) ** 2 / s2 * dx) if s2 > 0 else float("nan")


def half_max_width(profile: np.ndarray, dx: float) -> float:
    """Width of the contiguous run of samples around the maximum with d >= max/2, with the
    half-maximum crossings interpolated linearly between samples."""
    d = np.nan_to_num(profile)
    k = int(np.argmax(d))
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
