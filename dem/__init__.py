"""Discrete element method for granular media (paper §2): a Numba engine (particles, contact
laws, walls, neighbour search, integrator: see docs/dem_engine.md) and, around it, the
biaxial compression test (packings, membrane, stages), output (dem.h5 + XDMF), checkpoints,
a generic scene from files, plots and the `python -m dem` command line."""

from common.numba_cache import drop_stale_cache

drop_stale_cache(__file__)  # cached kernels inline code from sibling files
