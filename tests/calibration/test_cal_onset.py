"""Band onset, collapse and the compared frame on synthetic curves (calibration/onset.py)."""

import numpy as np
import pytest

from calibration.onset import (
    band_onset,
    collapse_strain,
    compared_frame,
    concentration,
)

STRAIN = np.linspace(0.005, 0.10, 20)      # end strains of 20 increments of 0.5 %
DE = STRAIN[1] - STRAIN[0]


def noisy(c, seed=0, rel=0.04):
    return c * (1 + rel * np.random.default_rng(seed).standard_normal(c.size))


@pytest.mark.parametrize("e_on", [0.02, 0.031, 0.06])
def test_step_in_concentration_is_found_in_its_increment(e_on):
    c = noisy(np.where(STRAIN < e_on, 1.2, 3.5))
    on = band_onset(STRAIN, c)
    # the first increment ending at or after the jump
    assert on.strain == pytest.approx(STRAIN[np.argmax(STRAIN >= e_on)])
    assert on.baseline == pytest.approx(1.2, rel=0.1)
    assert on.plateau == pytest.approx(3.5, rel=0.1)


def test_gradual_rise_gives_the_half_level_crossing():
    e_mid, width = 0.045, 0.008
    c = 1.2 + 2.3 / (1 + np.exp(-(STRAIN - e_mid) / width))
    on = band_onset(STRAIN, c)
    # C is monotonic: the onset is the first increment at or above the half level
    assert abs(on.strain - e_mid) <= DE
    assert c[on.index] >= on.level > c[on.index - 1]


def test_single_spike_before_onset_is_ignored():
    c = np.where(STRAIN < 0.05, 1.2, 3.5)
    c[4] = 4.0                                 # one increment of noise (a rattler, say)
    first = STRAIN[np.argmax(STRAIN >= 0.05)]
    assert band_onset(STRAIN, c, persist=2).strain == pytest.approx(first)
    assert band_onset(STRAIN, c, persist=1).strain == pytest.approx(STRAIN[4])


def test_no_localisation_no_onset():
    on = band_onset(STRAIN, noisy(np.full(STRAIN.size, 1.3)))
    assert on.strain is None and "no localisation" in on.rule


def test_increments_after_the_collapse_do_not_count():
    c = np.where(STRAIN < 0.03, 1.2, 2.0)
    c[STRAIN > 0.08] = 8.0                     # the collapse reorganises everything
    on = band_onset(STRAIN, c, end_strain=0.08)
    assert on.strain == pytest.approx(STRAIN[np.argmax(STRAIN >= 0.03)])
    assert on.plateau == pytest.approx(2.0)


def test_concentration_of_a_band():
    g = np.full(1000, 0.01)
    g[:50] = 0.2                               # 5 % of the REVs carry the deformation
    top = 0.5 * (0.2 + 0.01)                   # the top 10 %: half band, half outside
    assert concentration(g) == pytest.approx(top / g.mean())
    assert concentration(np.full(10, 3.0)) == pytest.approx(1.0)


def curves(e, q):
    return {"axial_strain": e, "axial_stress": 20 + q, "lateral_stress": np.full(e.size, 20.0)}


def test_collapse_is_a_large_drop_within_a_small_strain():
    e = np.linspace(0, 0.1, 401)
    q = 40 * (1 - np.exp(-e / 0.01))
    q[e >= 0.09] *= 0.3                        # the lattice gives way at 9 %
    assert collapse_strain(curves(e, q)) == pytest.approx(0.09, abs=e[1])


def test_softening_is_not_a_collapse():
    e = np.linspace(0, 0.1, 401)
    q = 40 * (1 - np.exp(-e / 0.01)) - 300 * np.clip(e - 0.03, 0, None)   # -55 % over 7 %
    assert q[-1] < 0.6 * q.max()
    assert collapse_strain(curves(e, q)) is None


def test_compared_frame_is_the_last_before_the_collapse():
    strains = {k: 0.005 * (k - 1) for k in range(1, 22)}
    assert compared_frame(strains, 0.0899) == 18       # 0.085 < 0.0899 < 0.09
    assert compared_frame(strains, None) == 21
    assert compared_frame(strains, 0.0199, onset=0.03) == 7   # never before the onset
