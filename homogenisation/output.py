"""homog.h5 (docs/design.md §4) with an XDMF sidecar, written atomically (common.h5meta)."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from common.config import ConfigError
from common.h5meta import atomic_h5, input_h5
from common.progress import Progress
from common.xdmf import Field, Frame, write_point_cloud_xdmf

from .api import REFERENCES, reference_frame, rev_radius, select_centres, work_since
from .averaging import VOLUMES, homogenise
from .demfile import open_dem, select_frames
from .fields import derived_fields, interpolate_to_grid

FORMAT_VERSION = "homog-1.0"
CONTRACT = ("centre", "x", "volume", "n_particles", "n_boundary", "T", "M", "Mbar", "eps",
            "kappa", "phi", "residual_force", "residual_moment", "valid")
EXTRA = ("x_centre", "volume_polygon", "volume_tessellation", "T_sym", "T_skew", "pressure",
         "q", "skew_stress", "couple_stress", "eps_vol", "eps_dev", "skew_strain",
         "curvature", "dissipation")


def validate_run(dem_h5, rev_size=1.0, frames="all", centres="all", grid=None,
                 reference="first", volume="polygon", grid_width=None):
    """Every input checked before any work: returns (dem, frame numbers, d)."""
    dem = open_dem(dem_h5)
    nums = select_frames(dem, frames)
    d = rev_radius(dem, rev_size)
    if volume not in VOLUMES:
        raise ConfigError("--volume", volume, "one of " + ", ".join(VOLUMES))
    if reference not in REFERENCES:
        try:
            ref = int(reference)
        except (TypeError, ValueError) as err:
            raise ConfigError("--reference", reference, "first, previous, x0 or a stored "
                              "frame number") from err
        if ref not in dem.frame_numbers:
            raise ConfigError("--reference", reference, "a stored frame number")
    if reference == "x0" and not np.all(np.isfinite(dem.x0)):
        raise ConfigError("--reference", "x0", "first or previous (no /particles/x0)")
    if grid_width is not None and grid is None:
        raise ConfigError("--grid-width", grid_width, "only together with --grid (the width "
                          "of the grid's Gaussian kernel)")
    for name, val in (("--grid", grid), ("--grid-width", grid_width)):
        if val is not None and not (np.isfinite(val) and val > 0):
            raise ConfigError(name, val, "a spacing > 0 (mm)")
    if isinstance(centres, str) and centres.startswith("grid:"):
        select_centres(dem, centres, dem.read_frame(nums[0]).x)
    else:
        select_centres(dem, centres)
    return dem, nums, d


def run(dem_h5, out, rev_size=1.0, frames="all", centres="all", grid=None,
        reference="first", volume="polygon", grid_width=None, progress=True) -> Path:
    """Homogenise the chosen frames of `dem_h5` into `out` (homog.h5) + `out`.xdmf."""
    dem, nums, d = validate_run(dem_h5, rev_size, frames, centres, grid, reference, volume,
                                grid_width)
    out = Path(out)
    cfg = dict(dem_h5=str(dem.path), rev_size=rev_size, frames=frames, centres=centres,
               grid=grid, grid_width=grid_width, reference=reference, volume=volume)
    bar = Progress("homogenise", len(nums), enabled=progress)
    xdmf_frames = []
    with atomic_h5(out, FORMAT_VERSION, config=cfg, source=str(dem.path.resolve()),
                   rev_size=float(rev_size), rev_radius=d, dim=dem.dim,
                   thickness=dem.thickness, volume_definition=volume,
                   reference=str(reference)) as f:
        prev = None
        for k, num in enumerate(nums):
            fr = dem.read_frame(num)
            ref = None if reference == "x0" else reference_frame(dem, num, reference, prev)
            x_ref = dem.x0 if ref is None else ref.x
            phi_ref = None if ref is None else ref.phi
            ids = select_centres(dem, centres, fr.x)
            res = homogenise(fr.x, dem.radius, fr.phi, fr.pair, fr.kind, fr.force, fr.point,
                             u=fr.x - x_ref, phi_ref=phi_ref, d=d, centres=ids,
                             thickness=dem.thickness, volume=volume,
                             dissipation=work_since(fr, ref), box=dem.box)
            res.pop("_members")
            res.update(derived_fields(res))
            g = f.create_group(f"frames/{num:06d}")
            g.attrs["t"] = fr.t
            g.attrs["axial_strain"] = fr.axial_strain
            g.attrs["reference_frame"] = -1 if ref is None else ref.number
            for key in CONTRACT + EXTRA:
                if key in res:
                    g.create_dataset(key, data=res[key])
            if grid is not None:
                gr = interpolate_to_grid(res, grid, grid_width)
                gg = g.create_group("grid")
                gg.attrs["kernel"] = "gaussian-shepard"
                gg.attrs["width"] = float(grid_width or grid)
                for key, val in gr.items():
                    gg.create_dataset(key, data=val)
            xdmf_frames.append((num, fr.t, res["x"].shape[0], set(g)))
            prev = num
            bar.update(k + 1, frame=num, valid=f"{res['valid'].mean():.2f}")
    write_xdmf(out, dem.dim, xdmf_frames)
    bar.done()
    return out


def write_xdmf(path: Path, dim: int, frames) -> None:
    """Point clouds of REV centroids with their fields, one temporal grid entry per frame;
    `frames` holds (number, t, n_revs, names of the stored datasets)."""
    R = 1 if dim == 2 else 3
    shapes = {"volume": (), "pressure": (), "q": (), "skew_stress": (), "couple_stress": (),
              "eps_vol": (), "eps_dev": (), "skew_strain": (), "curvature": (),
              "residual_force": (), "residual_moment": (), "dissipation": (),
              "T": (dim, dim), "eps": (dim, dim), "Mbar": (dim,) if dim == 2 else (3, 3),
              "kappa": (dim,) if dim == 2 else (3, 3), "phi": (R,)}
    grids = []
    for num, t, n, stored in frames:
        grp = f"/frames/{num:06d}"
        fields = tuple(Field(key, f"{grp}/{key}", shp) for key, shp in shapes.items()
                       if key in stored)
        grids.append(Frame(f"frame{num:06d}", t if np.isfinite(t) else num, n, f"{grp}/x",
                           dim, fields))
    write_point_cloud_xdmf(Path(path).with_suffix(".xdmf"), Path(path).name, grids, "revs")


def read_homog(path, frame=None) -> dict:
    """One frame (default: the last) of a homog.h5 as arrays, with 'frame', 'attrs' and,
    when stored, 'grid'."""
    path = Path(path)
    with input_h5(path, "homog_h5", "homog.h5") as f:
        fv = str(f.attrs.get("format_version", ""))
        if fv.split(".")[0] != FORMAT_VERSION.split(".")[0] or "frames" not in f:
            raise ConfigError(f"{path}:format_version", fv, f"a homog.h5 of format "
                              f"{FORMAT_VERSION}")
        nums = sorted(int(k) for k in f["frames"])
        if frame is None:
            frame = nums[-1]
        if int(frame) not in nums:
            raise ConfigError("--frame", frame, f"a stored frame ({nums[0]}..{nums[-1]})")
        g = f[f"frames/{int(frame):06d}"]
        out = {k: g[k][...] for k in g if isinstance(g[k], h5py.Dataset)}
        if "grid" in g:
            out["grid"] = {k: g["grid"][k][...] for k in g["grid"]}
        out["frame"] = int(frame)
        out["attrs"] = dict(f.attrs) | {f"frame_{k}": v for k, v in g.attrs.items()}
        out["frames"] = nums
    return out
