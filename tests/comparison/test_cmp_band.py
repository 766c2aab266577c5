"""The band detector recovers known straight bands (angle, width, position).

Synthetic indicator: g(d) = exp(−d²/2σ²) across a straight line (FWHM w = 2.355σ), sampled
on a grid of spacing h = 0.5 mm over a 40 × 80 mm specimen (the quick FEM sampling grid).

Tolerances, noise-free, from the method's resolution:
- centre: the three-point parabola locates a Gaussian peak sampled at h to better than
  0.05 h per scan line when σ ≥ 1.2 h (its error is the cubic term of the Gaussian's Taylor
  series over ±h); the line fit averages it, so |Δc| ≤ 0.05 h;
- angle: two ends of a scan extent L off by ±0.05 h tilt the line by at most 2·0.05h/L rad;
- width: the binned profile (bins h/4) underestimates the peak by ≤ (h/8)²/(2σ²) relative,
  which moves each half-level crossing by ≤ 0.01 h; with the linear crossing interpolation
  (error 0.04 h²/σ per side) |Δw| ≤ 0.05 h.
With noise (5 % of the amplitude, i.i.d.): the truth lies within 4 bootstrap standard
deviations plus the noise-free tolerance.
"""

import math

import numpy as np
import pytest

from common.band import NoBandError, detect_band, fwhm

H_GRID = 0.5
XS = np.arange(0.0, 40.0 + 1e-9, H_GRID)
YS = np.arange(0.0, 80.0 + 1e-9, H_GRID)


def gaussian_band(angle_deg, width, centre=(20.3, 40.1), amp=1.0, noise=0.0, seed=0):
    X, Y = np.meshgrid(XS, YS)
    th = math.radians(angle_deg)
    n = np.array([math.sin(th), -math.cos(th)])
    d = (X - centre[0]) * n[0] + (Y - centre[1]) * n[1]
    sig = width / 2.3548200450309493
    f = amp * np.exp(-0.5 * d**2 / sig**2)
    if noise:
        f = f + noise * amp * np.random.default_rng(seed).standard_normal(f.shape)
    return f, n


def _errors(b, angle, width, centre, n):
    d_inc = ((b.inclination_deg - angle + 90.0) % 180.0) - 90.0
    d_c = float((np.asarray(b.centre) - np.asarray(centre)) @ n)
    return d_inc, b.width - width, d_c


@pytest.mark.parametrize("angle", [30.0, 45.0, 60.0, 75.0, 120.0, 150.0])
@pytest.mark.parametrize("width", [3.0, 6.0])
def test_noise_free_band_recovered_within_resolution(angle, width):
    centre = (20.3, 40.1)
    f, n = gaussian_band(angle, width, centre)
    b = detect_band(XS, YS, f, n_boot=20)
    d_inc, d_w, d_c = _errors(b, angle, width, centre, n)
    # the scan coordinate is y for steep bands, x for shallow ones
    L = b.extent[1] - b.extent[0]
    tol_angle = math.degrees(2 * 0.05 * H_GRID / L)
    assert abs(d_inc) <= tol_angle, (d_inc, tol_angle)
    assert abs(d_w) <= 0.05 * H_GRID
    assert abs(d_c) <= 0.05 * H_GRID
    assert b.angle_deg == pytest.approx(min(angle, 180 - angle), abs=tol_angle)


@pytest.mark.parametrize("angle,width", [(60.0, 4.0), (45.0, 6.0), (120.0, 3.0)])
def test_noisy_band_within_bootstrap_uncertainty(angle, width):
    centre = (19.7, 38.0)
    f, n = gaussian_band(angle, width, centre, noise=0.05, seed=int(angle))
    b = detect_band(XS, YS, f, n_boot=200, seed=1)
    d_inc, d_w, d_c = _errors(b, angle, width, centre, n)
    L = b.extent[1] - b.extent[0]
    assert abs(d_inc) <= 4 * b.sigma_inclination_deg + math.degrees(0.1 * H_GRID / L)
    assert abs(d_w) <= 4 * b.sigma_width + 0.05 * H_GRID
    assert abs(d_c) <= 4 * b.sigma_centre + 0.05 * H_GRID
    # the uncertainties are informative: small against the quantities themselves
    assert 0 < b.sigma_inclination_deg < 1.0
    assert 0 < b.sigma_width < 0.1 * width


def test_uncertainty_grows_with_noise():
    f1, _ = gaussian_band(60.0, 4.0, noise=0.02, seed=3)
    f2, _ = gaussian_band(60.0, 4.0, noise=0.10, seed=3)
    b1 = detect_band(XS, YS, f1, n_boot=100)
    b2 = detect_band(XS, YS, f2, n_boot=100)
    assert b2.sigma_inclination_deg > 2 * b1.sigma_inclination_deg
    assert b2.sigma_width > 2 * b1.sigma_width


def test_weaker_secondary_band_does_not_capture_the_primary():
    f1, n = gaussian_band(60.0, 4.0, centre=(20.0, 40.0))
    f2, _ = gaussian_band(120.0, 4.0, centre=(30.0, 20.0), amp=0.6)
    b = detect_band(XS, YS, np.maximum(f1, f2), n_boot=20)
    assert b.inclination_deg == pytest.approx(60.0, abs=0.5)
    assert abs((np.asarray(b.centre) - [20.0, 40.0]) @ n) < 0.25 * H_GRID


def test_background_level_and_scale_do_not_matter():
    f, _ = gaussian_band(60.0, 4.0)
    b0 = detect_band(XS, YS, f, n_boot=10)
    b1 = detect_band(XS, YS, 3.0 + 250.0 * f, n_boot=10)
    assert b1.inclination_deg == pytest.approx(b0.inclination_deg, abs=1e-9)
    assert b1.width == pytest.approx(b0.width, rel=1e-9)
    assert b1.amplitude == pytest.approx(250.0 * b0.amplitude, rel=1e-9)


def test_flat_indicator_has_no_band():
    with pytest.raises(NoBandError):
        detect_band(XS, YS, np.full((YS.size, XS.size), 0.3))


def test_fwhm_of_sampled_gaussian():
    sig = 1.3
    s = np.arange(-10, 10 + 1e-9, 0.1)
    f = np.exp(-0.5 * s**2 / sig**2)
    # linear interpolation of the crossings: error <= h²/8 |f''/f'| per side (0.328/σ)
    assert fwhm(s, f, 0.0) == pytest.approx(2.3548200450309493 * sig, abs=2 * 0.1**2 / 8 * 0.33 / sig)
    assert math.isnan(fwhm(s[:80], f[:80], 0.0))  # the right crossing is missing


def test_conjugate_crossing_bands_pick_the_stronger():
    """An X of two bands through one point (the DEM's conjugate bands): the detector follows
    one of them (the stronger) instead of averaging the two into a vertical line."""
    f1, n = gaussian_band(60.0, 3.0, centre=(20.0, 40.0))
    f2, _ = gaussian_band(120.0, 3.0, centre=(20.0, 40.0), amp=0.9)
    b = detect_band(XS, YS, np.maximum(f1, f2), n_boot=20)
    assert b.inclination_deg == pytest.approx(60.0, abs=0.5)
    assert b.width == pytest.approx(3.0, rel=0.1)


# ---------------------------------------------------------------- conjugate (X) pairs
# Tolerances: each band of a pair is fitted on its own scan lines with the other band's
# grid points (nearer it, in FWHM units) masked and the crossing lines skipped, so the
# single-band resolution bounds above hold for each band (centre 0.05 h, angle 2·0.05h/L,
# width 0.05 h). Exception, stated where used: bands so wide (FWHM 20 % of W) that the
# scan lines kept nearest the crossing still carry the other band's tail at their centre
# (summed field: it lifts the mean profile's peak by ~2 % of the amplitude, which narrows
# the FWHM by ~2 %, dw/dlevel = −3.4σ at half level; a max-combined field also has its
# far field cut short by the other band, background from the profile's outer 20 %);
# tolerance 0.03 w.

def _x_field(b1, b2, combine, noise=0.0, seed=0):
    f1, n1 = gaussian_band(*b1[:2], centre=b1[2], amp=b1[3])
    f2, n2 = gaussian_band(*b2[:2], centre=b2[2], amp=b2[3])
    f = np.maximum(f1, f2) if combine == "max" else f1 + f2
    if noise:
        f = f + noise * np.random.default_rng(seed).standard_normal(f.shape)
    return f, (n1, n2)


def _match(pattern, truths):
    """Each true band -> the detected band nearest in inclination."""
    return [min(pattern.bands,
                key=lambda b, a=t[0]: abs(((b.inclination_deg - a + 90.0) % 180.0) - 90.0))
            for t in truths]


@pytest.mark.parametrize("combine", ["max", "sum"])
@pytest.mark.parametrize("b1,b2", [
    ((60.0, 4.0, (20.0, 40.0), 1.0), (120.0, 4.0, (20.0, 40.0), 0.9)),   # symmetric X
    ((58.0, 3.0, (18.0, 36.0), 1.0), (124.0, 5.0, (23.0, 46.0), 0.5)),   # off-centre X
])
def test_conjugate_pair_recovered_within_resolution(combine, b1, b2):
    from common.band import detect_bands

    f, normals = _x_field(b1, b2, combine)
    p = detect_bands(XS, YS, f, n_boot=20)
    assert p.kind == "pair"
    for (angle, width, centre, _), n, b in zip((b1, b2), normals, _match(p, (b1, b2)), strict=True):
        d_inc, d_w, d_c = _errors(b, angle, width, centre, n)
        L = b.extent[1] - b.extent[0]
        assert abs(d_inc) <= math.degrees(2 * 0.05 * H_GRID / L), (angle, d_inc)
        assert abs(d_w) <= 0.05 * H_GRID, (angle, d_w)
        assert abs(d_c) <= 0.05 * H_GRID, (angle, d_c)
    # the dominant band carries more indicator across it (amplitude x FWHM)
    s = [a * w for _, w, _, a in (b1, b2)]
    assert p.dominant is _match(p, (b1, b2))[int(np.argmax(s))]
    # the centre lines cross where the two true lines do
    A = np.array([[math.cos(math.radians(b1[0])), -math.cos(math.radians(b2[0]))],
                  [math.sin(math.radians(b1[0])), -math.sin(math.radians(b2[0]))]])
    t = np.linalg.solve(A, np.subtract(b2[2], b1[2]))
    truth = np.asarray(b1[2]) + t[0] * A[:, 0]
    assert np.hypot(*(np.asarray(p.crossing) - truth)) <= 0.2 * H_GRID


def test_wide_overlapping_pair():
    """The quick FEM's regime: bands 20 % of the specimen width, their arms overlapping."""
    from common.band import detect_bands

    b1, b2 = (55.0, 8.0, (20.0, 40.0), 1.0), (125.0, 8.0, (20.0, 40.0), 1.0)
    for combine in ("max", "sum"):
        f, normals = _x_field(b1, b2, combine)
        p = detect_bands(XS, YS, f, n_boot=10)
        assert p.kind == "pair"
        for (angle, width, centre, _), n, b in zip((b1, b2), normals, _match(p, (b1, b2)), strict=True):
            d_inc, d_w, d_c = _errors(b, angle, width, centre, n)
            assert abs(d_inc) <= math.degrees(2 * 0.05 * H_GRID / (b.extent[1] - b.extent[0]))
            assert abs(d_c) <= 0.05 * H_GRID
            assert abs(d_w) <= 0.03 * width, (combine, angle, d_w)


@pytest.mark.parametrize("seed", [0, 1])
def test_noisy_pair_within_bootstrap_uncertainty(seed):
    from common.band import detect_bands

    b1, b2 = (60.0, 4.0, (20.0, 40.0), 1.0), (120.0, 4.0, (20.0, 40.0), 0.8)
    f, normals = _x_field(b1, b2, "sum", noise=0.05, seed=seed)
    p = detect_bands(XS, YS, f, n_boot=200, seed=1)
    assert p.kind == "pair"
    for (angle, width, centre, _), n, b in zip((b1, b2), normals, _match(p, (b1, b2)), strict=True):
        d_inc, d_w, d_c = _errors(b, angle, width, centre, n)
        L = b.extent[1] - b.extent[0]
        assert abs(d_inc) <= 4 * b.sigma_inclination_deg + math.degrees(0.1 * H_GRID / L)
        assert abs(d_w) <= 4 * b.sigma_width + 0.05 * H_GRID
        assert abs(d_c) <= 4 * b.sigma_centre + 0.05 * H_GRID
        assert 0 < b.sigma_inclination_deg < 1.0 and 0 < b.sigma_width < 0.1 * width


@pytest.mark.parametrize("angle,width", [(30.0, 3.0), (60.0, 6.0), (75.0, 3.0), (150.0, 6.0)])
def test_single_noisy_band_is_not_called_a_pair(angle, width):
    """5 % noise: the residual after removing the band has no line rising 0.3 of the band's
    amplitude above its background (noise maxima over a scan window stay below ~0.15)."""
    from common.band import detect_bands

    f, n = gaussian_band(angle, width, noise=0.05, seed=7)
    p = detect_bands(XS, YS, f, n_boot=20)
    assert p.kind == "single" and len(p.bands) == 1 and p.note
    d_inc, d_w, d_c = _errors(p.dominant, angle, width, (20.3, 40.1), n)
    assert abs(d_inc) <= 4 * p.dominant.sigma_inclination_deg + 0.05


def test_second_band_below_threshold_is_reported_single():
    from common.band import detect_bands

    f, _ = _x_field((60.0, 4.0, (20.0, 40.0), 1.0), (120.0, 4.0, (20.0, 40.0), 0.15), "max")
    p = detect_bands(XS, YS, f, n_boot=0)
    assert p.kind == "single" and p.dominant.inclination_deg == pytest.approx(60.0, abs=0.05)
    f, _ = _x_field((60.0, 4.0, (20.0, 40.0), 1.0), (120.0, 4.0, (20.0, 40.0), 0.5), "max")
    assert detect_bands(XS, YS, f, n_boot=0).kind == "pair"


def test_diffuse_zone_is_not_a_band():
    """A plastic zone wider than half the specimen, or a blob, has no centre line to report."""
    wide, _ = gaussian_band(60.0, 25.0)
    with pytest.raises(NoBandError, match="diffuse"):
        detect_band(XS, YS, wide, n_boot=0)
    X, Y = np.meshgrid(XS, YS)
    blob = np.exp(-((X - 20.0) ** 2 + (Y - 40.0) ** 2) / (2 * 3.0**2))
    with pytest.raises(NoBandError):
        detect_band(XS, YS, blob, n_boot=0)


def test_band_from_a_hot_trigger_corner():
    """The FEM's band starts in the weakened trigger corner, where its plastic strain is
    several times its value further along (here 4x, decaying over λ = 8 mm): the band is found
    along its whole length (levels set by the typical scan-line peak, not by the hottest
    points; with the hottest points it was lost). The amplitude gradient along the band moves
    each scan line's peak towards the hot end by ≈ σ² |d ln a/ds| (≤ σ² 0.75/λ = 1.7 mm at the
    corner), which tilts the fitted line by ~2°: a bias of the method, bounded here."""
    angle, width, corner = 140.0, 10.0, np.array([0.0, 75.0])
    f, n = gaussian_band(angle, width, centre=tuple(corner))
    X, Y = np.meshgrid(XS, YS)
    t = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
    along = -((X - corner[0]) * t[0] + (Y - corner[1]) * t[1])     # distance from the corner
    f = f * (1.0 + 3.0 * np.exp(-np.clip(along, 0, None) / 8.0))
    b = detect_band(XS, YS, f, n_boot=50)
    d_inc, d_w, d_c = _errors(b, angle, width, corner, n)
    assert abs(d_inc) <= 3.0
    assert abs(d_c) <= 1.0
    assert abs(d_w) <= 0.1 * width
    # the same band without the gradient: back to the resolution bounds
    b0 = detect_band(XS, YS, gaussian_band(angle, width, centre=tuple(corner))[0], n_boot=0)
    assert abs(_errors(b0, angle, width, corner, n)[0]) <= 0.05


def test_detection_does_not_depend_on_where_the_grid_lies():
    """The same field on a grid translated by fractions of a spacing (what aligning the DEM
    on each FEM run does) gives the same bands: the Hough strips are not cut through grid
    rows, where round-off of 1e-13 would move whole rows between strips."""
    from common.band import detect_bands

    f, _ = _x_field((55.0, 3.0, (18.0, 40.0), 1.0), (125.0, 2.5, (22.0, 42.0), 0.97), "max",
                    noise=0.05, seed=3)
    ref = detect_bands(XS, YS, f, n_boot=0)
    for dx, dy in ((0.21156595, -0.34145198), (0.35833678, -0.22985857), (-0.1, 0.3)):
        p = detect_bands(XS + dx, YS + dy, f, n_boot=0)
        assert p.kind == ref.kind
        for a, b in zip(p.bands, ref.bands, strict=True):
            assert a.angle_deg == pytest.approx(b.angle_deg, abs=1e-6)
            assert a.width == pytest.approx(b.width, rel=1e-6)
