"""Reading a dem.h5 through the file contract of docs/design.md §4 only (never `import dem`).

A file written by another DEM code works once it has this layout. Checked on open: the
format_version (dem-1.x; a bare 1.x is accepted too), `dim`, `/particles/radius`, `/frames`; per frame the
arrays `x`, `phi`, `pair`, `force`, `point`, `kind`. Contact rows: `force` acts on
`pair[:, 0]`, the opposite on `pair[:, 1]` when that id is >= 0 (a particle); kinds
0 particle contact, 1 wall/platen, 2 membrane link, 3 pressure load. A periodic box is
given by the root attributes `box_lo`, `box_hi` (D floats) and `periodic` (D flags 0/1;
absent: no axis is periodic); the homogeniser then uses minimum images along those axes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.config import ConfigError
from common.h5meta import input_h5

KNOWN_MAJOR = ("1",)
KIND_PARTICLE, KIND_WALL, KIND_MEMBRANE, KIND_PRESSURE = 0, 1, 2, 3


@dataclass
class Frame:
    """One DEM frame as plain arrays (struct of arrays)."""

    number: int
    t: float
    axial_strain: float
    x: np.ndarray       # N x D centres
    phi: np.ndarray     # N (2-d, about e3) or N x 3 accumulated rotation
    pair: np.ndarray    # C x 2 int64
    force: np.ndarray   # C x D on pair[:, 0]
    point: np.ndarray   # C x D contact point
    kind: np.ndarray    # C uint8
    dissipation: np.ndarray | None = None   # C accumulated frictional work (if stored)


@dataclass
class DemFile:
    path: Path
    dim: int
    thickness: float
    radius: np.ndarray
    group: np.ndarray
    x0: np.ndarray
    frame_numbers: list[int]
    format_version: str
    box: tuple | None = None   # (box_lo, box_hi, periodic) with a periodic axis, else None

    def read_frame(self, number: int) -> Frame:
        if number not in self.frame_numbers:
            raise ConfigError("frames", number, f"frames stored in {self.path}: "
                              f"{_ranges(self.frame_numbers)}")
        with input_h5(self.path, "dem_h5", "dem.h5") as f:
            g = f["frames"][self._names[number]]
            for key in ("x", "phi", "pair", "force", "point", "kind"):
                if key not in g:
                    raise ConfigError(f"{self.path}:/frames/{self._names[number]}/{key}",
                                      None, "a dataset required by the dem.h5 contract")
            D = self.dim
            x = np.ascontiguousarray(g["x"][...], dtype=np.float64).reshape(-1, D)
            phi = np.asarray(g["phi"][...], dtype=np.float64)
            phi = np.ascontiguousarray(phi.reshape(-1) if D == 2 else phi.reshape(-1, 3))
            pair = np.ascontiguousarray(g["pair"][...], dtype=np.int64).reshape(-1, 2)
            C = pair.shape[0]
            force = np.ascontiguousarray(g["force"][...], dtype=np.float64).reshape(C, D)
            point = np.ascontiguousarray(g["point"][...], dtype=np.float64).reshape(C, D)
            kind = np.ascontiguousarray(g["kind"][...], dtype=np.uint8).reshape(C)
            work = (np.ascontiguousarray(g["dissipation"][...], dtype=np.float64).reshape(C)
                    if "dissipation" in g else None)
            t = float(g.attrs.get("t", np.nan))
            ax = float(g.attrs.get("axial_strain", np.nan))
        if x.shape[0] != self.radius.size:
            raise ConfigError(f"frames/{number}/x", x.shape, f"{self.radius.size} rows")
        for key, arr in (("x", x), ("phi", phi), ("force", force), ("point", point)):
            if not np.all(np.isfinite(arr)):
                raise ConfigError(f"{self.path}:/frames/{self._names[number]}/{key}",
                                  "non-finite values", "finite numbers (a diverged frame?)")
        if work is not None and not np.all(np.isfinite(work)):
            raise ConfigError(f"{self.path}:/frames/{self._names[number]}/dissipation",
                              "non-finite values", "finite numbers (a diverged frame?)")
        return Frame(number, t, ax, x, phi, pair, force, point, kind, work)


def _ranges(nums: list[int]) -> str:
    if not nums:
        return "none"
    if len(nums) <= 6:
        return ", ".join(map(str, nums))
    return f"{nums[0]}, {nums[1]}, ..., {nums[-1]} ({len(nums)} frames)"


def open_dem(path: str | Path) -> DemFile:
    """Open and validate a dem.h5; a wrong file gets a ConfigError naming what is wrong."""
    path = Path(path)
    with input_h5(path, "dem_h5", "dem.h5 file") as f:
        fv = f.attrs.get("format_version")
        fv = fv.decode() if isinstance(fv, bytes) else (None if fv is None else str(fv))
        if fv is None or fv.removeprefix("dem-").split(".")[0] not in KNOWN_MAJOR:
            raise ConfigError(f"{path}:format_version", fv,
                              "a dem.h5 of format_version dem-1.x (docs/design.md §4)")
        dim = int(f.attrs.get("dim", 0))
        if dim not in (2, 3):
            raise ConfigError(f"{path}:dim", dim, "2 or 3")
        if "particles" not in f or "radius" not in f["particles"]:
            raise ConfigError(f"{path}:/particles/radius", None, "a dataset (dem.h5 contract)")
        radius = np.asarray(f["particles/radius"][...], dtype=np.float64).reshape(-1)
        N = radius.size
        group = (np.asarray(f["particles/group"][...], dtype=np.uint8).reshape(-1)
                 if "group" in f["particles"] else np.zeros(N, np.uint8))
        x0 = (np.asarray(f["particles/x0"][...], dtype=np.float64).reshape(N, dim)
              if "x0" in f["particles"] else np.full((N, dim), np.nan))
        thickness = float(f.attrs.get("thickness", 2.0 * radius.mean() if N else 1.0))
        if dim == 2 and not (np.isfinite(thickness) and thickness > 0):
            raise ConfigError(f"{path}:thickness", thickness, "a positive number (2-d)")
        box = _periodic_box(f, path, dim)
        if "frames" not in f or len(f["frames"]) == 0:
            raise ConfigError(f"{path}:/frames", None, "at least one stored frame")
        names = {}
        for name in f["frames"]:
            try:
                names[int(name)] = name
            except ValueError:
                continue
    dem = DemFile(path, dim, thickness if dim == 2 else 1.0, radius, group, x0,
                  sorted(names), fv, box)
    dem._names = names
    return dem


def _periodic_box(f, path, dim: int):
    """(box_lo, box_hi, periodic) from the root attributes when some axis is periodic
    (absent `periodic`: none is), validated; None otherwise."""
    if "periodic" not in f.attrs:
        return None
    per = np.asarray(f.attrs["periodic"]).reshape(-1)
    if per.shape != (dim,) or not np.all(np.isin(per, (0, 1))):
        raise ConfigError(f"{path}:periodic", per.tolist(), f"{dim} flags 0 or 1")
    if not per.any():
        return None
    box = []
    for key in ("box_lo", "box_hi"):
        b = np.asarray(f.attrs.get(key, []), dtype=np.float64).reshape(-1)
        if b.shape != (dim,) or not np.all(np.isfinite(b)):
            raise ConfigError(f"{path}:{key}", b.tolist(), f"{dim} finite numbers (mm) with "
                              "a periodic axis")
        box.append(b)
    if np.any(per.astype(bool) & ~(box[1] > box[0])):
        raise ConfigError(f"{path}:box_hi", box[1].tolist(), f"> box_lo = {box[0].tolist()} "
                          "along the periodic axes")
    return box[0], box[1], per.astype(bool)


def select_frames(dem: DemFile, spec: str) -> list[int]:
    """`all`, `first`, `last`, or comma-separated frame numbers (negative: from the end)."""
    nums = dem.frame_numbers
    spec = str(spec).strip()
    if spec == "all":
        return list(nums)
    if spec == "first":
        return [nums[0]]
    if spec == "last":
        return [nums[-1]]
    out = []
    for tok in spec.split(","):
        try:
            k = int(tok)
        except ValueError as err:
            raise ConfigError("--frames", spec, "all, first, last or comma-separated frame "
                              "numbers") from err
        if k < 0:
            if -k > len(nums):
                raise ConfigError("--frames", k, f"-1 .. -{len(nums)}")
            k = nums[k]
        if k not in nums:
            raise ConfigError("--frames", k, f"frames stored in {dem.path}: {_ranges(nums)}")
        out.append(k)
    return out
