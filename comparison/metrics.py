"""Agreement of two profiles sampled at the same points of a cut.

Each profile f(s) is normalised as f̂ = (f − b)/A with b its median along the cut (the
far-field level outside a narrow band) and A = max|f − b| (so max|f̂| = 1, sign kept: a
sign difference between the models shows as a negative correlation). On the pair (f̂_dem,
f̂_fem), over the points where both are finite:

- `peak_offset` = s_peak(dem) − s_peak(fem) (mm), s_peak the position of max|f̂| refined by
  a three-point parabola;
- `width_ratio` = FWHM(dem)/FWHM(fem), FWHM of |f̂| around its peak at half of the peak;
- `correlation`: Pearson correlation coefficient of f̂_dem and f̂_fem;
- `l2`: root-mean-square distance √(mean (f̂_dem − f̂_fem)²) (0 identical, √2 ≈ 1.41 for
  opposite unit peaks; comparable across quantities because of the normalisation);
- `peak_sign_agrees`: the signs of f − b at the peaks agree;
- `amplitude_ratio` = A(dem)/A(fem), the band's magnitude against the continuum's;
- `lag`: the shift of f̂_dem against f̂_fem (mm) that maximises their cross-correlation
  (parabola-refined); for two-lobed profiles (curvature, couple stress across a band) it is
  the robust offset where `peak_offset` may jump between lobes;
- `correlation_dem_smoothed` (with `smooth` = L > 0): the correlation after a Gaussian
  filter of standard deviation L along the cut on the DEM profile (compare: L = the REV
  radius, one grain): the homogenised couple stress and curvature change sign every ~1 grain
  across a band, noise that a continuum profile cannot follow; the raw `correlation` stays
  the score, this one says how much of the disagreement is that noise.
"""

from __future__ import annotations

import numpy as np

from common.band import fwhm


def normalise(f: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(f̂, b, A) with f̂ = (f − b)/A, b = median, A = max|f − b| (A = 0: f̂ = 0)."""
    f = np.asarray(f, float)
    b = float(np.nanmedian(f))
    A = float(np.nanmax(np.abs(f - b))) if np.isfinite(f).any() else 0.0
    if not A > 0:
        return np.zeros_like(f), b, 0.0
    return (f - b) / A, b, A


def peak_position(s: np.ndarray, fhat: np.ndarray) -> float:
    a = np.abs(fhat)
    k = int(np.nanargmax(a))
    if 0 < k < len(s) - 1 and np.isfinite(a[k - 1:k + 2]).all():
        f0, f1, f2 = a[k - 1], a[k], a[k + 1]
        den = f0 - 2 * f1 + f2
        if den < 0:
            shift = float(np.clip(0.5 * (f0 - f2) / den, -0.5, 0.5))
            return float(s[k] + shift * 0.5 * (s[k + 1] - s[k - 1]))
    return float(s[k])


def profile_width(s: np.ndarray, fhat: np.ndarray) -> float:
    """FWHM of |f̂| (background 0 by construction of f̂)."""
    return fwhm(s, np.abs(fhat), background=0.0)


def xcorr_lag(s: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Shift L (in units of s, uniform spacing) maximising Σ a(s) b(s − L)."""
    h = float(np.mean(np.diff(s)))
    n = len(s)
    # the profiles are normalised (background removed): no mean removal, which would bias the
    # lag through the changing overlap of the windows
    c = np.correlate(a, b, mode="full")   # lags −(n−1) .. n−1
    k = int(np.argmax(c))
    shift = 0.0
    if 0 < k < len(c) - 1:
        den = c[k - 1] - 2 * c[k] + c[k + 1]
        if den < 0:
            shift = float(np.clip(0.5 * (c[k - 1] - c[k + 1]) / den, -0.5, 0.5))
    return (k - (n - 1) + shift) * h


def smoothed(s: np.ndarray, f: np.ndarray, length: float) -> np.ndarray:
    """f filtered by a Gaussian of standard deviation `length` along s (uniform spacing;
    the ends reflected, so a constant stays constant)."""
    from scipy.ndimage import gaussian_filter1d
    h = float(np.mean(np.diff(s)))
    return gaussian_filter1d(np.asarray(f, float), length / h, mode="reflect")


def agreement(s: np.ndarray, dem: np.ndarray, fem: np.ndarray,
              smooth: float | None = None) -> dict:
    """Metrics of the module docstring for one quantity."""
    s = np.asarray(s, float)
    ok = np.isfinite(dem) & np.isfinite(fem)
    if ok.sum() < 3:
        return {"n_points": int(ok.sum()), "peak_offset": None, "width_ratio": None,
                "correlation": None, "l2": None, "peak_sign_agrees": None}
    idx = np.flatnonzero(ok)
    contiguous = bool(np.all(np.diff(idx) == 1))    # uniform spacing kept for the lag
    s, dem, fem = s[ok], np.asarray(dem, float)[ok], np.asarray(fem, float)[ok]
    dn, db, da = normalise(dem)
    fn, fb, fa = normalise(fem)
    out = {"n_points": int(ok.sum()), "dem_background": db, "dem_amplitude": da,
           "fem_background": fb, "fem_amplitude": fa,
           "amplitude_ratio": da / fa if fa > 0 else None}
    if da == 0 or fa == 0:
        out.update(peak_offset=None, width_ratio=None, correlation=None,
                   l2=float(np.sqrt(np.mean((dn - fn) ** 2))), peak_sign_agrees=None)
        return out
    sp_d, sp_f = peak_position(s, dn), peak_position(s, fn)
    w_d, w_f = profile_width(s, dn), profile_width(s, fn)
    corr = float(np.corrcoef(dn, fn)[0, 1]) if dn.std() > 0 and fn.std() > 0 else None
    kd, kf = int(np.argmax(np.abs(dn))), int(np.argmax(np.abs(fn)))
    out.update(
        peak_dem=sp_d, peak_fem=sp_f, peak_offset=sp_d - sp_f,
        width_dem=w_d, width_fem=w_f,
        width_ratio=(w_d / w_f) if np.isfinite(w_d) and np.isfinite(w_f) and w_f > 0 else None,
        correlation=corr, l2=float(np.sqrt(np.mean((dn - fn) ** 2))),
        peak_sign_agrees=bool(np.sign(dn[kd]) == np.sign(fn[kf])),
        lag=xcorr_lag(s, dn, fn) if contiguous else None,
    )
    if smooth and contiguous and fn.std() > 0:
        ds = normalise(smoothed(s, dem, smooth))[0]
        out["correlation_dem_smoothed"] = (float(np.corrcoef(ds, fn)[0, 1]) if ds.std() > 0
                                           else None)
        out["smoothing_length"] = float(smooth)
    return out
