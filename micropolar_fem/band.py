"""Shear-band measures on the regular sampling grid of fem.h5 (no dolfinx needed).

Band width along horizontal cuts (as the paper's Fig. 6 cut): on each cut y = const in the
middle of the specimen, the participation width of the plastic-strain increment profile
    w = (int d(x) dx)^2 / int d(x)^2 dx
(a top-hat of width b gives b; a Gaussian of deviation s gives 2 sqrt(pi) s), with d the
accumulated plastic strain gained after a reference step (the peak), which removes the
diffuse pre-peak plasticity. The band width is the median over the cuts.
"""

from __future__ import annotations

import numpy as np


def participation_width(profile: np.ndarray, dx: float) -> float:
    d = np.clip(np.nan_to_num(profile), 0.0, None)
    s2 = float(np.sum(d * d))
    return float(np.sum(d) ** 2 / s2 * dx) if s2 > 0 else float("nan")


def horizontal_band_width(field: np.ndarray, ys: np.ndarray, spacing: float, height: float,
                          window: tuple[float, float] = (0.3, 0.7)) -> float:
    """Median participation width of the rows of `field` (shape (ny, nx)) in the window."""
    rows = [participation_width(field[i], spacing) for i, y in enumerate(ys)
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
    return {"width": horizontal_band_width(d, ys, sp, H), "localisation": localisation_index(d),
            "rotation_localisation": localisation_index(phi), "ref_step": ref_step,
            "step": step, "axial_strain": strain}
