"""Periodic boxes: minimum images along the periodic axes (the dem.h5 contract's root
attributes `box_lo`, `box_hi`, `periodic`; docs/dem_engine.md, docs/homogenisation.md).

A box is described to the kernels by its period, one length per axis: box_hi - box_lo
along a periodic axis, 0 along the others (no image there).
"""

from __future__ import annotations

import numpy as np
from numba import njit


def box_period(box_lo, box_hi, periodic) -> np.ndarray:
    """The period (D,) of the box: box_hi - box_lo where periodic, 0 elsewhere."""
    lo = np.asarray(box_lo, dtype=np.float64).reshape(-1)
    hi = np.asarray(box_hi, dtype=np.float64).reshape(-1)
    per = np.asarray(periodic, dtype=bool).reshape(-1)
    return np.where(per, hi - lo, 0.0)


def minimum_image(d: np.ndarray, period: np.ndarray) -> np.ndarray:
    """The separations d (..., D) reduced to their nearest images (a copy)."""
    d = np.array(d, dtype=np.float64)
    for k, L in enumerate(np.asarray(period, dtype=np.float64)):
        if L > 0.0:
            d[..., k] -= L * np.rint(d[..., k] / L)
    return d


@njit(cache=True, inline="always")
def nearest_image(e, L):
    """A separation e along an axis of period L (0: not periodic) reduced to its nearest
    image, |e| <= L/2."""
    if L > 0.0:
        return e - L * np.rint(e / L)
    return e


def wrap_into_box(x: np.ndarray, box_lo, period: np.ndarray) -> np.ndarray:
    """Positions (N, D) moved by whole periods into [box_lo, box_lo + L) along the
    periodic axes (a copy; the other axes as they are)."""
    x = np.array(x, dtype=np.float64)
    lo = np.asarray(box_lo, dtype=np.float64).reshape(-1)
    for k, L in enumerate(np.asarray(period, dtype=np.float64)):
        if L > 0.0:
            x[:, k] = lo[k] + np.mod(x[:, k] - lo[k], L)
            x[x[:, k] >= lo[k] + L, k] = lo[k]  # mod's round-up to exactly L
    return x
