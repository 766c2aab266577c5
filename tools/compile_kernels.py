"""Compile every Numba kernel (and dolfinx form) the quick paper workflow uses, once, into the
caches, so that the first `make run` and `make test` pay no compilation: the `tiny` paper
workflow (the same stages and code paths as `quick` on small specimens) in a temporary
folder, which is then deleted. The Makefile's set-up step runs it after installing.

    python tools/compile_kernels.py      (NUMBA_CACHE_DIR as for the runs: the Makefile's)
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    out = Path(tempfile.mkdtemp(prefix="compile-kernels-"))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH",
                                                                              ""))
    t0 = time.perf_counter()
    print("compiling the kernels once (the tiny paper workflow; a few minutes the first "
          "time) ...", file=sys.stderr, flush=True)
    try:
        p = subprocess.run([sys.executable, "-m", "workflows", "run", "paper", "--size", "tiny",
                            "--out", str(out)], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    if p.returncode != 0:
        print(p.stderr[-3000:], file=sys.stderr)
        print(f"compile_kernels: the tiny workflow failed ({p.returncode}); the kernels "
              "compile on first use instead", file=sys.stderr)
        return 0        # not fatal for the set-up: a run compiles what it needs
    print(f"compiled in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
