"""Shear-band measures on the regular sampling grid of fem.h5 (no dolfinx needed).

Band width along horizontal cuts (as the paper's Fig. 6 cut): on each cut y = const in the
window, the full width at half maximum of the profile d(x) around its maximum, with d the
accumulated plastic strain gained after a reference step (the peak), which removes the
diffuse pre-peak plasticity. The band width is the median over the cuts. The default window
(0.55 - 0.85 H) crosses the upper arms of the band pair of a rough-platen specimen where they
are apart, so the width is that of the dominant arm (the one started by the trigger).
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


def band_from_h5(path, ref_step: str | None = None, step: str | None = None) -> dict:
    """Band width of the plastic-strain increment between ref_step (default: the peak of the
    load curve) and step (default: last), and the localisation index of it and of |phi|."""
    import h5py

    with h5py.File(path, "r") as f:
        steps = sorted(f["steps"])
        shape = tuple(int(v) for v in f.attrs["grid_shape"])
        H = float(f.attrs["height"])
        sp = float(f["points"].attrs["spacing"])
        ys = f["points"][:, 1].reshape(shape)[:, 0]
        if ref_step is None:
            lc = f["load_curve"]
            k_peak = int(lc["step"][int(np.argmax(lc["axial_stress"][:]))])
            cand = [s for s in steps if int(s) <= k_peak]
            ref_step = cand[-1] if cand else steps[0]
        step = step or steps[-1]
        d = (f["steps"][step]["eps_p_eq"][:] - f["steps"][ref_step]["eps_p_eq"][:]).reshape(shape)
        phi = np.abs(f["steps"][step]["phi"][:].reshape(shape))
        if "axial_strain" in f["steps"][step].attrs:
            strain = float(f["steps"][step].attrs["axial_strain"])
        else:
            strain = float("nan")
    return {"width": horizontal_band_width(d, ys, sp, H),
            "participation_width": float(np.nanmedian([
                participation_width(d[i], sp) for i, y in enumerate(ys)
                if 0.55 * H <= y <= 0.85 * H])),
            "localisation": localisation_index(d),
            "rotation_localisation": localisation_index(phi), "ref_step": ref_step,
            "step": step, "axial_strain": strain}
