"""Numba's on-disk cache checks only the source file of the function it compiled, but a
cached kernel also holds the code of the functions it calls from other files (the DEM
sweep in engine.py inlines the contact law and the integrator). After an update of one
file, a stale kernel would run the old code against the new data layout. Each package that
caches kernels calls `drop_stale_cache(__file__)` before importing its modules: when any
source file of the package has changed since the cache was written, the package's cache
files are deleted and numba compiles afresh (once).

The cache lives where numba puts it: the package's __pycache__, or, with NUMBA_CACHE_DIR
set (the Makefile sets it), NUMBA_CACHE_DIR/<package>_<sha1 of its folder>, numba's own
naming (numba.core.caching._CacheLocator.get_suitable_cache_subpath)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def cache_dir(package_init: str) -> Path:
    """The folder numba caches the package's kernels in."""
    folder = os.path.dirname(os.path.abspath(package_init))
    root = os.environ.get("NUMBA_CACHE_DIR")
    if not root:
        return Path(folder) / "__pycache__"
    sub = os.path.split(folder)[-1] + "_" + hashlib.sha1(folder.encode()).hexdigest()
    return Path(root) / sub


def drop_stale_cache(package_init: str) -> bool:
    """Delete the package's numba cache (*.nbi, *.nbc) if its sources changed since it was
    written; returns True if something was deleted."""
    pkg = Path(package_init).resolve().parent
    digest = hashlib.sha256()
    for src in sorted(pkg.glob("*.py")):
        digest.update(src.name.encode() + b"\0" + src.read_bytes())
    cache = cache_dir(package_init)
    stamp = cache / "numba-sources.sha256"
    new = digest.hexdigest()
    try:
        if stamp.read_text() == new:
            return False
    except OSError:
        pass
    dropped = False
    for f in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
        try:
            f.unlink()
            dropped = True
        except OSError:
            pass
    try:
        cache.mkdir(parents=True, exist_ok=True)
        tmp = stamp.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(new)
        os.replace(tmp, stamp)
    except OSError:  # a read-only install: numba then cannot cache either
        pass
    return dropped
