"""The band-width measures on synthetic fields of known width (no FEM run): the normal
half-maximum width at scattered points (`band.normal_band_width`), the grid measure, and the
internal-length rule for a target band width."""

import numpy as np
import pytest

from micropolar_fem.band import half_max_width, normal_band_width


def _points(W, H, n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform((0, 0), (W, H), size=(n, 2))


def _band(pts, angle_deg, x_top, H, profile):
    """A straight band at angle_deg to the horizontal through (x_top, H), going down to the
    right; profile(d) of the normal distance d."""
    c = 1 / np.tan(np.radians(angle_deg))  # dx/dy magnitude; x decreases with y
    d = (pts[:, 0] - (x_top + c * H) + c * pts[:, 1]) / np.hypot(1, c)
    return profile(d)


@pytest.mark.parametrize("angle", [40.0, 57.0, 75.0])
@pytest.mark.parametrize("fwhm", [0.8, 3.0])
def test_normal_width_of_a_gaussian_band(angle, fwhm):
    """A Gaussian of FWHM w across a straight band: width w and the inclination back, within
    the bin resolution (the binned mean of a Gaussian widens it by O(b²/w))."""
    W, H = 20.0, 40.0
    pts = _points(W, H, 200_000)
    v = _band(pts, angle, 0.0, H, lambda d: np.exp(-4 * np.log(2) * (d / fwhm) ** 2))
    b = fwhm / 8
    m = normal_band_width(pts, v, (0.4 * H, 0.8 * H) if angle > 45 else (0.6 * H, 0.9 * H), b)
    assert m["width"] == pytest.approx(fwhm, abs=b / 2 + 0.01 * fwhm)
    assert m["inclination_deg"] == pytest.approx(angle, abs=1.0)


def test_normal_width_of_a_one_element_top_hat_on_a_background():
    """A top-hat band 1 mm wide (a Cauchy-limit band one element thick) on a uniform
    background below half its height: the width is the top hat's, to the bin size, not
    widened to the cells it crosses; a second, weaker parallel band is ignored."""
    W, H = 20.0, 40.0
    pts = _points(W, H, 200_000, seed=1)
    v = _band(pts, 60.0, 2.0, H, lambda d: 0.2 + 1.0 * (np.abs(d) <= 0.5)
              + 0.5 * (np.abs(d - 6) <= 1.5))
    m = normal_band_width(pts, v, (0.4 * H, 0.8 * H), 0.1)
    assert m["width"] == pytest.approx(1.0, abs=0.1)
    assert len(m["segment_widths"]) == 4


def test_half_max_width_interpolates_between_samples():
    """Linear profile crossings: a triangle of base 2a has FWHM a exactly."""
    x = np.arange(-5, 5.0001, 0.25)
    d = np.clip(1 - np.abs(x) / 2.0, 0, None)
    assert half_max_width(d, 0.25) == pytest.approx(2.0, abs=1e-12)


def test_internal_length_rule_inverts_the_measured_width_law():
    """internal_length_for_band_width is the inverse of band_width_for_internal_length, goes
    through the measured points, grows with the width, and refuses widths outside the
    measured single-band range (the band of a larger l is no single band there)."""
    from micropolar_fem import band

    for l, w in band.BAND_WIDTH_TABLE:  # the power law fits the measured points to 3 %
        assert band.band_width_for_internal_length(l) == pytest.approx(w, rel=0.03)
        w_law = band.band_width_for_internal_length(l)
        assert band.internal_length_for_band_width(w_law) == pytest.approx(l, rel=1e-12)
    ls = [band.internal_length_for_band_width(w) for w in (3.5, 5.0, 6.0, 7.0, 8.0)]
    assert all(b > a for a, b in zip(ls, ls[1:], strict=False))
    for w in (2.0, 12.0):
        with pytest.raises(ValueError, match="outside the measured range"):
            band.internal_length_for_band_width(w)
    # the mesh rule resolves the band by the measured number of elements
    assert band.element_size_for_band(7.0) * band.ELEMENTS_ACROSS_BAND == pytest.approx(7.0)
