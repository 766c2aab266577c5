"""Numba's on-disk cache checks only the source file of the function it compiled, but a
cached kernel also holds the code of the functions it calls from other files (the DEM
sweep in engine.py inlines the contact law and the integrator). After an update of one
file, a stale kernel would run the old code against the new data layout. Each package that
caches kernels calls `drop_stale_cache(__file__)` before importing its modules: when a
source a kernel can see has changed since the cache was written, the package's cache files
are deleted and numba compiles afresh (once). The sources a kernel can see: the package's
modules that use numba and, transitively, the package's modules they import (their
functions are inlined, their constants frozen into the kernel); editing any other module
(a command line, a plot) keeps the cache.

The cache lives where numba puts it: the package's __pycache__, or, with NUMBA_CACHE_DIR
set (the Makefile sets it), NUMBA_CACHE_DIR/<package>_<sha1 of its folder>, numba's own
naming (numba.core.caching._CacheLocator.get_suitable_cache_subpath)."""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

_IMPORT = re.compile(r"^\s*from\s+(?:\.|(\w+)\.)(\w+)\s+import|^\s*import\s+(\w+)\.(\w+)",
                     re.MULTILINE)


def cache_dir(package_init: str) -> Path:
    """The folder numba caches the package's kernels in."""
    folder = os.path.dirname(os.path.abspath(package_init))
    root = os.environ.get("NUMBA_CACHE_DIR")
    if not root:
        return Path(folder) / "__pycache__"
    sub = os.path.split(folder)[-1] + "_" + hashlib.sha1(folder.encode()).hexdigest()
    return Path(root) / sub


def kernel_sources(pkg: Path) -> list[Path]:
    """The package's modules that use numba, and the package's modules they import."""
    text = {p.stem: p.read_text() for p in pkg.glob("*.py")}
    todo = [m for m, t in text.items() if re.search(r"^\s*(from|import)\s+numba", t, re.M)]
    seen = set(todo)
    while todo:
        for m in _IMPORT.finditer(text[todo.pop()]):
            owner, mod = (m.group(1), m.group(2)) if m.group(2) else (m.group(3), m.group(4))
            if owner in (None, pkg.name) and mod in text and mod not in seen:
                seen.add(mod)
                todo.append(mod)
    return sorted(pkg / f"{m}.py" for m in seen)


def drop_stale_cache(package_init: str) -> bool:
    """Delete the package's numba cache (*.nbi, *.nbc) if a source a kernel can see changed
    since it was written; returns True if something was deleted."""
    pkg = Path(package_init).resolve().parent
    digest = hashlib.sha256()
    for src in kernel_sources(pkg):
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
