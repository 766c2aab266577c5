"""Output locations: checked before any work, held by one run at a time.

`check_writable(path, field)` refuses (ConfigError, exit 2) an output path that cannot be
written: a component that is a file, or a nearest existing folder in which no file can be
created (probed by creating and deleting one, so a read-only mount counts for root too).
Nothing is created.

`hold(target)` takes an exclusive advisory lock (`fcntl.flock`) for the time of a run:
on TARGET/.lock for an output folder, on FOLDER/.NAME.lock for a single output file. A
second run on the same target is refused with `OutputBusy` (exit 2) naming the process
that holds it. The kernel drops the lock when its process ends, `kill -9` included, so a
lock is never stale; the lock files stay (removing them would race with a new holder).
`hold_on_rank0(target, comm)` is `hold` for an MPI run: rank 0 holds it for every rank.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import socket
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from common.config import ConfigError

LOCK_NAME = ".lock"


class OutputBusy(ConfigError):
    """Another run holds the output: `holder` is what it wrote into the lock file."""

    def __init__(self, field: str, target: Path, holder: str):
        super().__init__(field, str(target), "an output no other run is using")
        self.target, self.holder = target, holder
        self.args = (f"{target} is in use by another run ({holder or 'holder unknown'}); "
                     f"wait for it to end or choose another {field}",)

    def __str__(self) -> str:
        return self.args[0]


def check_writable(path: str | Path, field: str, is_file: bool = False) -> Path:
    """`path` (a folder, or with is_file a file) can be created or replaced; nothing is
    written. Returns the path."""
    path = Path(path)
    if is_file and path.is_dir():
        raise ConfigError(field, str(path), "a file path (this is a folder)")
    if not is_file and path.exists() and not path.is_dir():
        raise ConfigError(field, str(path), "a folder path (this is a file)")
    probe = path.parent if is_file else path
    while not probe.exists():
        if probe.is_symlink():      # a dangling link: mkdir would fail
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ConfigError(field, str(path), f"a path whose parents are folders ({probe} is "
                          "a file)")
    try:
        fd, name = tempfile.mkstemp(prefix=".write-probe-", dir=probe)
        os.close(fd)
        os.unlink(name)
    except OSError as err:
        raise ConfigError(field, str(path), f"a writable location ({probe}: "
                          f"{err.strerror})") from err
    return path


def lock_path(target: str | Path, is_file: bool = False) -> Path:
    target = Path(target)
    return target.parent / f".{target.name}.lock" if is_file else target / LOCK_NAME


_HELD: dict[Path, list] = {}     # lock file -> [fd, depth]: re-entrant within a process


@contextlib.contextmanager
def hold(target: str | Path, field: str = "--out", is_file: bool = False) -> Iterator[Path]:
    """Hold the exclusive lock of an output folder (or file) for the block. Re-entrant in
    one process (an API call inside a CLI that already holds it)."""
    lock = lock_path(target, is_file).resolve()
    if lock in _HELD:
        _HELD[lock][1] += 1
        try:
            yield Path(target)
        finally:
            _HELD[lock][1] -= 1
        return
    made = not lock.parent.exists()
    lock.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        holder = _read_holder(fd)
        os.close(fd)
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise OutputBusy(field, Path(target), holder) from None
        raise
    os.ftruncate(fd, 0)
    os.write(fd, (f"pid {os.getpid()} on {socket.gethostname()} since "
                  f"{time.strftime('%Y-%m-%d %H:%M:%S')}\n").encode())
    _HELD[lock] = [fd, 1]
    try:
        yield Path(target)
    finally:
        _HELD[lock][1] -= 1
        if _HELD[lock][1] == 0:
            del _HELD[lock]
            if made and not is_file and [p.name for p in lock.parent.iterdir()] == [lock.name]:
                os.unlink(lock)     # refused before any output: leave nothing behind
                os.rmdir(lock.parent)
            os.close(fd)            # releases the flock


@contextlib.contextmanager
def hold_on_rank0(target: str | Path, comm, field: str = "--out") -> Iterator[Path]:
    """`hold` for an MPI run: rank 0 holds the lock for all ranks; a refusal (OutputBusy)
    is raised on every rank."""
    with contextlib.ExitStack() as stack:
        holder = None
        if comm.rank == 0:
            try:
                stack.enter_context(hold(target, field))
            except OutputBusy as err:
                holder = err.holder or "holder unknown"
        holder = comm.bcast(holder, root=0)
        if holder is not None:
            raise OutputBusy(field, Path(target), holder)
        yield Path(target)


def _read_holder(fd: int) -> str:
    try:
        return os.pread(fd, 200, 0).decode(errors="replace").strip()
    except OSError:
        return ""


def _held(lock: Path) -> bool:
    """Some process (this one included) holds the flock of this lock file."""
    if lock.resolve() in _HELD:
        return True
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)


def held_locks(folder: str | Path) -> list[Path]:
    """The lock files in `folder` (its own and its files') that another process holds."""
    folder = Path(folder)
    locks = [folder / LOCK_NAME] + sorted(folder.glob(".*.lock"))
    return [p for p in locks if p.is_file() and p.resolve() not in _HELD and _held(p)]


def wait_free(folder: str | Path, timeout_s: float) -> bool:
    """Wait up to timeout_s until no other process holds a lock in `folder`; True if so."""
    end = time.monotonic() + timeout_s
    while held_locks(folder):
        if time.monotonic() > end:
            return False
        time.sleep(0.2)
    return True
