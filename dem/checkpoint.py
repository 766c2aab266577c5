"""Checkpoints of a DEM run (biaxial test or file scene) and the rules of a resume.

A checkpoint is two files in the run folder, each written to a unique temporary name and
renamed: `checkpoint.h5`, a copy of the dem.h5 being written (frames so far), then
`checkpoint.npz`: the engine's `state_dict()` under `sim/`, the history under `hist/`, the
run's own arrays (membrane, packing) and a JSON `meta` with the config, its hash and the
number of frames the run had written. Written in that order, a kill between the two leaves
a snapshot with more frames than the npz counts, and a resume drops the extra ones.

- When: at history-sampling boundaries only (so where and when cannot change the run):
  after every growth cycle of an inflation packing, during consolidation and shearing,
  every `output.checkpoint_every` steps since the last one and every
  `output.checkpoint_every_s` wall seconds (either 0 = off), and at once on SIGTERM or
  SIGINT (then the run stops: `Paused`, exit status 4).
- Whose: `meta["config_hash"]` is `run_hash(cfg)`, the hash of the config and of the
  contents of its input files. A resume recomputes it and refuses (exit 2) a checkpoint
  whose inputs changed, or one of another config (`dem run --resume`).
- A fresh run deletes any checkpoint in its folder before it starts; a finished run
  (complete or diverged) deletes its own. A folder with a checkpoint is an unfinished run.
- The folder is locked for the run (common.outdir.hold): no second run writes it at once.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import signal
import threading
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from common.config import ConfigError, config_hash
from common.h5meta import atomic_path
from common.outdir import hold

CHECKPOINT = "checkpoint.npz"
SNAPSHOT = "checkpoint.h5"
EXIT_PAUSED = 4
LAMMPS_RESTARTS = "lammps-*"                          # LAMMPS restart folders, one per step
LAMMPS_PIECE_SNAPSHOTS = "dem.parts/*.checkpoint.h5"  # per-rank frame pieces


class Paused(Exception):
    """The run stopped on request (SIGTERM, SIGINT) after writing a checkpoint."""

    def __init__(self, signum: int, step: int, out: Path):
        self.signum, self.step, self.out = signum, step, out
        super().__init__(f"stopped by {signal.Signals(signum).name} at step {step}; "
                         f"checkpoint in {out} (continue with `python -m dem resume {out}`)")


_stop: dict[str, int | None] = {"signal": None}


def _request_stop(signum, _frame) -> None:
    _stop["signal"] = signum
    if signum == signal.SIGINT:   # a second Ctrl-C interrupts at once
        signal.signal(signal.SIGINT, signal.default_int_handler)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """For the block, SIGTERM and SIGINT request a checkpoint and a stop at the next history
    sample (the entry points use it; the Python API keeps the interpreter's handlers, and
    so does a thread other than the main one, which cannot set handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    _stop["signal"] = None
    for s in old:
        signal.signal(s, _request_stop)
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        _stop["signal"] = None


def stop_requested() -> int | None:
    return _stop["signal"]


class CheckpointClock:
    """When a checkpoint is due: `output.checkpoint_every` steps after the last one,
    `output.checkpoint_every_s` wall seconds after it (either 0 = off), or a stop request."""

    def __init__(self, out_cfg: dict, step: int = 0):
        self.every, self.every_s = out_cfg["checkpoint_every"], out_cfg["checkpoint_every_s"]
        self.last, self.last_step = time.perf_counter(), step

    def due(self, step: int, force: bool = False) -> bool:
        now = time.perf_counter()
        if (force or stop_requested() is not None
                or (self.every and step - self.last_step >= self.every)
                or (self.every_s and now - self.last >= self.every_s)):
            self.last, self.last_step = now, step
            return True
        return False


def checkpoint_when_due(clock: CheckpointClock, step: int, save, out: Path,
                        force: bool = False) -> None:
    """save() when the clock says so, then stop (Paused) if a stop was requested."""
    if clock.due(step, force):
        save()
    if stop_requested() is not None:
        raise Paused(stop_requested(), step, out)


def file_digest(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def run_hash(cfg: dict) -> str:
    """Hash of what determines a run: the public config, with each input file (file
    scenes) replaced by the hash of its contents (a moved file is the same input)."""
    from dem.config import public

    pub = public(cfg)
    files = pub.get("file", {})
    for key in ("particles", "walls"):
        if files.get(key):
            try:
                files[key] = file_digest(files[key])
            except OSError as err:
                raise ConfigError(f"file.{key}", files[key], f"a readable file ({err.strerror})"
                                  ) from err
    return config_hash(pub)


def write_checkpoint(out_dir: str | Path, meta: dict, arrays: dict, writer=None) -> Path:
    """The snapshot of `writer`'s file (when there is one), then the npz with `meta`
    (+ config_hash, n_frames) and `arrays`."""
    out_dir = Path(out_dir)
    meta = dict(meta, config_hash=meta.get("config_hash") or run_hash(meta["config"]))
    if writer is not None:
        writer.snapshot(out_dir / SNAPSHOT)
        meta["n_frames"] = writer.n_frames
    arrays = dict(arrays)
    arrays["meta"] = np.array(json.dumps(meta, default=float))
    path = out_dir / CHECKPOINT
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return path


def _scalar(v):
    return v.item() if isinstance(v, np.ndarray) and v.ndim == 0 else v


def load_checkpoint(path: str | Path, expect_hash: str | None = None) -> tuple[dict, dict]:
    """(meta, arrays grouped by prefix) of a checkpoint file (or of DIR/checkpoint.npz),
    checked: readable, its inputs unchanged, and of config `expect_hash` when given."""
    path = Path(path)
    if path.is_dir():
        path = path / CHECKPOINT
    if not path.is_file():
        raise ConfigError("checkpoint", str(path), f"an existing {CHECKPOINT}")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            groups: dict[str, dict] = {}
            for key in z.files:
                if "/" in key:
                    g, k = key.split("/", 1)
                    groups.setdefault(g, {})[k] = _scalar(z[key])
        stored, cfg = meta["config_hash"], meta["config"]
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError("checkpoint", str(path), f"a checkpoint written by `python -m dem` "
                          f"({reason})") from err
    for g in ("sim", "mem", "hist", "pack"):
        groups.setdefault(g, {})
    now = run_hash(cfg)
    if now != stored:
        raise ConfigError("checkpoint", str(path), f"a checkpoint whose config and input "
                          f"files are unchanged (made by {stored}, they now hash to {now}: "
                          "an input file was edited; start afresh with `dem run`)")
    if expect_hash is not None and stored != expect_hash:
        raise ConfigError("checkpoint", str(path), f"a checkpoint of this config ({expect_hash};"
                          f" it belongs to {stored}: run without --resume to start afresh)")
    snap = path.parent / SNAPSHOT
    if meta.get("n_frames") is not None:
        _check_snapshot(snap, stored, int(meta["n_frames"]))
    return meta, groups


def _check_snapshot(snap: Path, stored: str, n_frames: int) -> None:
    from common.h5meta import input_h5

    with input_h5(snap, "checkpoint", "checkpoint snapshot (checkpoint.h5)") as f:
        mine = f.attrs.get("config_hash")
        n = len(f["frames"])
    if mine != stored or n < n_frames:
        raise ConfigError("checkpoint", str(snap), f"the snapshot of checkpoint.npz (config "
                          f"{stored}, >= {n_frames} frames; found {mine}, {n} frames)")


def checkpoint_meta(out_dir: str | Path) -> dict | None:
    """The meta of DIR's checkpoint, unchecked; None without a readable one."""
    try:
        with np.load(Path(out_dir) / CHECKPOINT, allow_pickle=False) as z:
            return json.loads(str(z["meta"]))
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile):
        return None


def checkpoint_hash(out_dir: str | Path) -> str | None:
    """The config hash of DIR's checkpoint; None without a readable one."""
    return (checkpoint_meta(out_dir) or {}).get("config_hash")


def remove_checkpoint(out_dir: str | Path) -> None:
    """The checkpoint's files: npz and snapshot, and a LAMMPS run's restart folders and
    frame-piece snapshots (dem/lammps_run.py)."""
    import shutil

    out_dir = Path(out_dir)
    for name in (CHECKPOINT, SNAPSHOT):
        (out_dir / name).unlink(missing_ok=True)
    for restart in out_dir.glob(LAMMPS_RESTARTS):
        shutil.rmtree(restart, ignore_errors=True)
    for piece in out_dir.glob(LAMMPS_PIECE_SNAPSHOTS):
        piece.unlink(missing_ok=True)


@contextlib.contextmanager
def run_folder(out_dir: str | Path, fresh: bool, comm=None) -> Iterator[Path]:
    """Hold the run folder's lock for the block; remove the temporary files of dead runs
    (and, for a fresh run, an old checkpoint, which must never be resumed into it).
    comm: the MPI communicator of a LAMMPS run, whose rank 0 holds the lock for all."""
    from common.outdir import hold_on_rank0

    out_dir = Path(out_dir)
    with hold(out_dir) if comm is None else hold_on_rank0(out_dir, comm):
        if comm is None or comm.rank == 0:
            for stale in out_dir.glob("*.partial"):
                stale.unlink(missing_ok=True)
            if fresh:
                remove_checkpoint(out_dir)
        if comm is not None:
            comm.Barrier()
        yield out_dir
