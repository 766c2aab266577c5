"""The internal length l as an inverse problem: FEM reruns until the FEM's band is as wide as
the DEM's.

Both widths are measured the same way (`comparison.band_width`): the FWHM normal to the
dominant band of the shear strain √(((ε11 − ε22)/2)² + ε12²), the FEM seen through the DEM's
REV window at the DEM's REV centres, at the compared axial strain, by the one detector
(common/band.py). The FEM's width grows with l as w ≈ C l^a (a ≈ 0.46 measured on the
DEM-sized specimen, docs/verification.md), so the update is a secant step in log–log:

    l_{k+1} = l_k (w_DEM / w_k)^(1/a_k),   a_0 = `exponent`,
    a_k = ln(w_k / w_{k−1}) / ln(l_k / l_{k−1}) from the second step, at most 1.5,

with the prior `exponent` again where a_k < 0.1: a band that does not widen with l (the
mesh sets its width, or the detector's scatter is larger than the change) says nothing
about the slope, and a secant through it would throw l to a bound (at full size the
polydisperse band narrowed from 3.0 to 2.4 mm between l = 0.02 and 0.04 mm, and a clipped
a = 0.1 sent l to 5 mm, where the FEM formed no band). A step changes l by at most a
factor MAX_STEP, and l stays in [l_min, l_max]. The loop stops when |w_k / w_DEM − 1| <=
`tol` ("converged"), after `max_iter` FEM runs ("iteration cap"), or when the step would
leave the bounds from a bound already run ("bound"); the run whose ratio is nearest 1 is
the result, and every iteration is recorded (l, width, width ratio w_DEM / w_k).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

MAX_STEP = 10.0     # largest factor on l in one step


def solve_internal_length(target_width: float, width_of: Callable[[float], float], l0: float,
                          *, tol: float = 0.05, max_iter: int = 5, exponent: float = 0.46,
                          bounds: tuple[float, float] = (1e-3, 1e3),
                          log: Callable[[str], None] | None = None) -> dict:
    """Iterate l (module docstring); `width_of(l)` runs the FEM and returns its band width
    (NaN: no band). Returns {l, converged, stop, iterations: [{l, width, width_ratio}]}."""
    if not (target_width > 0 and l0 > 0):
        raise ValueError(f"target width {target_width} and l0 {l0} must be > 0")
    lo, hi = bounds
    ell = float(min(max(l0, lo), hi))
    its: list[dict] = []
    stop = "iteration cap"
    for k in range(max_iter):
        w = float(width_of(ell))
        its.append({"l": ell, "width": w, "width_ratio": target_width / w if w > 0 else None})
        if log:
            log(f"internal length {k + 1}/{max_iter}: l = {ell:.4g} mm -> FEM band "
                f"{w:.4g} mm (DEM {target_width:.4g} mm)")
        if not (np.isfinite(w) and w > 0):
            stop = "the FEM formed no band"
            break
        if abs(w / target_width - 1.0) <= tol:
            stop = "converged"
            break
        a = exponent
        good = [i for i in its if i["width_ratio"] is not None]
        if len(good) >= 2 and good[-1]["l"] != good[-2]["l"]:
            a_k = math.log(good[-1]["width"] / good[-2]["width"]) / math.log(
                good[-1]["l"] / good[-2]["l"])
            a = min(a_k, 1.5) if np.isfinite(a_k) and a_k >= 0.1 else exponent
        step = min(max((target_width / w) ** (1.0 / a), 1.0 / MAX_STEP), MAX_STEP)
        new = float(min(max(ell * step, lo), hi))
        if new == ell:
            stop = "bound"
            break
        ell = new
    scored = [i for i in its if i["width_ratio"] is not None]
    best = (min(scored, key=lambda i: abs(math.log(i["width_ratio"]))) if scored else its[-1])
    return {"l": best["l"], "width": best["width"], "width_ratio": best["width_ratio"],
            "converged": stop == "converged", "stop": stop, "tolerance": tol,
            "max_iter": max_iter, "iterations": its}
