"""workflows.calibrate and the homogenisation stage on a synthetic dem.h5 whose frame 0 (the
as-packed state) is 2 % looser than the consolidated frames (wf_helpers.write_dem_h5)."""

import math
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from wf_helpers import write_dem_h5

import workflows.paper as paper
from workflows.calibrate import consolidated_frame, dem_curves, specimen_geometry
from workflows.stages import StageContext


def test_specimen_is_the_consolidated_frame_not_the_as_packed_one(tmp_path):
    src = write_dem_h5(tmp_path / "dem.h5")
    assert consolidated_frame(src) == 1
    geo = specimen_geometry(src)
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
    """History rows before the consolidated frame's time are not part of the fitted curve."""
    src = write_dem_h5(tmp_path / "dem.h5")
    with h5py.File(src, "r+") as f:
        f["frames/000001"].attrs["t"] = 10.0     # history t = 0, 1, 2, ...
    c = dem_curves(src)
    with h5py.File(src) as f:
        e = f["history/axial_strain"][()]
    assert len(c["axial_strain"]) == len(e) - 10
    np.testing.assert_allclose(c["axial_strain"], e[10:] - e[10], atol=1e-15)


def test_homog_stage_passes_the_consolidated_frame_as_reference(tmp_path, monkeypatch):
    write_dem_h5(tmp_path / "dem.h5")
    seen = []
    monkeypatch.setattr(paper, "run_tool", lambda ctx, args, **kw: seen.append(args))
    d = tmp_path / "homog"
    d.mkdir()
    inputs = {"dem_mono2d": {"dir": str(tmp_path), "summary": {"files": {"dem_h5": "dem.h5"}}}}
    cfg = dict(paper.HOMOG["tiny"], dem="dem_mono2d")
    paper.stage_homog(StageContext("homog_mono2d", d, cfg, inputs, tmp_path, log=lambda m: 0))
    args = seen[-1]
    assert args[args.index("--reference") + 1] == "1"


def test_collapse_ends_the_fitted_curve_and_the_report_names_the_fitted_parameters(tmp_path):
    """A one-row loss of most of the deviator (the quick mono DEM run at 9 %) is cut off;
    the calibration then fits (no closed-form fallback) and reports level and parameters."""
    from workflows.calibrate import calibrate_fem, truncate_at_collapse

    src = write_dem_h5(tmp_path / "dem.h5")
    with h5py.File(src, "r+") as f:
        sa = f["history/axial_stress"][()]
        sa[-8:] = 0.6 * f["history/lateral_stress"][-8:]
        f["history/axial_stress"][...] = sa
    c, at = truncate_at_collapse(dem_curves(src))
    e = dem_curves(src)["axial_strain"]
    assert at == pytest.approx(e[-8]) and len(c["axial_strain"]) == len(e) - 8
    smooth, none = truncate_at_collapse(dem_curves(write_dem_h5(tmp_path / "ok.h5")))
    assert none is None and len(smooth["axial_strain"]) == len(e)
    fem, rep = calibrate_fem(src, {})
    assert rep["fit_error"] is None and rep["converged"]
    # the FEM still runs over the DEM test's whole range (the compared frames lie there)
    assert fem["loading"]["axial_strain"] == pytest.approx(min(e[-1], 0.10))
    assert rep["collapse_strain"] == pytest.approx(e[-8])
    assert {"beta", "psi2"} <= set(rep["fitted"]) and rep["level"] in rep["method"]
    assert rep["phi_peak_fit_deg"] == pytest.approx(rep["phi_peak_dem_deg"], abs=0.1)
    assert rep["psi_fit_deg"] == pytest.approx(rep["psi_dem_deg"], abs=0.15)


def test_fem_config_keeps_the_fem_localisation_parameters(tmp_path):
    """The workflow fits elasticity, peak friction and dilatancy, but keeps the FEM
    biaxial default's softening law and scales its element size and trigger zone to the
    specimen (same elements across, same relative weak zone as the FEM biaxial test's tuned run)."""
    from micropolar_fem.config import DEFAULTS, QUICK
    from workflows.calibrate import calibrate_fem

    src = write_dem_h5(tmp_path / "dem.h5")
    fem, rep = calibrate_fem(src, {"quick": True})
    m, d = fem["material"], DEFAULTS["material"]
    assert m["xi_h"] == d["xi_h"] and m["xi_s"] == d["xi_s"]
    assert m["beta0"] / m["beta"] == pytest.approx(d["beta0"] / d["beta"], rel=1e-12)
    assert m["beta_res"] / m["beta"] == pytest.approx(d["beta_res"] / d["beta"], rel=1e-12)
    s = fem["geometry"]["width"] / DEFAULTS["geometry"]["width"]
    assert fem["geometry"]["h"] == pytest.approx(QUICK["geometry"]["h"] * s, rel=1e-5)
    assert fem["trigger"]["size"] == pytest.approx(DEFAULTS["trigger"]["size"] * s, rel=1e-5)
    assert "defaults" in rep["softening_law"]


# ---------------------------------------------------------------- internal length from the band

def _homog_with_band(path, width, angle=60.0, Phi=0.02):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "comparison"))
    from cmp_helpers import write_homog_h5
    return write_homog_h5(path, angle_deg=angle, centre=(20.0, 40.0), width=width,
                          Phi=Phi, strains=(0.08,))


@pytest.mark.parametrize("width,angle", [(2.0, 60.0), (3.6, 120.0), (5.0, 60.0)])
def test_internal_length_recovers_l_from_a_synthetic_dem_band(tmp_path, width, angle):
    """A rotation band of FWHM w in homog.h5: the compare stage's detector sees it through
    the MLS kernel (Gaussian weight, length ℓ_k = rev_radius/2 = 0.5 mm, on a REV lattice
    of 1 mm: a convolution, FWHM² = w² + (2√(2 ln 2) ℓ_k)²), and the rule returns
    l = FWHM / band_width_per_length and h = h_per_length · l."""
    from workflows.calibrate import CALIBRATION_DEFAULTS, internal_length_and_mesh

    src = _homog_with_band(tmp_path / "homog.h5", width, angle)
    k = 12.0
    cfg = {**CALIBRATION_DEFAULTS, "band_width_per_length": k, "min_h": 0.01}
    got = internal_length_and_mesh(cfg, {"width": 40.0, "mean_diameter": 1.0}, src)
    seen = math.hypot(width, 2 * math.sqrt(2 * math.log(2)) * 0.5)
    assert got["internal_length_rule"] == "band_width"
    assert got["dem_band_width"] == pytest.approx(seen, rel=0.01)
    assert got["internal_length"] == pytest.approx(seen / k, rel=0.01)
    assert got["h"] == pytest.approx(2.0 * got["internal_length"], rel=1e-12)
    assert got["dem_band_angle_deg"] == pytest.approx(60.0, abs=0.2)


def test_no_dem_band_falls_back_to_the_grain_diameter_rule_and_says_so(tmp_path):
    from workflows.calibrate import CALIBRATION_DEFAULTS, internal_length_and_mesh

    src = _homog_with_band(tmp_path / "homog.h5", 3.0, Phi=0.0)   # no rotation anywhere
    geo = {"width": 20.0, "mean_diameter": 1.1}
    got = internal_length_and_mesh(dict(CALIBRATION_DEFAULTS, internal_length_factor=0.5),
                                   geo, src)
    assert got["internal_length_rule"].startswith("grain_diameter (fallback: ")
    assert got["internal_length"] == pytest.approx(0.55) and got["dem_band_width"] is None
    old = internal_length_and_mesh(dict(CALIBRATION_DEFAULTS, internal_length="grain_diameter"),
                                   geo, _homog_with_band(tmp_path / "b.h5", 3.0))
    assert old["internal_length_rule"] == "grain_diameter" and old["internal_length"] == 1.1


def test_mesh_size_follows_l_within_the_cost_floor_and_the_scaled_size():
    from workflows.calibrate import mesh_size_for_length
    assert mesh_size_for_length(0.3, 2.0, 0.5, 1.0) == pytest.approx(0.6)
    assert mesh_size_for_length(0.1, 2.0, 0.5, 1.0) == 0.5      # floor: the quick budget
    assert mesh_size_for_length(0.8, 2.0, 0.5, 1.0) == 1.0      # never coarser than before


@pytest.mark.parametrize("platens,option,expect", [(None, "dem", "rough"),
                                                   ("smooth", "dem", "smooth"),
                                                   ("smooth", "rough", "rough")])
def test_fem_top_platen_follows_the_dem_platens(tmp_path, platens, option, expect):
    """The DEM's platens carry friction (rough) unless its scene says otherwise; a dem.h5
    written before `specimen.platens` existed had rough platens."""
    import json

    from workflows.calibrate import calibrate_fem

    src = write_dem_h5(tmp_path / "dem.h5")
    if platens:
        with h5py.File(src, "r+") as f:
            cfg = json.loads(f.attrs["config"])
            cfg["specimen"] = {"platens": platens}
            f.attrs["config"] = json.dumps(cfg)
    fem, rep = calibrate_fem(src, {"top_platen": option, "internal_length": "grain_diameter"})
    assert fem["bc"]["top_platen"] == expect == rep["top_platen"]


@pytest.mark.parametrize("key,value", [("internal_length", "width"), ("top_platen", "free"),
                                       ("band_width_per_length", 0.0), ("min_h", -1.0),
                                       ("h_per_length", "2"), ("fit_softening", 1)])
def test_bad_calibration_option_names_the_field(key, value):
    from common.config import ConfigError
    with pytest.raises(ConfigError) as e:
        paper.paper_stages("quick", {"calibrate": {key: value}})
    assert e.value.field == f"calibrate.{key}"
