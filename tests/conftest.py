"""pytest set-up: dolfinx_solver must be imported before dolfinx/petsc4py (it loads the MPI library first)."""

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "2")

try:  # the MPI library must be loaded before anything imports petsc4py or dolfinx
    import dolfinx_solver  # noqa: F401
except ImportError:  # pragma: no cover - only DEM/homogenisation tests can run then
    pass
