"""Calibration of the micropolar continuum on a DEM biaxial test, as an inverse problem.

Public API (docs/calibration.md):

    locate(dem_h5, cfg=None) -> dict
        band onset (concentration of the strain over a window), collapse, compared frame.
    calibrate(dem_h5, homog_h5, homog_moduli_h5, out, cfg=None, located=None) -> dict
        material at onset, Cosserat moduli from the homogenised fields, internal length by
        FEM reruns; writes out/calibration.json and out/fem_NN/ (the FEM runs).
    band_onset, collapse_strain, compared_frame, strain_concentration   (onset.py)
    fit_cosserat_moduli, linear_fit                                     (moduli.py)
    solve_internal_length                                               (inverse.py)
    DEFAULTS, validate                                                  (the options)

CLI: `python -m calibration locate DEM_H5` and
`python -m calibration run DEM_H5 HOMOG_H5 HOMOG_MODULI_H5 --out DIR [--config C.toml]`.
"""

from .api import DEFAULTS, calibrate, locate, validate
from .inverse import solve_internal_length
from .moduli import fit_cosserat_moduli, linear_fit
from .onset import band_onset, collapse_strain, compared_frame, strain_concentration

__all__ = ["DEFAULTS", "band_onset", "calibrate", "collapse_strain", "compared_frame",
           "fit_cosserat_moduli", "linear_fit", "locate", "solve_internal_length",
           "strain_concentration", "validate"]
