"""Numba's on-disk cache checks only the source file of the function it compiled, but a
cached kernel also holds the code of the functions it calls from other files (the DEM
sweep in engine.py inlines the contact law and the integrator). After an update of one
file, a stale kernel would run the old code against the new data layout. Each package that
caches kernels calls `drop_stale_cache(__file__)` before importing its modules: when any
source file of the package has changed since the cache was written, the package's cache
files are deleted and numba compiles afresh (once)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def drop_stale_cache(package_init: str) -> bool:
    """Delete the package's numba cache (__pycache__/*.nbi, *.nbc) if its sources changed;
    returns True if something was deleted. NUMBA_CACHE_DIR set: the user manages it."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    pkg = Path(package_init).resolve().parent
    digest = hashlib.sha256()
    for src in sorted(pkg.glob("*.py")):
        digest.update(src.name.encode() + b"\0" + src.read_bytes())
    stamp = pkg / "__pycache__" / "numba-sources.sha256"
    new = digest.hexdigest()
    try:
        if stamp.read_text() == new:
            return False
    except OSError:
        pass
    dropped = False
    for f in list(pkg.glob("__pycache__/*.nbi")) + list(pkg.glob("__pycache__/*.nbc")):
        try:
            f.unlink()
            dropped = True
        except OSError:
            pass
    try:
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(new)
        os.replace(tmp, stamp)
    except OSError:  # a read-only install: numba then cannot cache either
        pass
    return dropped
