"""The Ehlers material from the DEM's curves, calibrated at band onset.

Targets, all from the shearing-stage curves of dem.h5 (compression positive):

- E, ν: the initial slope of the deviator and of the lateral strain (plane strain:
  dq/dε_ax = E/(1 − ν²), −dε_lat/dε_ax = ν/(1 − ν));
- φ at onset: the mobilised friction sin φ = (R − 1)/(R + 1), R = σ_ax/σ_lat (five-row
  running median), at the onset strain; the continuum's peak is put there (its strain at
  the peak is fitted through the hardening scale ξ_h);
- ψ at onset: sin ψ = −dε_v/(2 dε_ax − dε_v), the least-squares slope of ε_v against ε_ax
  over `dilatancy_window` of axial strain after the onset (the dilatancy of the band that
  has just formed; later the rate decays);
- softening: the mobilised friction at the compared strain fixes the residual β_res (scale
  ξ_s kept); a curve that still hardens after the onset gets β_res = β (plastic flow at
  the onset friction), since the model's hardening law peaks once.

`micropolar_fem.calibration.fit_ehlers_to_curves` then solves β, ψ2, ξ_h and β_res so that
the model's own plane-strain element test reproduces these targets.
"""

from __future__ import annotations

import math

import numpy as np

from .onset import running_median


def mobilised_friction(curves: dict, smooth: int = 5) -> np.ndarray:
    """sin φ = (R − 1)/(R + 1) in degrees, R smoothed by a running median."""
    R = np.asarray(curves["axial_stress"], float) / np.asarray(curves["lateral_stress"], float)
    if smooth > 1 and R.size > 2 * smooth:
        R = running_median(R, smooth)
    return np.degrees(np.arcsin(np.clip((R - 1.0) / (R + 1.0), -1.0, 1.0)))


def dilatancy_at(curves: dict, strain: float, window: float, end: float | None = None) -> float:
    """ψ (deg) from the volumetric slope over [strain, strain + window] (module docstring)."""
    e = np.asarray(curves["axial_strain"], float)
    ev = np.asarray(curves["volumetric_strain"], float)
    hi = strain + window if end is None else min(strain + window, end)
    sel = (e >= strain) & (e <= hi)
    if sel.sum() < 3:
        sel = np.argsort(np.abs(e - strain))[:5]
    slope = float(np.polyfit(e[sel], ev[sel], 1)[0])   # d ev / d e1 (contraction +)
    s = -slope / (2.0 - slope)
    return math.degrees(math.asin(float(np.clip(s, -1.0, 1.0))))


def onset_targets(curves: dict, onset: float, compared: float,
                  dilatancy_window: float = 0.01) -> dict:
    """φ and ψ at onset, φ at the compared strain (module docstring)."""
    e = np.asarray(curves["axial_strain"], float)
    mob = mobilised_friction(curves)
    return {"phi": float(np.interp(onset, e, mob)),
            "psi": dilatancy_at(curves, onset, dilatancy_window, end=compared),
            "phi_end": float(np.interp(compared, e, mob)),
            "peak_strain": float(onset)}


def fit_at_onset(curves: dict, onset: float, compared: float, p: float, ell: float, base,
                 dilatancy_window: float = 0.01):
    """(EhlersParams, report): the fit of the module docstring on the curves up to the
    compared strain."""
    from micropolar_fem.calibration import fit_ehlers_to_curves

    e = np.asarray(curves["axial_strain"], float)
    k = int(np.searchsorted(e, compared, side="right"))
    c = {key: np.asarray(v)[:k] for key, v in curves.items()}
    tg = onset_targets(curves, onset, compared, dilatancy_window)
    R = c["axial_stress"] / c["lateral_stress"]
    prm, rep = fit_ehlers_to_curves(c["axial_strain"], R, c["volumetric_strain"], p,
                                    kind="biaxial", lateral_strain=c["lateral_strain"],
                                    internal_length=ell, base=base, fit_softening=True,
                                    targets=tg)
    rep["targets"] = tg
    return prm, rep
