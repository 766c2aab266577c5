"""One-line progress display: stage, step, a quantity (e.g. axial strain) and an ETA."""

from __future__ import annotations

import sys
import time


class Progress:
    """Call `update(done, **values)`; prints at most every `every_s` seconds to stderr."""

    def __init__(self, stage: str, total: float, every_s: float = 2.0, stream=None,
                 enabled: bool = True):
        self.stage, self.total, self.every_s = stage, float(total), every_s
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self._last = -1e30

    def update(self, done: float, force: bool = False, **values) -> None:
        now = time.perf_counter()
        if not self.enabled or (not force and now - self._last < self.every_s):
            return
        self._last = now
        frac = min(max(done / self.total, 0.0), 1.0) if self.total > 0 else 1.0
        elapsed = now - self.t0
        eta = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
        extra = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                         for k, v in values.items())
        print(f"[{self.stage}] {100 * frac:5.1f}% {extra} elapsed {elapsed:.0f}s ETA {eta:.0f}s",
              file=self.stream, flush=True)

    def done(self, **values) -> None:
        self.update(self.total, force=True, **values)
