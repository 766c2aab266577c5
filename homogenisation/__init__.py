"""Particle-centre homogenisation of DEM frames to micropolar fields (paper §3, docs/design.md §5).

Reads dem.h5 through the file contract of docs/design.md §4 only; writes homog.h5.

Public API (numpy arrays; R = number of REVs, D = 2 or 3, P = 1 in 2-d, 3 in 3-d):

    homogenise_frame(dem, frame, *, rev_size=1.0, centres="all", reference="first",
                     volume="polygon", derived=True) -> dict[str, np.ndarray]
        dem: a path or `open_dem(path)`; frame: a stored frame number.
        rev_size: d in mean diameters (>= 0.5). centres: "all" | "interior" | "every:K" |
        "grid:S" | "i,j,k" | int array. reference: "first" | "previous" | "x0" | frame
        number (the state u and phi are measured from). volume: "polygon" (paper's V_R,
        default) | "tessellation" (contact-associated, unbiased; see tessellation.py).
        Returns: centre (R,) int, x (R,D) REV centroid, x_centre (R,D), volume (R,) the
        stress volume, volume_polygon (R,), n_particles, n_boundary (R,), T (R,D,D),
        M (R,D) / (R,3,3), Mbar (same), eps (R,D,D), kappa (same as M), phi (R,P),
        residual_force, residual_moment (R,) normalised eqs. (9)/(10), valid (R,) bool,
        and with derived=True: T_sym, T_skew, pressure, q, skew_stress, couple_stress,
        eps_vol, eps_dev, skew_strain, curvature (fields.py documents each).
        Invalid REVs (< 3 boundary particles in 2-d, < 4 or a flat hull in 3-d) keep their
        row with valid=False and NaN fields.

    homogenise(x, radius, phi, pair, kind, force, point, *, u, phi_ref=None, d,
               centres=None, thickness=1.0, volume="polygon") -> dict
        the same on raw arrays (contract layout), d in mm, u given (N,D).

    open_dem(path) -> DemFile (.dim, .thickness, .radius, .frame_numbers, .read_frame(n))
    read_homog(path, frame=None) -> dict of one frame of a homog.h5 (+ 'grid' if stored)
    interpolate_to_grid(out, spacing, width=None, names=None) -> dict (x, shape, fields)
    derived_fields(out) -> dict;  scalar_field(out, name) -> (R,) array
    run(dem_h5, out, rev_size=1.0, frames="all", centres="all", grid=None,
        reference="first", volume="polygon", grid_width=None) -> Path  (the CLI `run`)
    rev_size_study(dem_h5, frame, sizes=(1, 1.5, 2, 3, 4), reference="first",
                   volume="polygon") -> list[dict]  (the CLI `study`; write_study writes it)

homog.h5 root attributes: `rev_size` is d in mean diameters, `rev_radius` the same in mm.
"""

from .api import homogenise_frame, select_centres
from .averaging import homogenise
from .demfile import DemFile, open_dem
from .fields import derived_fields, interpolate_to_grid, scalar_field
from .output import read_homog, run
from .study import rev_size_study, write_study

__all__ = ["DemFile", "derived_fields", "homogenise", "homogenise_frame",
           "interpolate_to_grid", "open_dem", "read_homog", "rev_size_study", "run",
           "scalar_field", "select_centres", "write_study"]

from common.numba_cache import drop_stale_cache

drop_stale_cache(__file__)  # cached kernels inline code from sibling files
