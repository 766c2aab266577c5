"""dem.h5 writer (docs/design.md §4) with an XDMF sidecar for ParaView.

Layout (names are the contract):
- root attrs: format_version, units, dim, thickness, config, seed, code_version, created,
  plus status ("complete" or "diverged: ..."), mass_scaling, density, ...
- /particles: radius, mass, inertia, group (uint8: 0 interior, 1 membrane), x0 (N x D)
- /frames/NNNNNN (attrs t, step, axial_strain, stage): x, u = x - x0, phi, v, omega, group
  (biaxial runs: the membrane of that frame, after any re-identification) and the
  contact rows pair, force (on the first particle), point, state (1 stick, 2 slip, 0 not a
  friction contact), dissipation, kind (0 pair, 1 wall/platen, 2 membrane link, 3 pressure);
  x3 / v3 (N x 3, zero-padded in 2-d) only for the XDMF sidecar.
- /walls: id (negative ids used in pair[:, 1]), kind (uint8 codes, names in attr
  kind_names), name, and per frame point / normal / force (frames x W x D; NaN for
  pressure rows, which are not planes).
- /history: the time series named in HISTORY_FIELDS.

The file grows under a temporary name unique to the process (`dem.h5.PID-TOKEN.partial`, so
two runs never write one file) and is renamed onto dem.h5 only when closed and read back. A
checkpoint copies it to `checkpoint.h5` (`snapshot`); a resume continues a copy of that
snapshot, since a file open for writing that is killed mid-write need not open again.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import h5py
import numpy as np

from common.h5meta import (
    UnreadableOutput,
    atomic_path,
    partial_name,
    read_back_h5,
    standard_attrs,
    write_attrs,
)
from common.xdmf import Field, Frame, write_point_cloud_xdmf

FORMAT_VERSION = "dem-1.0"
HISTORY_FIELDS = ("t", "axial_strain", "axial_stress", "lateral_stress", "volumetric_strain",
                  "kinetic_energy", "elastic_energy", "dissipated_friction",
                  "dissipated_damping", "inertia_number", "n_contacts", "coordination")
CONTACT_FIELDS = ("pair", "force", "point", "state", "dissipation", "kind")
WALL_KINDS = {"wall": 0, "platen": 1, "pressure": 2}
GROUP_DOC = "0 interior grain, 1 membrane grain (left/right outer layer)"


def frame_name(k: int) -> str:
    return f"{k:06d}"


class DemWriter:
    """Write dem.h5 incrementally; `close()` renames the partial file onto `path`."""

    def __init__(self, path, *, config, dim, thickness, particles: dict, walls: dict,
                 attrs: dict | None = None, resume: tuple[Path, int] | None = None):
        """particles: radius, mass, inertia, group, x0. walls: id, kind (names), name.
        resume=(snapshot, n_frames) continues a copy of a checkpoint's snapshot, dropping
        its frames from n_frames on (written again by the resumed run)."""
        self.path = Path(path)
        self.tmp = self.path.with_name(partial_name(self.path.name))
        self.dim = int(dim)
        self._snapped: tuple[Path, int] | None = None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if resume is not None:
            snapshot, n_frames = Path(resume[0]), int(resume[1])
            shutil.copyfile(snapshot, self.tmp)
            self.f = h5py.File(self.tmp, "a")
            self.n_frames = n_frames
            for name in list(self.f["frames"]):
                if int(name) >= self.n_frames:
                    del self.f["frames"][name]
            if len(self.f["walls/id"]):
                for key in ("point", "normal", "force"):
                    self.f["walls"][key].resize(self.n_frames, axis=0)
            self.f.flush()
            return
        self.f = h5py.File(self.tmp, "w")
        seed = int(config.get("seed", 0)) if isinstance(config, dict) else 0
        write_attrs(self.f, standard_attrs(FORMAT_VERSION, config, dim=self.dim,
                                           thickness=float(thickness), seed=seed,
                                           status="running", **(attrs or {})))
        g = self.f.create_group("particles")
        for key in ("radius", "mass", "inertia", "x0"):
            g[key] = np.asarray(particles[key], dtype=float)
        g["group"] = np.asarray(particles["group"], dtype=np.uint8)
        g["group"].attrs["meaning"] = GROUP_DOC
        self.f.create_group("frames")
        w = self.f.create_group("walls")
        nw = len(walls["id"])
        w["id"] = np.asarray(walls["id"], dtype=np.int64)
        w["kind"] = np.array([WALL_KINDS[k] for k in walls["kind"]], dtype=np.uint8)
        w["kind"].attrs["kind_names"] = ", ".join(f"{v} {k}" for k, v in WALL_KINDS.items())
        w["name"] = np.array(walls.get("name", walls["kind"]), dtype=h5py.string_dtype())
        for key in ("point", "normal", "force"):
            if nw:
                w.create_dataset(key, shape=(0, nw, self.dim), maxshape=(None, nw, self.dim),
                                 dtype=float, chunks=(1, nw, self.dim))
            else:   # no walls: empty, fixed-size datasets
                w.create_dataset(key, shape=(0, 0, self.dim), dtype=float)
        self.n_frames = 0
        self.f.flush()

    def snapshot(self, dest: str | Path) -> Path:
        """Copy the file as it stands (closed, so the copy opens) to `dest`, atomically;
        skipped when no frame came since the last snapshot to `dest`."""
        dest = Path(dest)
        if self._snapped == (dest, self.n_frames) and dest.is_file():
            return dest
        self.f.close()
        try:
            with atomic_path(dest) as tmp:
                shutil.copyfile(self.tmp, tmp)
        finally:
            self.f = h5py.File(self.tmp, "a")
        self._snapped = (dest, self.n_frames)
        return dest

    def write_frame(self, *, t, step, axial_strain, stage, x, x0, phi, v, omega,
                    contacts: dict, wall_point, wall_normal, wall_force, group=None) -> int:
        """group: the grains' groups at this frame (a re-identified membrane changes them;
        /particles/group keeps the first membrane)."""
        k = self.n_frames
        g = self.f["frames"].create_group(frame_name(k))
        write_attrs(g, {"t": float(t), "step": int(step), "axial_strain": float(axial_strain),
                        "stage": stage})
        g["x"] = x
        g["u"] = x - x0
        g["phi"] = np.asarray(phi, dtype=float).reshape(x.shape[0], -1)
        g["v"] = v
        g["omega"] = np.asarray(omega, dtype=float).reshape(x.shape[0], -1)
        for key in CONTACT_FIELDS:
            g[key] = contacts[key]
        if group is not None:
            g["group"] = np.asarray(group, dtype=np.uint8)
        if self.dim == 2:   # ParaView wants 3-component points and vectors
            g["x3"] = np.column_stack([x, np.zeros(len(x))])
            g["v3"] = np.column_stack([v, np.zeros(len(v))])
        self.append_walls(k, wall_point, wall_normal, wall_force)
        self.n_frames = k + 1
        self.f.flush()
        return k

    def append_walls(self, k: int, wall_point, wall_normal, wall_force) -> None:
        """Row k of /walls/point, normal, force (also used by the LAMMPS frame pieces)."""
        w = self.f["walls"]
        if len(w["id"]):
            for key, val in (("point", wall_point), ("normal", wall_normal),
                             ("force", wall_force)):
                w[key].resize(k + 1, axis=0)
                w[key][k] = val

    def close(self, history: dict, status: str = "complete", extra_attrs: dict | None = None):
        h = self.f.require_group("history")
        for key in list(h):
            del h[key]
        for key in HISTORY_FIELDS:
            h[key] = np.asarray(history.get(key, []), dtype=float)
        for key, val in history.items():
            if key not in HISTORY_FIELDS:
                h[key] = np.asarray(val)
        h.attrs["sign_convention"] = ("axial_strain, volumetric_strain and stresses positive "
                                      "in compression")
        self.f.attrs["status"] = status
        for key, val in (extra_attrs or {}).items():
            self.f.attrs[key] = val
        self.f.close()
        try:
            read_back_h5(self.tmp)
            with h5py.File(self.tmp, "r") as f:
                if len(f["frames"]) != self.n_frames or f.attrs["status"] != status:
                    raise UnreadableOutput(f"{self.tmp}: {len(f['frames'])} frames read "
                                           f"back, {self.n_frames} written")
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise
        os.replace(self.tmp, self.path)
        write_xdmf(self.path)
        return self.path

    def abandon(self) -> None:
        """Close and delete the partial file (an interrupted run continues from its last
        checkpoint's snapshot, not from this file)."""
        if self.f.id.valid:
            self.f.close()
        self.tmp.unlink(missing_ok=True)


def write_xdmf(h5path: str | Path) -> Path:
    """A temporal collection of polyvertex grids, one per frame: points with radius,
    rotation, velocity attributes (ParaView: open the .xdmf, Glyph by radius). 2-d frames
    point at the zero-padded x3/v3 copies, since ParaView draws points in 3-d."""
    h5path = Path(h5path)
    with h5py.File(h5path, "r") as f:
        dim = int(f.attrs["dim"])
        n = f["particles/radius"].shape[0]
        frames = sorted(f["frames"], key=int)
        times = [float(f["frames"][k].attrs["t"]) for k in frames]
        rdim = f[f"frames/{frames[0]}/phi"].shape[1] if frames else 1
    xkey, vkey = ("x3", "v3") if dim == 2 else ("x", "v")
    grids = [Frame(f"frame{k}", t, n, f"/frames/{k}/{xkey}", 3, (
        Field("radius", "/particles/radius"),
        Field("group", "/particles/group", number_type="UInt", precision=1),
        Field("rotation", f"/frames/{k}/phi", (rdim,)),
        Field("velocity", f"/frames/{k}/{vkey}", (3,)),
    )) for k, t in zip(frames, times, strict=True)]
    return write_point_cloud_xdmf(h5path.with_suffix(".xdmf"), h5path.name, grids, "dem")
