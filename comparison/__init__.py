"""Shear-band detection, cuts and quantitative agreement of homogenised DEM and micropolar FEM
fields (docs/design.md §7). Reads homog.h5 and fem.h5 through their file contracts only.

Public API: `compare`, `detect_band`, `Band`, `read_homog`, `read_fem`, `agreement`,
`horizontal_cut`, `normal_cut`, `line_cut`, `KernelSampler`, `GridSampler`.
"""

from common.band import Band, NoBandError, detect_band, fwhm

from .compare import compare
from .cuts import horizontal_cut, line_cut, normal_cut, parse_cut
from .fields import DEFAULT_QUANTITIES, QUANTITIES, read_fem, read_homog
from .metrics import agreement, normalise
from .sampling import GridSampler, KernelSampler

__all__ = ["Band", "NoBandError", "detect_band", "fwhm", "compare", "horizontal_cut",
           "line_cut", "normal_cut", "parse_cut", "DEFAULT_QUANTITIES", "QUANTITIES",
           "read_fem", "read_homog", "agreement", "normalise", "GridSampler", "KernelSampler"]
