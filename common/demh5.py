"""The conventions of a biaxial dem.h5, read in one place (docs/file-formats.md).

- Frames are `/frames/NNNNNN`, numbered in write order; frame 0 is the as-packed state.
- The consolidated state is the first frame whose `stage` attribute is "shearing": every
  kinematic quantity of the comparison (u, phi, strain, curvature) is measured from it.
- `/history` is compression positive (axial strain and stresses; `volumetric_strain`
  positive in compaction); its `stage` column is 1 while shearing.

`shearing_curves` gives the lab curves of the shearing stage re-zeroed at the consolidated
frame, the input of every calibration. Only h5py and numpy: `dem` (plots, `info`),
`homogenisation`, `calibration` and `workflows` all read through here.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np


def frame_names(f: h5py.File) -> list[str]:
    """Frame group names in write order."""
    return sorted(f["frames"], key=int)


def frame_group(f: h5py.File, number: int) -> h5py.Group:
    """The group of frame `number` (names are zero-padded; matched by value)."""
    for name in f["frames"]:
        if int(name) == int(number):
            return f["frames"][name]
    raise KeyError(f"{f.filename}: no frame {number}")


def consolidated_frame(dem_h5) -> int:
    """Number of the consolidated frame (module docstring). ValueError if the run never
    reached shearing."""
    with h5py.File(dem_h5, "r") as f:
        for name in frame_names(f):
            if f["frames"][name].attrs.get("stage", "") == "shearing":
                return int(name)
    raise ValueError(f"{dem_h5}: no frame with stage 'shearing' (consolidation unfinished?)")


def frame_strains(dem_h5) -> dict[int, float]:
    """Axial strain of every shearing frame, re-zeroed at the consolidated frame."""
    n0 = consolidated_frame(dem_h5)
    with h5py.File(dem_h5, "r") as f:
        e = {int(k): float(f["frames"][k].attrs.get("axial_strain", np.nan))
             for k in frame_names(f) if int(k) >= n0}
    return {k: v - e[n0] for k, v in e.items()}


def run_config(dem_h5) -> dict:
    """The scene config stored with the run (JSON root attribute `config`)."""
    with h5py.File(dem_h5, "r") as f:
        return json.loads(f.attrs.get("config", "{}"))


def shearing_curves(dem_h5) -> dict[str, np.ndarray]:
    """Compression-positive curves of the shearing stage from the consolidated frame on,
    strains re-zeroed there; lateral strain of the plane-strain specimen ε_lat = ε_v − ε_ax."""
    n0 = consolidated_frame(dem_h5)
    with h5py.File(dem_h5, "r") as f:
        h = f["history"]
        e1 = h["axial_strain"][()]
        sa, sl = h["axial_stress"][()], h["lateral_stress"][()]
        ev = h["volumetric_strain"][()]
        st = h["stage"][()] if "stage" in h else np.ones_like(e1)
        t = h["t"][()] if "t" in h else np.zeros_like(e1)
        t0 = float(frame_group(f, n0).attrs.get("t", -np.inf)) if "t" in h else -np.inf
        extra = {k: h[k][()] for k in ("n_contacts", "coordination") if k in h}
    sel = (st >= 1) & (t >= t0 - 1e-9 * max(abs(t0), 1.0))
    if sel.sum() < 5:
        sel = np.ones_like(e1, bool)
    e1, sa, sl, ev = e1[sel], sa[sel], sl[sel], ev[sel]
    e1, ev = e1 - e1[0], ev - ev[0]
    out = {"axial_strain": e1, "axial_stress": sa, "lateral_stress": sl,
           "volumetric_strain": ev, "lateral_strain": ev - e1}
    out.update({k: v[sel] for k, v in extra.items()})
    return out


def specimen_extent(dem_h5, frame: int | None = None) -> dict:
    """W × H of the particle extent (mm) at `frame` (default: the consolidated one), mean
    grain diameter, confining pressure of the run's config."""
    n0 = consolidated_frame(dem_h5) if frame is None else int(frame)
    with h5py.File(dem_h5, "r") as f:
        r = f["particles/radius"][()]
        x = frame_group(f, n0)["x"][()]
        cfg = json.loads(f.attrs.get("config", "{}"))
    lo, hi = (x[:, :2] - r[:, None]).min(0), (x[:, :2] + r[:, None]).max(0)
    return {"width": float(hi[0] - lo[0]), "height": float(hi[1] - lo[1]),
            "mean_diameter": float(2 * r.mean()),
            "pressure": float(cfg.get("loading", {}).get("pressure", 20.0)), "frame": n0}


def status(dem_h5) -> str | None:
    """The run's `status` attribute ("complete", "diverged: ..."); None without the file."""
    if not Path(dem_h5).is_file():
        return None
    with h5py.File(dem_h5, "r") as f:
        return str(f.attrs.get("status", "complete"))
