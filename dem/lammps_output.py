"""Frames of a distributed run: per-rank pieces joined by HDF5 virtual datasets.

dem.h5 keeps the layout of dem/output.py; only the per-frame arrays of a LAMMPS run are
virtual datasets (HDF5 VDS) whose data lie in `dem.parts/rankNNNN.h5` beside it. Rank r
owns the particle ids [N r/P, N (r+1)/P): at a frame every rank sends its atoms' state to
their owners (one MPI all-to-all), each owner writes its block in id order, and its contact
rows, to its own piece; rank 0 writes the virtual datasets that stitch the blocks (x, u,
phi, v, omega, group, x3, v3: the blocks in rank order; contact rows: the pieces' rows one
after the other). No rank ever holds more than its share of a frame: memory O(N / P).
Any HDF5 reader (h5py, homogenisation/demfile.py, ParaView through the XDMF) sees
ordinary datasets; the parts folder must stay beside dem.h5 (`frames_layout` attribute):
without it the frames read NaN (and -1 ids), which the readers refuse.
A checkpoint copies each piece to `dem.parts/rankNNNN.checkpoint.h5` (`snapshot`, every
rank, before rank 0 snapshots dem.h5 and writes checkpoint.npz); a resume continues copies
of those, dropping the frames beyond the checkpoint's n_frames.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from dem.output import CONTACT_FIELDS, frame_name

PARTS = "dem.parts"
PARTICLE_FIELDS = ("x", "u", "phi", "v", "omega", "group")
ROW_DTYPES = {"pair": np.int64, "force": float, "point": float, "state": np.uint8,
              "kind": np.uint8}


def _fill(dtype):
    """What a virtual dataset reads where its piece is missing: NaN (readers refuse
    non-finite frames), -1 for ids, 255 for codes; never a plausible zero."""
    if np.issubdtype(np.dtype(dtype), np.floating):
        return np.nan
    return -1 if np.issubdtype(np.dtype(dtype), np.signedinteger) else 255


def block_bounds(n: int, size: int) -> np.ndarray:
    """bounds[r], bounds[r + 1]: the ids rank r writes."""
    return np.array([n * r // size for r in range(size + 1)], dtype=np.int64)


class FramePieces:
    """Frame writer of a LAMMPS run (all ranks call write_frame together); `writer` is
    rank 0's DemWriter of the main file (None elsewhere)."""

    def __init__(self, out_dir, comm, n: int, dim: int, writer=None,
                 resume_frames: int | None = None):
        self.comm, self.n, self.dim, self.writer = comm, int(n), int(dim), writer
        self.rdim = 1 if dim == 2 else 3
        self.bounds = block_bounds(self.n, comm.size)
        self.dir = Path(out_dir) / PARTS
        if comm.rank == 0:
            self.dir.mkdir(parents=True, exist_ok=True)
        comm.Barrier()
        self.rel = f"{PARTS}/rank{comm.rank:04d}.h5"
        self.path = Path(out_dir) / self.rel
        self.snap = self.path.with_suffix(".checkpoint.h5")
        self._snapped: int | None = None
        if resume_frames is not None:
            self._resume(int(resume_frames))
        else:
            self.f = h5py.File(self.path, "w")
            self.f.create_group("frames")
            self.f.attrs["ids"] = self.bounds[comm.rank:comm.rank + 2]
        if writer is not None:
            writer.f.attrs["frames_layout"] = f"virtual: per-rank pieces in {PARTS}/"

    # -------------------------------------------------------------- checkpoints
    def snapshot(self) -> None:
        """Copy this rank's piece as it stands (closed, so the copy opens) to
        rankNNNN.checkpoint.h5, atomically; skipped when no frame came since the last."""
        import shutil

        from common.h5meta import atomic_path

        n = len(self.f["frames"])
        if self._snapped == n and self.snap.is_file():
            return
        self.f.close()
        try:
            with atomic_path(self.snap) as tmp:
                shutil.copyfile(self.path, tmp)
        finally:
            self.f = h5py.File(self.path, "a")
        self._snapped = n

    def _resume(self, n_frames: int) -> None:
        """Continue a copy of the piece's snapshot (a piece killed mid-write need not open
        again), its frames from n_frames on dropped; refused (ConfigError, on every rank)
        when a rank's snapshot is missing, unreadable or short of n_frames frames."""
        import shutil

        from common.config import ConfigError

        problem = None
        try:
            shutil.copyfile(self.snap, self.path)
            self.f = h5py.File(self.path, "a")
            have = len(self.f["frames"])
            if have < n_frames:
                problem = f"{self.snap.name} has {have} frames"
            for name in list(self.f["frames"]):
                if int(name) >= n_frames:
                    del self.f["frames"][name]
            self.f.flush()
        except OSError as err:
            problem = f"{self.snap.name}: {str(err).splitlines()[0]}"
        problems = [p for p in self.comm.allgather(problem) if p]
        if problems:
            if getattr(self, "f", None) is not None and self.f.id.valid:
                self.f.close()
            raise ConfigError("checkpoint", str(self.dir), f"the frame pieces of the "
                              f"checkpoint: {PARTS}/rankNNNN.checkpoint.h5 with >= {n_frames} "
                              f"frames for each of the {self.comm.size} ranks "
                              f"({'; '.join(problems)})")

    # -------------------------------------------------------------- particle exchange
    def _to_owners(self, loc: dict) -> np.ndarray:
        """This rank's block of [x, x0, phi, v, omega, group] rows in id order."""
        from mpi4py import MPI

        R = self.rdim
        ids = loc["id"]
        cols = [loc["x"], loc["x0"], loc["phi"].reshape(-1, R), loc["v"],
                loc["omega"].reshape(-1, R), loc["group"].reshape(-1, 1).astype(float)]
        data = np.column_stack([ids.astype(float)] + cols)
        width = data.shape[1]
        owner = np.searchsorted(self.bounds, ids, side="right") - 1
        order = np.argsort(owner, kind="stable")
        data = np.ascontiguousarray(data[order])
        send = np.bincount(owner, minlength=self.comm.size) * width
        recv = np.empty(self.comm.size, np.int64)
        self.comm.Alltoall(send, recv)
        buf = np.empty(int(recv.sum()))
        sdis = np.concatenate([[0], np.cumsum(send)[:-1]])
        rdis = np.concatenate([[0], np.cumsum(recv)[:-1]])
        self.comm.Alltoallv([data, (send, sdis), MPI.DOUBLE], [buf, (recv, rdis), MPI.DOUBLE])
        block = buf.reshape(-1, width)
        block = block[np.argsort(block[:, 0], kind="stable")]
        lo, hi = self.bounds[self.comm.rank], self.bounds[self.comm.rank + 1]
        if len(block) != hi - lo or np.any(block[:, 0].astype(np.int64) != np.arange(lo, hi)):
            raise RuntimeError("frame exchange lost particles")
        return block[:, 1:]

    # -------------------------------------------------------------- one frame
    def write_frame(self, *, t, step, axial_strain, stage, loc: dict, rows: dict,
                    wall_point, wall_normal, wall_force, with_group: bool) -> int:
        D, R = self.dim, self.rdim
        k = self.writer.n_frames if self.writer is not None else None
        k = self.comm.bcast(k)
        name = frame_name(k)
        blk = self._to_owners(loc)
        x, x0 = blk[:, :D], blk[:, D:2 * D]
        arrays = {"x": x, "u": x - x0, "phi": blk[:, 2 * D:2 * D + R],
                  "v": blk[:, 2 * D + R:3 * D + R], "omega": blk[:, 3 * D + R:3 * D + 2 * R],
                  "group": blk[:, -1].astype(np.uint8)}
        if D == 2:
            arrays["x3"] = np.column_stack([x, np.zeros(len(x))])
            arrays["v3"] = np.column_stack([arrays["v"], np.zeros(len(x))])
        g = self.f["frames"].create_group(name)
        for key, a in arrays.items():
            g[key] = a
        for key in CONTACT_FIELDS:
            if key in rows:
                g[key] = np.asarray(rows[key], dtype=ROW_DTYPES.get(key, float))
        self.f.flush()
        counts = self.comm.gather(len(rows["pair"]), root=0)
        self.comm.Barrier()
        if self.writer is None:
            return k
        fields = [f for f in PARTICLE_FIELDS if f != "group" or with_group]
        fields += ["x3", "v3"] if D == 2 else []
        shapes = {"x": (D,), "u": (D,), "phi": (R,), "v": (D,), "omega": (R,), "group": (),
                  "x3": (3,), "v3": (3,)}
        dtypes = {"group": np.uint8}
        main = self.writer.f["frames"].create_group(name)
        main.attrs.update({"t": float(t), "step": int(step),
                           "axial_strain": float(axial_strain), "stage": stage})
        size = self.comm.size
        for key in fields:
            lay = h5py.VirtualLayout(shape=(self.n,) + shapes[key],
                                     dtype=dtypes.get(key, float))
            for r in range(size):
                lo, hi = int(self.bounds[r]), int(self.bounds[r + 1])
                if hi > lo:
                    lay[lo:hi] = h5py.VirtualSource(f"{PARTS}/rank{r:04d}.h5",
                                                    f"frames/{name}/{key}",
                                                    shape=(hi - lo,) + shapes[key])
            main.create_virtual_dataset(key, lay, fillvalue=_fill(dtypes.get(key, float)))
        row_shapes = {"pair": (2,), "force": (D,), "point": (D,), "state": (), "kind": ()}
        total = int(sum(counts))
        for key in CONTACT_FIELDS:
            if key not in rows:
                continue
            dt = ROW_DTYPES.get(key, float)
            if total == 0:
                main.create_dataset(key, shape=(0,) + row_shapes[key], dtype=dt)
                continue
            lay = h5py.VirtualLayout(shape=(total,) + row_shapes[key], dtype=dt)
            off = 0
            for r, c in enumerate(counts):
                if c:
                    lay[off:off + c] = h5py.VirtualSource(f"{PARTS}/rank{r:04d}.h5",
                                                          f"frames/{name}/{key}",
                                                          shape=(c,) + row_shapes[key])
                off += c
            main.create_virtual_dataset(key, lay, fillvalue=_fill(dt))
        self.writer.append_walls(k, wall_point, wall_normal, wall_force)
        self.writer.n_frames = k + 1
        self.writer.f.flush()
        return k

    def close(self) -> None:
        if self.f.id.valid:
            self.f.close()
        self.comm.Barrier()
