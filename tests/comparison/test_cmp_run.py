"""End to end on synthetic contract files: compare() and `python -m comparison run`."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cmp_helpers import band_fields, write_fem_h5, write_homog_h5

from comparison import compare

ROOT = Path(__file__).resolve().parents[2]
# the detector and sampling on each model's raw fields (the FEM without the REV window);
# the matched path (one indicator, one window) is tested at the end of the file
RAW = {"dem_indicator": "rotation", "fem_indicator": "plastic_strain", "window": "none"}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cmp")
    # DEM band: 60°, FWHM 4 mm through (20, 40); FEM band: 55°, FWHM 5 mm through (21, 40)
    write_homog_h5(d / "homog.h5", angle_deg=60.0, centre=(20.0, 40.0), width=4.0,
                   invalid_every=17)
    write_fem_h5(d / "fem.h5", angle_deg=55.0, centre=(21.0, 40.0), width=5.0)
    return d


def test_compare_recovers_both_bands_and_their_difference(files, tmp_path):
    # the synthetic REV centres are the undeformed points X: compared on the FEM's mesh points
    r = compare(files / "homog.h5", files, out=tmp_path, n_points=161,
                configuration="reference", **RAW)
    bd, bf = r["dem"]["band"], r["fem"]["band"]
    # FEM on its own 0.5 mm grid: the grid tolerances of test_cmp_band
    assert bf["inclination_deg"] == pytest.approx(55.0, abs=0.05)
    assert bf["width"] == pytest.approx(5.0, abs=0.05)
    # DEM through the MLS kernel (ℓ = 0.5 mm over ~1 mm REV spacing): the kernel widens a
    # Gaussian band to about √(w² + (2.355 ℓ)²) = 4.16 mm; angle within 0.2°
    assert bd["inclination_deg"] == pytest.approx(60.0, abs=0.2)
    assert bd["width"] == pytest.approx((4.0**2 + (2.355 * 0.5) ** 2) ** 0.5, rel=0.03)
    ba = r["band_agreement"]
    assert ba["angle_difference_deg"] == pytest.approx(5.0, abs=0.25)
    # the synthetic DEM is aligned by its bounding box; its band centres differ by 1 mm in x,
    # i.e. 1·sin(55°) = 0.82 mm normal to the FEM band, up to the alignment shift (< 0.3 mm)
    assert abs(ba["centre_offset"]) == pytest.approx(0.82, abs=0.35)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m["quantities"]) >= {"m1", "kappa1", "skew_stress", "eps11", "phi"}
    phi = m["quantities"]["phi"]
    assert phi["peak_sign_agrees"] and phi["correlation"] > 0.8
    # horizontal cut at y = 40: the horizontal widths are w/sin θ
    wd, wf = 4.16 / 0.866, 5.0 / 0.819
    assert phi["width_ratio"] == pytest.approx(wd / wf, rel=0.05)
    assert (tmp_path / "cmp_fig6.png").stat().st_size < 300_000
    assert (tmp_path / "profiles.h5").exists()


def test_same_field_in_both_models_agrees(tmp_path):
    kw = dict(angle_deg=60.0, centre=(20.0, 40.0), width=6.0)
    write_homog_h5(tmp_path / "homog.h5", **kw)
    write_fem_h5(tmp_path / "fem.h5", **kw)
    r = compare(tmp_path / "homog.h5", tmp_path / "fem.h5", cut="normal", plot=False, **RAW)
    for q in ("phi", "eps12", "skew_stress", "m1"):
        m = r["quantities"][q]
        assert m["correlation"] > 0.99, q
        assert abs(m["lag"]) < 0.3, q


def test_cli_run_and_bad_input(files, tmp_path):
    env_py = sys.executable
    out = tmp_path / "o"
    p = subprocess.run([env_py, "-m", "comparison", "run", str(files / "homog.h5"),
                        str(files), "--cut", "line:0,30,40,30", "--out", str(out),
                        "--quantities", "phi,m1"], cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["cut"]["kind"] == "line" and set(m["quantities"]) == {"phi", "m1"}
    bad = subprocess.run([env_py, "-m", "comparison", "run", str(files / "homog.h5"),
                          str(files), "--cut", "diagonal"], cwd=ROOT, capture_output=True,
                         text=True)
    assert bad.returncode == 2
    assert "cut" in bad.stderr and "diagonal" in bad.stderr and "horizontal" in bad.stderr
    missing = subprocess.run([env_py, "-m", "comparison", "run", str(tmp_path / "nope.h5"),
                              str(files)], cwd=ROOT, capture_output=True, text=True)
    assert missing.returncode == 2 and "homog_h5" in missing.stderr


def test_dissipation_indicator_finds_the_dem_band(tmp_path):
    """homog.h5 with a per-REV `dissipation` (homogenisation writes it): the DEM band found
    from it is the file's 60° band (same detector tolerances as the rotation indicator);
    without the field the indicator says what is missing."""
    from comparison.compare import find_band
    from comparison.fields import read_homog

    write_homog_h5(tmp_path / "homog.h5", angle_deg=60.0, centre=(20.0, 40.0), width=4.0,
                   invalid_every=17, with_dissipation=True)
    write_fem_h5(tmp_path / "fem.h5", angle_deg=55.0, centre=(21.0, 40.0), width=5.0)
    band, err = find_band(read_homog(tmp_path / "homog.h5"), "dissipation", n_boot=50)
    assert err is None and band.angle_deg == pytest.approx(60.0, abs=0.5)
    res = compare(tmp_path / "homog.h5", tmp_path / "fem.h5", plot=False,
                  **{**RAW, "dem_indicator": "dissipation"})
    assert res["band_agreement"]["angle_difference_deg"] == pytest.approx(5.0, abs=0.5)
    write_homog_h5(tmp_path / "plain.h5", angle_deg=60.0, centre=(20.0, 40.0), width=4.0)
    band, err = find_band(read_homog(tmp_path / "plain.h5"), "dissipation")
    assert band is None and "dissipation" in err and "homog.h5" in err


@pytest.mark.parametrize("opt,value,field", [("--dem-frame", "7", "dem_frame"),
                                             ("--fem-step", "99", "fem_step")])
def test_frame_and_step_not_stored_exit_2_before_any_work(files, tmp_path, capsys, opt, value,
                                                          field):
    from comparison.cli import main

    out = tmp_path / "o"
    assert main(["run", str(files / "homog.h5"), str(files), opt, value,
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert field in err and value in err and "stored" in err
    assert not out.exists()


@pytest.mark.parametrize("which,attr,value", [("homog.h5", "format_version", "dem-1.0"),
                                              ("fem.h5", "format_version", "2"),
                                              ("fem.h5", "dim", 3)])
def test_unknown_format_or_3d_file_exit_2(files, tmp_path, capsys, which, attr, value):
    import shutil

    import h5py

    from comparison.cli import main

    d = tmp_path / "in"
    shutil.copytree(files, d)
    with h5py.File(d / which, "r+") as f:
        f.attrs[attr] = value
    out = tmp_path / "o"
    assert main(["run", str(d / "homog.h5"), str(d), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{which}:{attr}" in err and str(value) in err
    assert not out.exists()


def test_mirror_signs_are_those_of_the_reflected_band():
    """Closed form: the fields of a band at 60° reflected about x = a (x1 -> 2a − x1) are the
    fields of the band at 120° through the reflected centre with slip and rotation reversed
    (φ is a pseudo-scalar); MIRROR_SIGN must turn one into the other for every quantity."""
    from cmp_helpers import fem_points

    from comparison.fields import MIRROR_SIGN, scalar_quantity

    a = 20.0
    pts = fem_points(spacing=2.0)
    refl = pts.copy()
    refl[:, 0] = 2 * a - refl[:, 0]
    kw = dict(width=5.0, E0=((-0.001, 0.0), (0.0, -0.004)))
    f60 = band_fields(refl, angle_deg=60.0, centre=(17.0, 40.0), Gamma=0.05, Phi=0.02, **kw)
    f120 = band_fields(pts, angle_deg=120.0, centre=(2 * a - 17.0, 40.0), Gamma=-0.05,
                       Phi=-0.02, **kw)
    for q, sign in MIRROR_SIGN.items():
        lhs = sign * scalar_quantity(f60, q)
        rhs = scalar_quantity(f120, q)
        assert np.allclose(lhs, rhs, atol=1e-12 * np.abs(rhs).max()), q
        if np.abs(rhs).max() > 0 and q not in ("eps11", "eps22", "shear_strain", "m1",
                                                "kappa1"):
            # the sign matters: without it these quantities are anti-correlated
            assert not np.allclose(scalar_quantity(f60, q), rhs), q


def test_own_band_cuts_mirror_the_fem_that_chose_the_other_conjugate(tmp_path):
    """DEM band at 120° (slip and rotation of the reflected band), FEM band at 60°: along the
    cut normal to each model's own band, with the FEM mirrored, every quantity agrees; the
    paper's horizontal cut sees the two bands at different places."""
    W = 40.0
    write_homog_h5(tmp_path / "homog.h5", angle_deg=120.0, centre=(W - 18.0, 40.0), width=5.0,
                   Gamma=-0.05, Phi=-0.02)
    write_fem_h5(tmp_path / "fem.h5", angle_deg=60.0, centre=(18.0, 40.0), width=5.0)
    r = compare(tmp_path / "homog.h5", tmp_path / "fem.h5", plot=False, **RAW)
    nrm = r["normal"]
    assert nrm["fem_mirrored"] is True
    assert nrm["band_agreement"]["angle_difference_deg"] == pytest.approx(0.0, abs=0.3)
    for q in ("phi", "eps12", "skew_stress", "kappa1", "kappa2", "m1", "m2", "eps22"):
        m = nrm["quantities"][q]
        # the MLS kernel smooths the DEM side (ℓ = 0.5 mm against FWHM 5 mm)
        assert m["correlation"] > 0.97, (q, m["correlation"])
        assert abs(m["lag"]) < 0.3, q
    assert r["quantities"]["phi"]["correlation"] < 0.5     # horizontal: bands 8 mm apart


def _x_fields(p, e, bands):
    """Superposed band fields of several bands (homogeneous part once)."""
    out = None
    for k, kw in enumerate(bands):
        f = band_fields(p, **kw, **({} if k == 0 else {"E0": ((0, 0), (0, 0))}))
        out = f if out is None else {key: out[key] + f[key] for key in out}
    return out


def test_compare_reports_an_x_pair_and_cuts_its_dominant_arm(tmp_path):
    x_pair = [dict(angle_deg=120.0, centre=(20.0, 40.0), width=4.0, Phi=0.03, P=0.15),
              dict(angle_deg=60.0, centre=(20.0, 40.0), width=4.0, Phi=0.015, P=0.075)]
    write_homog_h5(tmp_path / "homog.h5", field_fn=lambda p, e: _x_fields(p, e, x_pair),
                   strains=(0.05,))
    write_fem_h5(tmp_path / "fem.h5", angle_deg=60.0, centre=(20.0, 40.0), width=5.0)
    r = compare(tmp_path / "homog.h5", tmp_path / "fem.h5", plot=False, **RAW)
    pat = r["dem"]["pattern"]
    assert pat["kind"] == "pair" and r["fem"]["pattern"]["kind"] == "single"
    incs = [b["inclination_deg"] for b in pat["bands"]]
    assert incs[0] == pytest.approx(120.0, abs=0.5) and incs[1] == pytest.approx(60.0, abs=0.5)
    assert np.hypot(*(np.asarray(pat["crossing"]) - [20.0, 40.0])) < 0.3
    # the horizontal cut crosses the dominant band half way along its longer arm, not at the
    # crossing (where it would meet both bands at once): |y − 40| ≈ a quarter of the band's
    # vertical reach inside the box
    y = r["cut"]["p0"][1]
    assert 12.0 < abs(y - 40.0) < 25.0
    # own-band cuts: the FEM has its band on the other side, so it is mirrored
    assert r["normal"]["fem_mirrored"] is True


def test_fem_is_compared_in_the_dem_current_configuration(tmp_path):
    """A band plus a large homogeneous deformation (−12 % axial, +8 % lateral): the DEM's REV
    centroids sit at the current positions x = X + u(X), the FEM stores its fields on the
    mesh points X. Moving the FEM points by its own u (default) puts both on the same
    material points: band and profiles agree to the MLS smoothing; against the mesh points
    the DEM band is rotated by the deformation."""
    from cmp_helpers import rev_centres

    E0 = ((0.08, 0.0), (0.0, -0.12))
    band = dict(angle_deg=60.0, centre=(26.0, 52.0), width=4.0, E0=E0)
    X = rev_centres()
    ref = band_fields(X, **band)
    x = X + ref["u"]
    write_homog_h5(tmp_path / "homog.h5", centres=x, field_fn=lambda c, e: ref, strains=(0.1,))
    write_fem_h5(tmp_path / "fem.h5", strains=(0.1,), field_fn=lambda p, e: band_fields(p, **band))
    cur = compare(tmp_path / "homog.h5", tmp_path / "fem.h5", plot=False, own_band_cuts=False,
                  **RAW)
    old = compare(tmp_path / "homog.h5", tmp_path / "fem.h5", plot=False, own_band_cuts=False,
                  configuration="reference", **RAW)
    assert cur["band_agreement"]["angle_difference_deg"] == pytest.approx(0.0, abs=0.3)
    assert abs(cur["band_agreement"]["centre_offset"]) < 0.15
    for q in ("phi", "eps12", "kappa1"):
        assert cur["quantities"][q]["correlation"] > 0.98, q
        assert abs(cur["quantities"][q]["lag"]) < 0.2, q
    # mesh points: the DEM's band is the FEM's rotated by the deformation gradient,
    # tan θ' = tan θ (1 − 0.12)/(1 + 0.08): 54.8° against 60°
    tilted = math.degrees(math.atan(math.tan(math.radians(60.0)) * 0.88 / 1.08))
    assert old["band_agreement"]["angle_difference_deg"] == pytest.approx(tilted - 60.0, abs=0.3)
    assert old["quantities"]["phi"]["correlation"] < cur["quantities"]["phi"]["correlation"]


def test_fem_without_band_is_sampled_on_the_dem_band_normal(tmp_path):
    write_homog_h5(tmp_path / "homog.h5", angle_deg=60.0, centre=(20.0, 40.0), width=4.0)
    write_fem_h5(tmp_path / "fem.h5", angle_deg=60.0, centre=(20.0, 40.0), width=4.0, P=0.0)
    r = compare(tmp_path / "homog.h5", tmp_path / "fem.h5", plot=False, **RAW)
    assert r["fem"]["band"] is None and r["fem"]["band_error"]
    nrm = r["normal"]
    assert nrm["fem_on_dem_cut"] and nrm["cut_fem"] == nrm["cut_dem"]
    # the same band in the other fields: the profiles along the DEM band's normal agree
    assert nrm["quantities"]["phi"]["correlation"] > 0.97


def test_rev_window_widens_the_fem_band_by_the_disc_and_the_kernel(files):
    """The FEM seen through the homogeniser's window (default): a Gaussian band of FWHM w
    averaged over a disc of radius R (variance R²/4 across the band) and sampled by the
    DEM's MLS kernel (ℓ = R/2) has FWHM √(w² + 8 ln 2 (R²/4 + ℓ²)); R = 1 mm here."""
    r = compare(files / "homog.h5", files, plot=False, own_band_cuts=False,
                configuration="reference", fem_indicator="plastic_strain",
                dem_indicator="rotation")
    R, ell = 1.0, 0.5
    expected = math.sqrt(5.0**2 + 8 * math.log(2) * (R**2 / 4 + ell**2))
    assert r["fem"]["window"] == "rev"
    assert r["fem"]["band"]["width"] == pytest.approx(expected, rel=0.02)
    assert r["fem"]["band"]["inclination_deg"] == pytest.approx(55.0, abs=0.3)


def test_a_continuum_homogenised_is_matched_by_itself(tmp_path):
    """The DEM side made from the FEM's own fields as the homogeniser sees them
    (fields.as_homogenised at the REV centres): the matched comparison finds the same band
    (width ratio 1, angle difference 0) and correlations of 1 - the window is applied to the
    continuum once, the same way the REV averaging smooths the assembly."""
    from cmp_helpers import rev_centres

    from comparison.fields import as_homogenised, read_fem

    write_fem_h5(tmp_path / "fem.h5", angle_deg=58.0, centre=(20.0, 40.0), width=4.0,
                 strains=(0.05,))
    fem = read_fem(tmp_path / "fem.h5")
    c = rev_centres()

    class Rev:   # the minimal DEM state as_homogenised reads
        points, meta = c, {"rev_radius": 1.0, "kernel_length": 0.5}
        sampler = None
    seen = as_homogenised(fem, Rev, configuration="reference")
    keep = np.isin(c, seen.points).all(axis=1)
    fl = {k: v for k, v in seen.fields.items()}
    write_homog_h5(tmp_path / "homog.h5", centres=c[keep], strains=(0.05,),
                   field_fn=lambda p, e: {**fl, "M": fl["M"], "eps_p_eq": fl["eps_p_eq"]})
    r = compare(tmp_path / "homog.h5", tmp_path / "fem.h5", plot=False,
                configuration="reference")
    ba = r["normal"]["band_agreement"]
    assert ba["width_ratio"] == pytest.approx(1.0, abs=0.02)
    assert ba["angle_difference_deg"] == pytest.approx(0.0, abs=0.2)
    for q in ("eps12", "phi", "kappa1", "skew_stress"):
        assert r["normal"]["quantities"][q]["correlation"] > 0.99, q
        assert r["normal"]["quantities"][q]["amplitude_ratio"] == pytest.approx(1.0, abs=0.03)
