"""Where the DEM is calibrated and compared: band onset and lattice collapse.

A biaxial DEM specimen passes three states that matter here:

1. homogeneous deformation (elastic, then diffuse plasticity);
2. **band onset**: the deformation concentrates in a band. The stress ratio at onset, not
   at its maximum, is the friction the continuum must localise at (docs/design.md §8);
3. **collapse** (a monodisperse lattice, or a small specimen): the deviator drops by a large
   fraction within a small strain as the contact network rearranges (quick mono run: the
   mean normal force falls from 41 to 13 N, the contact count jumps from 1832 to 2366).
   No continuum describes that state; the compared frame is the last one before it.

Onset rule (`band_onset`). For each stored shearing frame k the homogeniser gives the
deviatoric strain Δε_dev accumulated since the frame one strain `window` earlier (0.5 % of
axial strain by default; at least one frame), on REVs of one mean diameter on a grid of
centres one diameter apart (`strain_concentration`). Its concentration

    C_k = mean of the largest 10 % of Δε_dev / mean of all Δε_dev

is ≈ 1 for homogeneous deformation and ≈ 1/(band area fraction) once a band carries it.
The window is there for polydisperse packings: over one frame interval their non-affine
grain-scale fluctuations alone give C ≈ 3, and these partly cancel over a window while a
band's strain accumulates. Each window is placed at its mid strain. With C_lo the median
of the first fifth of the windows (at least two) and C_hi the maximum of the three-point
running median of the windows that end before the collapse, the onset is the mid strain of
the first window whose C and that of the next `persist` − 1 windows all reach the half
level C_lo + (C_hi − C_lo)/2 (resolution: the frame spacing). If C_hi < `min_rise` × C_lo
the specimen never localised and there is no onset.

Collapse rule (`collapse_strain`): the first history row whose deviator is below
(1 − `drop`) × its maximum over the preceding `window` of axial strain, that maximum being
a loaded state (at least `min_level` × the largest deviator of the test; the servo's
transient at the start of shearing dips by more than `drop` at a few % of the peak).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

TOP_FRACTION = 0.1


def concentration(values: np.ndarray, top: float = TOP_FRACTION) -> float:
    """Mean of the largest `top` fraction of |values| over the mean of all (≥ 1)."""
    v = np.abs(np.asarray(values, float))
    v = v[np.isfinite(v)]
    if v.size == 0 or not v.mean() > 0:
        return float("nan")
    k = max(1, int(round(top * v.size)))
    return float(np.partition(v, v.size - k)[v.size - k:].mean() / v.mean())


def strain_concentration(dem_h5, rev_size: float = 1.0, spacing: float | None = None,
                         window: float = 0.005) -> dict:
    """C_k (module docstring) of every strain window of the shearing stage of a dem.h5.

    Returns arrays `frame` (end frame of each window), `strain` (its mid axial strain,
    re-zeroed at the consolidated frame), `strain_start`, `strain_end`, `concentration`."""
    from common.demh5 import frame_strains
    from homogenisation import homogenise_frame, open_dem

    strains = frame_strains(dem_h5)
    dem = open_dem(dem_h5)
    frames = sorted(strains)
    S = float(spacing) if spacing else 2.0 * float(dem.radius.mean())
    out = {"frame": [], "strain": [], "strain_start": [], "strain_end": [], "concentration": []}
    for i, b in enumerate(frames[1:], 1):
        earlier = [a for a in frames[:i] if strains[a] <= strains[b] - window + 1e-12]
        a = earlier[-1] if earlier else frames[0]
        rev = homogenise_frame(dem, b, rev_size=rev_size, centres=f"grid:{S}", reference=a)
        out["frame"].append(b)
        out["strain"].append(0.5 * (strains[a] + strains[b]))
        out["strain_start"].append(strains[a])
        out["strain_end"].append(strains[b])
        out["concentration"].append(concentration(rev["eps_dev"][rev["valid"]]))
    return {k: np.asarray(v) for k, v in out.items()}


@dataclass
class Onset:
    strain: float | None        # axial strain at onset (mid strain of the onset window)
    index: int | None           # index of the onset window
    level: float                # half level C_lo + (C_hi - C_lo)/2
    baseline: float             # C_lo
    plateau: float              # C_hi
    rule: str

    def to_json(self) -> dict:
        return asdict(self)


def running_median(x: np.ndarray, k: int = 3) -> np.ndarray:
    h = k // 2
    return np.array([np.median(x[max(0, i - h): i + h + 1]) for i in range(len(x))])


def band_onset(strain, conc, *, end_strain: float | None = None, persist: int = 2,
               min_rise: float = 1.5, ends=None) -> Onset:
    """The onset of localisation from a concentration curve C(ε) (module docstring);
    windows ending (`ends`, default `strain`) after `end_strain` (the collapse) are
    ignored."""
    e, c = np.asarray(strain, float), np.asarray(conc, float)
    ends = e if ends is None else np.asarray(ends, float)
    keep = np.isfinite(c) & (ends <= (np.inf if end_strain is None else end_strain))
    e, c = e[keep], c[keep]
    idx = np.flatnonzero(keep)
    rule = (f"first of {persist} windows at C >= C_lo + (C_hi - C_lo)/2; C = top "
            f"{TOP_FRACTION:.0%} / mean of the deviatoric strain over a strain window")
    if c.size < 4:
        return Onset(None, None, float("nan"), float("nan"), float("nan"),
                     rule + f": only {c.size} windows")
    lo = float(np.median(c[: max(2, c.size // 5)]))
    hi = float(running_median(c).max())
    level = lo + 0.5 * (hi - lo)
    if hi < min_rise * lo:
        return Onset(None, None, level, lo, hi,
                     rule + f": no localisation (C_hi = {hi:.3g} < {min_rise} C_lo)")
    above = c >= level
    for k in range(c.size - persist + 1):
        if above[k: k + persist].all():
            return Onset(float(e[k]), int(idx[k]), level, lo, hi, rule)
    k = int(np.argmax(above))
    return Onset(float(e[k]), int(idx[k]), level, lo, hi, rule + " (last windows)")


def collapse_strain(curves: dict, drop: float = 0.3, window: float = 0.005,
                    min_level: float = 0.5) -> float | None:
    """Axial strain of the first collapse (module docstring), None if none."""
    e = np.asarray(curves["axial_strain"], float)
    q = np.asarray(curves["axial_stress"], float) - np.asarray(curves["lateral_stress"], float)
    loaded = min_level * np.nanmax(q)
    for i in range(1, e.size):
        j0 = int(np.searchsorted(e, e[i] - window))
        qmax = q[j0:i].max() if i > j0 else q[i - 1]
        if qmax >= loaded and qmax > 0 and q[i] < (1.0 - drop) * qmax:
            return float(e[i])
    return None


def compared_frame(strains: dict[int, float], collapse: float | None,
                   onset: float | None = None) -> int:
    """The stored frame compared with the continuum: the last before the collapse (the
    last frame without one); never before the onset frame."""
    frames = sorted(strains)
    ok = [k for k in frames if collapse is None or strains[k] < collapse]
    k = ok[-1] if ok else frames[-1]
    if onset is not None:
        after = [j for j in frames if strains[j] >= onset - 1e-12]
        if after and strains[k] < strains[after[0]]:
            k = after[0]
    return k
