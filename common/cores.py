"""The cores of this machine, handed out to the processes one workflow starts.

The workflow runs stages in threads (a DEM, the mono and poly calibrations side by side);
each tool it starts takes its cores here first, so MPI ranks never oversubscribe the
machine (MPICH's ranks spin while they wait, and a spinning rank slows its neighbour more
than it gains). A tool asks for up to n cores and gets as many as are free, at least one:
a FEM run that finds one core busy with a DEM starts on the other rather than waiting
(its results do not depend on the rank count, docs/micropolar_fem.md)."""

from __future__ import annotations

import contextlib
import os
import threading


class CorePool:
    def __init__(self, cores: int):
        self.cores, self.free = cores, cores
        self.cond = threading.Condition()

    @contextlib.contextmanager
    def take(self, n: int, exact: bool = False):
        """Wait for a free core, then hold min(n, free) of them; with `exact` (a tool whose
        rank count is part of its result or checkpoint: LAMMPS) wait for min(n, cores).
        Yields the count held."""
        need = max(1, min(n, self.cores)) if exact else 1
        with self.cond:
            self.cond.wait_for(lambda: self.free >= need)
            got = max(need, min(n, self.free))
            self.free -= got
        try:
            yield got
        finally:
            with self.cond:
                self.free += got
                self.cond.notify_all()


CORES = CorePool(os.cpu_count() or 1)
