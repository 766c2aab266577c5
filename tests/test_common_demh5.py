"""The dem.h5 conventions (common/demh5.py) on a synthetic file whose frame 0 (the as-packed
state) is 2 % looser than the consolidated frames (workflows/wf_helpers.write_dem_h5)."""

import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "workflows"))
from wf_helpers import write_dem_h5  # noqa: E402

from common.demh5 import (  # noqa: E402
    consolidated_frame,
    frame_strains,
    shearing_curves,
    specimen_extent,
)


def test_specimen_is_the_consolidated_frame_not_the_as_packed_one(tmp_path):
    src = write_dem_h5(tmp_path / "dem.h5")
    assert consolidated_frame(src) == 1
    geo = specimen_extent(src)
    with h5py.File(src) as f:
        r = f["particles/radius"][()]
        x0, x1 = f["frames/000000/x"][()], f["frames/000001/x"][()]
    width = lambda x: float((x[:, 0] + r).max() - (x[:, 0] - r).min())  # noqa: E731
    assert geo["frame"] == 1
    assert geo["width"] == pytest.approx(width(x1), rel=1e-12)
    assert abs(geo["width"] - width(x0)) > 0.01 * width(x1)   # 2 % apart: must not match


def test_no_shearing_frame_is_an_error(tmp_path):
    src = write_dem_h5(tmp_path / "dem.h5")
    with h5py.File(src, "r+") as f:
        for g in f["frames"].values():
            g.attrs["stage"] = "consolidation"
    with pytest.raises(ValueError, match="shearing"):
        consolidated_frame(src)


def test_curves_start_at_the_consolidated_frame(tmp_path):
    """History rows before the consolidated frame's time are not part of the curves."""
    src = write_dem_h5(tmp_path / "dem.h5")
    with h5py.File(src, "r+") as f:
        f["frames/000001"].attrs["t"] = 10.0     # history t = 0, 1, 2, ...
    c = shearing_curves(src)
    with h5py.File(src) as f:
        e = f["history/axial_strain"][()]
    assert len(c["axial_strain"]) == len(e) - 10
    np.testing.assert_allclose(c["axial_strain"], e[10:] - e[10], atol=1e-15)
    np.testing.assert_allclose(c["lateral_strain"], c["volumetric_strain"] - c["axial_strain"])


def test_frame_strains_are_rezeroed_at_the_consolidated_frame(tmp_path):
    src = write_dem_h5(tmp_path / "dem.h5")
    with h5py.File(src, "r+") as f:
        f["frames/000001"].attrs["axial_strain"] = 0.01
        f["frames/000002"].attrs["axial_strain"] = 0.05
    assert frame_strains(src) == pytest.approx({1: 0.0, 2: 0.04})
