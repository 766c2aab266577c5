"""The inverse loop on a FEM-made target: a FEM run of known internal length l*, seen as
the homogeniser sees a continuum (comparison.fields.as_homogenised at REV centres), is the
"DEM"; the loop started at 2 l* must recover l* within 5 %. Real FEM runs (slow)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "comparison"))
from cmp_helpers import rev_centres, write_homog_h5  # noqa: E402

from calibration.api import fem_band, run_fem  # noqa: E402
from calibration.inverse import solve_internal_length  # noqa: E402
from comparison.fields import as_homogenised, read_fem  # noqa: E402
from micropolar_fem.config import DEFAULTS  # noqa: E402

W, H, STRAIN = 12.0, 24.0, 0.05
L_TRUE = 0.2


def fem_config(ell: float) -> dict:
    mat = {k: v for k, v in DEFAULTS["material"].items() if k != "model"}
    mat["l"] = ell
    return {"geometry": {"width": W, "height": H, "h": 0.4}, "material": mat,
            "trigger": {"size": 2.4}, "bc": {"top_platen": "smooth"},
            "loading": {"axial_strain": STRAIN, "n_steps": 12},
            "output": {"grid_spacing": 0.4, "every": 1}}


class _Rev:   # the REV centres and window that as_homogenised reads off a DEM state
    points = rev_centres(W=W, H=H, d=1.0)
    meta = {"rev_radius": 1.0, "kernel_length": 0.5}
    sampler = None


@pytest.mark.slow
def test_loop_recovers_the_length_of_a_fem_made_target(tmp_path):
    target = run_fem(fem_config(L_TRUE), tmp_path / "target")
    seen = as_homogenised(read_fem(target, ("strain", STRAIN)), _Rev,
                          configuration="reference")
    homog = write_homog_h5(tmp_path / "target_homog.h5", centres=seen.points,
                           strains=(STRAIN,), field_fn=lambda p, e: seen.fields)
    band, _, _ = fem_band(homog, target, 1)
    assert band is not None, "the target FEM formed no band"
    runs = []

    def width_of(ell):
        d = run_fem(fem_config(ell), tmp_path / f"fem_{len(runs):02d}")
        _, bf, _ = fem_band(homog, d, 1)
        runs.append((ell, bf.width))
        return bf.width

    # w ~ l^0.46: a 1 % width tolerance bounds the length error by about 2.2 %
    res = solve_internal_length(band.width, width_of, 2 * L_TRUE, tol=0.01, max_iter=5)
    assert res["converged"], res["iterations"]
    assert res["l"] == pytest.approx(L_TRUE, rel=0.05)
    # the FEM's band width grows with l, as the loop's model of it assumes
    ls, ws = np.array(runs).T
    order = np.argsort(ls)
    assert np.all(np.diff(ws[order]) > 0)
