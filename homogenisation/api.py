"""File-level API: one dem.h5 frame -> per-REV numpy arrays (used by the CLI, the tests and
the comparison module)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.config import ConfigError

from .averaging import VOLUMES, homogenise
from .demfile import DemFile, open_dem
from .dissipation import contact_work_increment
from .fields import derived_fields

REFERENCES = ("first", "previous", "x0")


def rev_radius(dem: DemFile, rev_size: float) -> float:
    """d = rev_size x mean diameter; refused below one mean radius (rev_size < 0.5), where
    the REV would hold the centre and its contacts only."""
    if isinstance(rev_size, bool) or not isinstance(rev_size, int | float) or not (
            np.isfinite(rev_size) and rev_size >= 0.5):
        raise ConfigError("rev_size", rev_size, "a number >= 0.5 (mean diameters; d must be "
                          "at least one mean radius)")
    return float(rev_size) * 2.0 * float(dem.radius.mean())


def select_centres(dem: DemFile, spec="all", x=None) -> np.ndarray:
    """Centre particles: `all`, `interior` (group 0), `every:K` (every K-th particle),
    `grid:S` (the particle nearest each node of a regular grid of spacing S mm, deduplicated)
    or comma-separated particle indices; an int array is taken as it is."""
    N = dem.radius.size
    if not isinstance(spec, str):
        ids = np.asarray(spec, dtype=np.int64).reshape(-1)
    elif spec == "all":
        return np.arange(N)
    elif spec == "interior":
        return np.nonzero(dem.group == 0)[0]
    elif spec.startswith("every:"):
        try:
            k = int(spec[6:])
        except ValueError:
            k = 0
        if k < 1:
            raise ConfigError("--centres", spec, "every:K with an integer K >= 1")
        return np.arange(0, N, k)
    elif spec.startswith("grid:"):
        try:
            S = float(spec[5:])
        except ValueError:
            S = -1.0
        if not (np.isfinite(S) and S > 0):
            raise ConfigError("--centres", spec, "grid:S with a spacing S > 0 (mm)")
        from scipy.spatial import cKDTree
        lo, hi = x.min(0), x.max(0)
        axes = [np.arange(lo[k] + 0.5 * S, hi[k], S) for k in range(x.shape[1])]
        if any(a.size == 0 for a in axes):
            raise ConfigError("--centres", spec, f"a spacing below the specimen size "
                              f"{(hi - lo).round(3).tolist()}")
        nodes = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], 1)
        return np.unique(cKDTree(x).query(nodes)[1])
    else:
        try:
            ids = np.array([int(t) for t in spec.split(",")], dtype=np.int64)
        except ValueError as err:
            raise ConfigError("--centres", spec, "all, interior, every:K, grid:S or "
                              "comma-separated particle indices") from err
    if ids.size == 0 or ids.min() < 0 or ids.max() >= N:
        raise ConfigError("--centres", spec, f"particle indices in 0..{N - 1}")
    return ids


def homogenise_frame(dem: DemFile | str | Path, frame: int, *, rev_size: float = 1.0,
                     centres="all", reference="first", volume: str = "polygon",
                     derived: bool = True) -> dict[str, np.ndarray]:
    """Homogenise one frame of a dem.h5; see the package docstring for the returned keys.

    reference: `first` (u, phi from the file's first frame: total kinematics), `previous`
    (from the stored frame before `frame`: increments; zero for the first frame), `x0`
    (u = x - /particles/x0, phi as stored) or a frame number."""
    if not isinstance(dem, DemFile):
        dem = open_dem(dem)
    if volume not in VOLUMES:
        raise ConfigError("volume", volume, "one of " + ", ".join(VOLUMES))
    d = rev_radius(dem, rev_size)
    fr = dem.read_frame(frame)
    ids = select_centres(dem, centres, fr.x)
    x_ref, phi_ref = reference_state(dem, frame, reference)
    ref = None if reference == "x0" else reference_frame(dem, frame, reference)
    out = homogenise(fr.x, dem.radius, fr.phi, fr.pair, fr.kind, fr.force, fr.point,
                     u=fr.x - x_ref, phi_ref=phi_ref, d=d, centres=ids,
                     thickness=dem.thickness, volume=volume,
                     dissipation=work_since(fr, ref), box=dem.box)
    out.pop("_members")
    if derived:
        out.update(derived_fields(out))
    return out


def work_since(fr, ref):
    """Frictional work per contact row of `fr` since the reference Frame `ref` (None: all
    of it); None if the file stores no `dissipation`."""
    if fr.dissipation is None:
        return None
    if ref is None or ref.number == fr.number:
        return fr.dissipation if ref is None else np.zeros_like(fr.dissipation)
    if ref.dissipation is None:
        return None
    return contact_work_increment(fr.pair, fr.kind, fr.dissipation, ref.pair, ref.kind,
                                  ref.dissipation)


def reference_state(dem: DemFile, frame: int, reference):
    if reference == "x0":
        if not np.all(np.isfinite(dem.x0)):
            raise ConfigError("reference", "x0", "first, previous or a frame number "
                              "(this file has no /particles/x0)")
        return dem.x0, None
    fr = reference_frame(dem, frame, reference)
    return fr.x, fr.phi


def reference_frame(dem: DemFile, frame: int, reference, previous: int | None = None):
    """The stored Frame that u and φ are measured from (reference first/previous/number).

    `previous` is the previously homogenised frame of a run over several frames (so that
    increments chain); without it, `previous` means the stored frame before `frame`."""
    nums = dem.frame_numbers
    if reference == "first":
        ref = nums[0]
    elif reference == "previous":
        ref = previous if previous is not None else nums[max(nums.index(frame) - 1, 0)]
    else:
        try:
            ref = int(reference)
        except (TypeError, ValueError) as err:
            raise ConfigError("reference", reference, "first, previous, x0 or a stored "
                              "frame number") from err
        if ref not in nums:
            raise ConfigError("reference", reference, f"a stored frame number "
                              f"({nums[0]}..{nums[-1]})")
    return dem.read_frame(ref)
