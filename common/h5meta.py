"""HDF5 output written atomically with the metadata every contract file carries (docs/design.md §4).

    with atomic_h5(path, kind="dem", config=cfg) as f:
        f["particles/radius"] = r

The file is written as `path.partial-PID` and renamed onto `path` only when the block exits
without error, so a reader never sees a half-written file and a kill leaves the old one.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py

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
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling path; rename it onto `path` on success, delete it on error."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.partial-{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_h5(path: str | Path, format_version: str, config: Any = None,
              **extra_attrs: Any) -> Iterator[h5py.File]:
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            write_attrs(f, standard_attrs(format_version, config, **extra_attrs))
            yield f


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
