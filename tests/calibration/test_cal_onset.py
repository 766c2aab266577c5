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


def test_start_up_transient_is_not_a_collapse():
    """The platen servo's first steps: the deviator rises to 1.5, dips to 0.1 within 0.1 %
    of strain, then the test loads to 25 N/mm² and collapses at 9 %."""
    e = np.linspace(0, 0.1, 801)
    q = (25 * (1 - np.exp(-np.clip(e - 0.0015, 0, None) / 0.02))
         + 1.4 * np.exp(-(((e - 0.0003) / 0.0004) ** 2)) + 0.1)
    q[e >= 0.09] *= 0.3
    assert q[(e > 0.0005) & (e < 0.0015)].min() < 0.5 * q[e < 0.0005].max()  # a 30 % dip
    assert collapse_strain(curves(e, q), min_level=0.0) < 0.002      # without the guard
    assert collapse_strain(curves(e, q)) == pytest.approx(0.09, abs=e[1])


def test_compared_frame_is_the_last_before_the_collapse():
    strains = {k: 0.005 * (k - 1) for k in range(1, 22)}
    assert compared_frame(strains, 0.0899) == 18       # 0.085 < 0.0899 < 0.09
    assert compared_frame(strains, None) == 21
    assert compared_frame(strains, 0.0199, onset=0.03) == 7   # never before the onset


def test_windows_ending_after_the_collapse_do_not_count():
    mid = STRAIN - DE                          # windows of 2 increments, placed at mid strain
    c = np.where(mid < 0.03, 1.2, 2.0)
    c[STRAIN > 0.08] = 8.0                     # these windows end after the collapse
    on = band_onset(mid, c, end_strain=0.08, ends=STRAIN)
    assert on.plateau == pytest.approx(2.0)
    assert on.strain == pytest.approx(mid[np.argmax(mid >= 0.03)])


def _lattice_dem_h5(path, n_frames=24, de=0.0025, onset_frame=10, noise=0.003, seed=0):
    """A hexagonal lattice compressed affinely by de per frame; from `onset_frame` a
    horizontal band two diameters wide takes a shear of 10 de per frame; every frame the
    grains also scatter by `noise` diameters about their mean path (non-affine fluctuations
    that do not accumulate, as the grain-scale jitter of a polydisperse packing)."""
    import h5py

    from common.h5meta import standard_attrs

    rng = np.random.default_rng(seed)
    nx, ny, d = 16, 30, 1.0
    i, j = np.meshgrid(np.arange(nx), np.arange(ny))
    x = np.column_stack([((i + 0.5 * (j % 2)) * d).ravel() + 0.5,
                         (j * d * np.sqrt(3) / 2).ravel() + 0.5])
    N, H = len(x), x[:, 1].max()
    r = np.full(N, 0.5 * d)
    in_band = np.abs(x[:, 1] - H / 2) < d
    from scipy.spatial import cKDTree
    pair = np.array(sorted(cKDTree(x).query_pairs(1.05 * d)), dtype=np.int64)
    C = len(pair)
    with h5py.File(path, "w") as f:
        for k, v in standard_attrs("dem-1.0", {"loading": {"pressure": 20.0}}).items():
            f.attrs[k] = v
        f.attrs.update({"dim": 2, "thickness": d, "seed": seed, "status": "complete"})
        P = f.create_group("particles")
        P["radius"], P["mass"], P["inertia"] = r, r**2, 0.4 * r**4
        P["group"] = np.zeros(N, np.uint8)
        P["x0"] = x
        for k in range(n_frames + 1):
            e = max(k - 1, 0) * de               # frame 0 consolidation, 1 the start
            gamma = 10 * de * max(k - onset_frame, 0)
            xk = x * np.array([1 + 0.5 * e, 1 - e])
            xk[:, 0] += gamma * np.clip((x[:, 1] - H / 2) / d, -1, 1) * d
            xk += noise * d * rng.standard_normal(xk.shape) * (k > 0)
            g = f.create_group(f"frames/{k:06d}")
            g.attrs.update({"t": float(k), "step": k, "axial_strain": e,
                            "stage": "consolidation" if k == 0 else "shearing"})
            g["x"], g["u"], g["phi"] = xk, xk - x, np.zeros((N, 1))
            g["v"], g["omega"] = np.zeros_like(x), np.zeros((N, 1))
            g["pair"], g["force"] = pair, np.zeros((C, 2))
            g["point"] = 0.5 * (xk[pair[:, 0]] + xk[pair[:, 1]])
            g["state"], g["kind"] = np.ones(C, np.uint8), np.zeros(C, np.uint8)
            g["dissipation"] = np.zeros(C)
        h = f.create_group("history")
        e = np.arange(n_frames) * de
        h["t"] = np.arange(n_frames, dtype=float) + 1
        h["axial_strain"], h["volumetric_strain"] = e, 0.5 * e
        h["axial_stress"], h["lateral_stress"] = 20 + 500 * e, np.full(n_frames, 20.0)
        h["stage"] = np.ones(n_frames)
    return path, in_band


def test_a_strain_window_finds_the_band_the_frame_jitter_hides(tmp_path):
    """Frame-to-frame jitter dominates single frame intervals (C high and flat); over a
    0.5 % window the band's accumulated shear stands out and its onset is found within one
    window of where it starts."""
    from calibration.onset import strain_concentration

    path, _ = _lattice_dem_h5(tmp_path / "dem.h5")
    one = strain_concentration(path, window=0.0)
    win = strain_concentration(path, window=0.005)
    on_one = band_onset(one["strain"], one["concentration"], ends=one["strain_end"])
    on_win = band_onset(win["strain"], win["concentration"], ends=win["strain_end"])
    assert on_one.strain is None                  # the jitter hides it
    e_on = 0.0225 + 0.00125                       # the band starts after frame 10 (2.25 %)
    assert on_win.strain is not None
    assert abs(on_win.strain - e_on) <= 0.005
    assert on_win.baseline < on_one.baseline      # the window averages the jitter down


def test_the_fem_mesh_resolves_the_dem_band_and_is_the_same_for_every_l(tmp_path):
    """h = w_DEM / elements_per_band within [min_h, max_h], whatever l: the loop's width law
    then measures l and not the mesh; fields are written at the compared strain only."""
    from calibration.api import fem_config, validate

    path, _ = _lattice_dem_h5(tmp_path / "dem.h5")
    located = {"compared_strain": 0.04}
    c = validate({"mesh": {"elements_per_band": 10, "min_h": 0.2, "max_h": 1.0},
                  "fem": {"n_steps": 12}})
    hs = {ell: fem_config(path, located, {}, ell, c, band_width=3.0)["geometry"]["h"]
          for ell in (0.02, 0.2, 2.0)}
    assert list(hs.values()) == pytest.approx([0.3] * 3)
    assert fem_config(path, located, {}, 0.1, c, band_width=30.0)["geometry"]["h"] == 1.0
    assert fem_config(path, located, {}, 0.1, c, band_width=1.0)["geometry"]["h"] == 0.2
    assert fem_config(path, located, {}, 0.1, c)["geometry"]["h"] == 0.2   # no band: min_h
    cfg = fem_config(path, located, {}, 0.1, c, band_width=3.0)
    assert cfg["output"]["every"] == cfg["loading"]["n_steps"] == 12
