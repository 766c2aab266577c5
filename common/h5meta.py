"""HDF5 output written atomically with the metadata every contract file carries (docs/design.md §4).

    with atomic_h5(path, kind="dem", config=cfg) as f:
        f["particles/radius"] = r

The file is written under a temporary name unique to the call (`path.RANDOM.partial`: two
runs never share one) and renamed onto `path` only when the block exits without error and the
file reads back (every dataset of an HDF5 file is read once), so a reader never sees a
half-written or corrupt file and a kill leaves the old one.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py

from common.config import ConfigError

UNITS = "mm-N-s-t"
_ROOT = Path(__file__).resolve().parent.parent


def code_version() -> str:
    """`git describe` of the checkout (with -dirty), or the package version outside git."""
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"], cwd=_ROOT,
            capture_output=True, text=True, timeout=5, check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "0.1.0"


def standard_attrs(format_version: str, config: Any = None, **extra: Any) -> dict[str, Any]:
    attrs = {
        "format_version": format_version,
        "units": UNITS,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "code_version": code_version(),
        "config": json.dumps(config if config is not None else {}, sort_keys=True, default=str),
    }
    attrs.update(extra)
    return attrs


def write_attrs(obj: h5py.Group, attrs: dict[str, Any]) -> None:
    for key, val in attrs.items():
        obj.attrs[key] = val


@contextlib.contextmanager
def atomic_path(path: str | Path, check=None) -> Iterator[Path]:
    """Yield a temporary sibling path unique to this call; rename it onto `path` on success
    (after `check(tmp)`, which raises if the file is bad), delete it on error."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(partial_name(path.name))
    try:
        yield tmp
        if check is not None:
            check(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def partial_name(name: str) -> str:
    """A temporary name for `name`, unique to this call (pid and a random token)."""
    return f"{name}.{os.getpid()}-{uuid.uuid4().hex[:12]}.partial"


class UnreadableOutput(RuntimeError):
    """A file just written does not read back (disk full, a second writer, a bad mount)."""


def read_back_h5(path: str | Path) -> int:
    """Open `path` and read every dataset once; returns the number of datasets. Raises
    UnreadableOutput naming the first object that fails."""
    n = 0
    failed: list[str] = []

    def visit(name, obj):
        nonlocal n
        if isinstance(obj, h5py.Dataset):
            try:
                obj[()]
            except Exception as err:  # noqa: BLE001 - any failure means unreadable
                failed.append(f"{name}: {err}")
                return True
            n += 1
        return None

    try:
        with h5py.File(path, "r") as f:
            dict(f.attrs)
            f.visititems(visit)
    except Exception as err:  # noqa: BLE001
        raise UnreadableOutput(f"{path} does not read back: {err}") from err
    if failed:
        raise UnreadableOutput(f"{path} does not read back: {failed[0]}")
    return n


@contextlib.contextmanager
def atomic_h5(path: str | Path, format_version: str, config: Any = None,
              **extra_attrs: Any) -> Iterator[h5py.File]:
    with atomic_path(path, check=read_back_h5) as tmp:
        with h5py.File(tmp, "w") as f:
            write_attrs(f, standard_attrs(format_version, config, **extra_attrs))
            yield f


@contextlib.contextmanager
def input_h5(path: str | Path, field: str, what: str = "HDF5 file") -> Iterator[h5py.File]:
    """A user's HDF5 input, open read-only for the block. Any failure to read it (not an
    HDF5 file, empty, truncated, corrupt, an object missing) becomes a ConfigError naming
    the file (exit 2), not a traceback."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(field, str(path), f"an existing {what}")
    try:
        with h5py.File(path, "r") as f:
            yield f
    except ConfigError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(field, str(path), f"a readable {what} ({reason})") from err


def check_input_h5(path: str | Path, field: str, what: str = "HDF5 file",
                   required: tuple[str, ...] = ()) -> Path:
    """Refuse (ConfigError) a user's HDF5 file that lacks one of `required` or does not read
    back completely (every dataset read once: for small files checked before any output)."""
    with input_h5(path, field, what) as f:
        missing = [r for r in required if r not in f]
    if missing:
        raise ConfigError(field, str(path), f"a {what} with /{missing[0]}")
    try:
        read_back_h5(path)
    except UnreadableOutput as err:
        raise ConfigError(field, str(path), f"a readable {what} ({err})") from err
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def jsonable(obj):
    """A result dict made JSON-safe: numpy scalars and arrays to Python, non-finite floats
    to None (JSON has no NaN), paths to strings, keys starting with "_" (in-memory
    companions such as sampled profiles) dropped."""
    import math
    from pathlib import PurePath

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, PurePath):
        return str(obj)
    return obj
