"""On an equilibrated periodic DEM packing (generated here: a periodic file scene run by
`python -m dem`; slow): dem.h5 carries the box, REVs across the boundary are complete
(minimum images), so the mean REV stress equals the virial stress of the box
(-1/V sum_c f_c (x) (x_a - x_b), nearest images) within 2 % at six mean diameters, in 2-d
and 3-d. Skipped, with the reason, only when `python -m dem` cannot produce a file."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from homog_helpers import PERIODIC_CASES, periodic_dem_h5

from common.periodic import minimum_image
from homogenisation import homogenise_frame, open_dem

pytestmark = pytest.mark.slow

def _periodic_dem(dim, out: Path):
    if importlib.util.find_spec("dem") is None:
        pytest.skip("the dem package is not importable: no dem.h5 can be produced")
    path, res = periodic_dem_h5(dim, out, *PERIODIC_CASES[dim])
    assert res.returncode == 0 and path.is_file(), (
        f"python -m dem run (periodic {dim}-d) failed (rc {res.returncode}): "
        f"{res.stderr.strip()[-300:]}")
    return path


def _virial(fr, box, volume):
    """-1/V sum over the particle contacts of f (on pair[:, 0]) (x) (x_a - x_b)."""
    pp = fr.kind == 0
    a, b = fr.pair[pp, 0], fr.pair[pp, 1]
    branch = minimum_image(fr.x[a] - fr.x[b], np.where(box[2], box[1] - box[0], 0.0))
    return -np.einsum("ci,cj->ij", fr.force[pp], branch) / volume


@pytest.mark.parametrize("dim", [2, 3])
def test_mean_rev_stress_is_the_virial_stress_of_a_periodic_packing(dim, tmp_path):
    dem = open_dem(_periodic_dem(dim, tmp_path))
    assert dem.box is not None and dem.box[2].all()
    lo, hi, _ = dem.box
    num = dem.frame_numbers[-1]
    fr = dem.read_frame(num)
    volume = np.prod(hi - lo) * (dem.thickness if dim == 2 else 1.0)
    sigma = _virial(fr, dem.box, volume)
    centres = "all" if dim == 2 else "every:20"
    o = homogenise_frame(dem, num, rev_size=6.0, centres=centres, volume="tessellation",
                         derived=False)
    assert o["valid"].all()   # no REV is cut by the box: none is at a boundary
    assert np.median(o["residual_force"]) < 0.02   # the packing is in equilibrium
    T = o["T"].mean(0)
    assert np.all(np.diag(sigma) < 0)
    assert np.abs(T - sigma).max() < 0.02 * np.abs(np.diag(sigma)).mean(), (T, sigma)
