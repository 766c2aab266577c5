"""Cosserat moduli from the homogenised DEM: μc and the couple modulus B (paper §3).

The continuum's elastic micropolar law (docs/ehlers_model.md §1; skw T and, with c_m = 0,
the couple stress stay elastic):

    ½(T12 − T21) = 2 μc (φ − ω),   φ − ω = ½(ε12 − ε21),   m_i = B κ_i,   B = 4 μ l²

so μc is half the slope of the homogenised skew stress against the skew strain, and B the
slope of the homogenised couple stress M̄ against the curvature, both fitted by least
squares over the REVs of one frame (κ over the band, where the curvature lives: its
flanks). A slope counts only if it is significant (two-sided p < `alpha` for a zero slope,
Student's t of Pearson's r with n − 2 degrees of freedom) and admissible (positive: an
elastic modulus); otherwise the documented default is used and the fit says why. REVs of
one diameter are too small (their couple stress points against the curvature); the
calibration fits at three diameters or more (docs/verification.md, REV-size study).
"""

from __future__ import annotations

import math

import numpy as np

ALPHA = 0.01


def linear_fit(x: np.ndarray, y: np.ndarray) -> dict:
    """Slope, intercept, Pearson r, n and the two-sided p-value of r = 0."""
    from scipy import stats

    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    n = int(x.size)
    if n < 4 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return {"slope": float("nan"), "intercept": float("nan"), "r": float("nan"),
                "n": n, "p": 1.0}
    res = stats.linregress(x, y)
    return {"slope": float(res.slope), "intercept": float(res.intercept),
            "r": float(res.rvalue), "n": n, "p": float(res.pvalue)}


def modulus_from_fit(name: str, fit: dict, factor: float, default: float,
                     default_rule: str, alpha: float = ALPHA) -> dict:
    """value = slope / factor if the fit is significant and positive, else the default."""
    value = fit["slope"] / factor
    significant = bool(np.isfinite(fit["r"]) and fit["p"] < alpha)
    admissible = bool(np.isfinite(value) and value > 0)
    out = {"name": name, "fit_value": value if np.isfinite(value) else None, **fit,
           "sign": ("+" if fit["slope"] > 0 else "-") if np.isfinite(fit["slope"]) else None,
           "significant": significant}
    if significant and admissible:
        return {**out, "value": float(value), "source": "fit", "why": ""}
    why = (f"the fit is not significant (r = {fit['r']:.3g}, p = {fit['p']:.2g} >= "
           f"{alpha}, n = {fit['n']})" if not significant else
           f"the fitted slope is negative (r = {fit['r']:.3g}): not an elastic modulus")
    return {**out, "value": float(default), "source": "default",
            "why": f"{why}; default {default_rule}"}


def band_mask(x: np.ndarray, bands, half_width: float = 1.0) -> np.ndarray:
    """REVs within `half_width` FWHM of the centre line of any of `bands` (common.band.Band)."""
    x = np.asarray(x, float)[:, :2]
    m = np.zeros(len(x), bool)
    for b in bands:
        d = (x - np.asarray(b.centre)) @ b.normal
        m |= np.abs(d) <= half_width * b.width
    return m


def fit_cosserat_moduli(rev: dict, mu: float, *, in_band: np.ndarray | None = None,
                        mu_c_default: float | None = None, alpha: float = ALPHA) -> dict:
    """μc and B (and l_B = sqrt(B / 4μ)) from one homogenised frame.

    rev: homogenisation output (`T`, `eps`, `Mbar`, `kappa`, `valid`; 2-d); mu: the
    continuum's shear modulus (N/mm²); in_band: REV mask for the couple fit (default all);
    mu_c_default: the fallback μc (default μ/4, the FEM's default ratio)."""
    v = np.asarray(rev["valid"], bool)
    T, eps = np.asarray(rev["T"])[v], np.asarray(rev["eps"])[v]
    skew = 0.5 * (T[:, 0, 1] - T[:, 1, 0])
    rel_rot = 0.5 * (eps[:, 0, 1] - eps[:, 1, 0])
    mu_c = modulus_from_fit("mu_c", linear_fit(rel_rot, skew), 2.0,
                            mu / 4.0 if mu_c_default is None else mu_c_default,
                            "mu_c = mu/4" if mu_c_default is None else
                            f"mu_c = {mu_c_default:.4g} N/mm^2", alpha)
    sel = np.ones(v.sum(), bool) if in_band is None else np.asarray(in_band, bool)[v]
    M, k = np.asarray(rev["Mbar"])[v][sel], np.asarray(rev["kappa"])[v][sel]
    B = modulus_from_fit("couple_modulus", linear_fit(k.ravel(), M.ravel()), 1.0,
                         float("nan"), "none: l from the band width alone", alpha)
    B["n_band"] = int(sel.sum())
    l_B = (math.sqrt(B["value"] / (4.0 * mu)) if B["source"] == "fit" else None)
    return {"mu_c": mu_c, "couple_modulus": B, "l_from_B": l_B, "mu": mu}
