"""Discrete element method for granular media (paper §2): a Numba engine (particles, contact
laws, walls, neighbour search, integrator: see docs/dem_engine.md) and, around it, the
biaxial compression test (packings, membrane, stages), output (dem.h5 + XDMF), checkpoints,
a generic scene from files, plots and the `python -m dem` command line."""

import os

import numba

from common.numba_cache import drop_stale_cache

drop_stale_cache(__file__)  # cached kernels inline code from sibling files


def prefer_openmp() -> None:
    """Put OpenMP first in numba's threading-layer order (entry points call this: the order
    is global to the process, so importing `dem` leaves it alone).

    GNU OpenMP's idle workers spin, so a parallel region starts in ~2 us on two threads,
    where TBB's sleeping workers take 10-400 us to wake (more than a whole step at N = 1e3;
    docs/dem_engine.md "Threads"). Takes effect if no parallel kernel has run yet in this
    process; the NUMBA_THREADING_LAYER(_PRIORITY) variables of a user win."""
    if not {"NUMBA_THREADING_LAYER", "NUMBA_THREADING_LAYER_PRIORITY"} & set(os.environ):
        numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]
