"""Biaxial test (docs/design.md §6): a peak, softening, one inclined band of localised plastic
strain and micro-rotation started by the weak zone; the Cauchy limit l -> 0 followed past
the peak (Perzyna regularisation); band width against mesh size (slow)."""

import numpy as np
import pytest

from common.config import ConfigError
from micropolar_fem.band import band_from_h5
from micropolar_fem.config import build_config
from micropolar_fem.run import run


def _run(tmp_path, h, l=1.0, name="b", **material):
    cfg = build_config({"geometry": {"h": h}, "material": {"l": l, **material},
                        "loading": {"axial_strain": 0.06, "n_steps": 20},
                        "output": {"every": 2, "grid_spacing": 0.5, "fields": False}})
    res = run(cfg, tmp_path / name, verbose=False)
    return cfg, res, tmp_path / name / "fem.h5"


def _post_peak(cfg, res):
    sig = np.array(res.curve["axial_stress"])
    k = int(np.argmax(sig))
    assert res.completed, res.diagnosis
    assert 0 < k < len(sig) - 2  # a peak inside the path
    assert sig[k] > 3 * cfg["material"]["p0"]  # friction: q/p far above the confinement
    assert sig[-1] < 0.85 * sig[k]  # well into the softening branch
    return sig


@pytest.mark.parametrize("user, field", [
    ({"bc": {"top_platen": "sliding"}}, "bc.top_platen"),
    ({"material": {"eta": -0.01}}, "material.eta"),
])
def test_invalid_platen_or_viscosity_rejected(user, field):
    with pytest.raises(ConfigError) as err:
        build_config(user)
    assert err.value.field == field


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """The l = 1 mm specimen on the coarse mesh h = 3 mm (shared by the default tests)."""
    return _run(tmp_path_factory.mktemp("coarse"), h=3.0)


def test_biaxial_softens_and_localises_in_one_band(coarse):
    cfg, res, h5 = coarse
    sig = _post_peak(cfg, res)
    b = band_from_h5(h5)
    assert b["localisation"] > 0.4  # uniform field: 0.2
    assert b["rotation_localisation"] > 0.4
    # one inclined band: one band per cut, and the grains turn one way (the crossed band
    # pair of two rough platens has four micro-rotation lobes of alternating sign: 0.12)
    assert b["bands_per_cut"] == 1
    assert b["rotation_coherence"] > 0.8
    assert 30 < b["inclination_deg"] < 80
    assert res.newton_total_iterations / (len(sig) - 1) < 10


def test_cauchy_limit_passes_the_peak_with_a_mesh_sized_band(tmp_path, coarse):
    """l -> 0 on the same coarse mesh: Newton gets past the peak (viscous regularisation),
    and the band is set by the mesh, far narrower than the Cosserat band of l = 1 mm
    (~ 20 mm since the peak) and at most a few elements wide."""
    cfg, res, h5 = _run(tmp_path, h=3.0, l=0.05, name="z")
    _post_peak(cfg, res)
    w0 = band_from_h5(h5)["width"]
    w1 = band_from_h5(coarse[2])["width"]
    assert w0 < 0.5 * w1, (w0, w1)
    assert w0 < 4 * 3.0  # a few elements along the cut


@pytest.mark.slow
def test_band_width_mesh_objective_with_l_and_mesh_dependent_without(tmp_path):
    """l = 1 mm: the band width (since the peak and over the last 1 % of strain) agrees
    within 10 % on h = 2, 1.5, 1 mm (measured 1.4 and 1.7 %), the peak within 1 % (0.4 %).
    l = 0.05 mm (Cauchy limit): the band is a few elements wide (up to 5 h) and its width varies with
    the mesh well outside those 10 % (widths 5.1, 2.7, 4.7 mm: set by the element rows the
    band crosses, neither monotone in h nor stable against the load-step sequence), and
    the peak moves with the mesh far more than with l = 1 mm (3.7 % against 0.4 %)."""
    sizes = (2.0, 1.5, 1.0)
    rows = {}
    for l in (1.0, 0.05):
        for h in sizes:
            cfg, res, h5 = _run(tmp_path, h, l, f"l{l}h{h}")
            _post_peak(cfg, res)
            b = band_from_h5(h5)
            rows[l, h] = (b["width"], b["active_width"], max(res.curve["axial_stress"]))

    def spread(v):
        return (max(v) - min(v)) / np.mean(v)

    for k, tol in ((0, 0.10), (1, 0.10), (2, 0.01)):
        assert spread([rows[1.0, h][k] for h in sizes]) < tol, (k, rows)
    for k in (0, 1):
        w = [rows[0.05, h][k] for h in sizes]
        assert spread(w) > 0.2, (k, w)  # well outside the 10 % of mesh objectivity
        # a few elements: one or two element rows, seen along the cut through the staircase
        # of cell averages in fem.h5 and the width measure's smoothing (up to ~5 h measured)
        assert all(wi < 6 * h for wi, h in zip(w, sizes, strict=True)), w
        assert all(wi < 0.5 * rows[1.0, h][k] for wi, h in zip(w, sizes, strict=True))
    peaks0, peaks1 = ([rows[l, h][2] for h in sizes] for l in (0.05, 1.0))
    assert spread(peaks0) > 2 * spread(peaks1), (peaks0, peaks1)


@pytest.mark.slow
def test_rough_top_platen_gives_the_crossed_band_pair(tmp_path):
    """With both platens rough the specimen is held at both ends and forms the X-shaped
    pair: micro-rotation of both signs (coherence 0.12 measured; one band: 0.99)."""
    cfg = build_config({"geometry": {"h": 3.0}, "bc": {"top_platen": "rough"},
                        "loading": {"axial_strain": 0.06, "n_steps": 20},
                        "output": {"every": 2, "grid_spacing": 0.5, "fields": False}})
    res = run(cfg, tmp_path / "rough", verbose=False)
    _post_peak(cfg, res)
    assert band_from_h5(tmp_path / "rough" / "fem.h5")["rotation_coherence"] < 0.4


def _dem_quick_band(tmp_path, l, h):
    """The paper workflow's DEM-sized specimen (band.dem_quick_config), band measured at the
    quadrature points."""
    from micropolar_fem.band import PlasticStrainRecorder, dem_quick_config

    cfg = dem_quick_config(l, h)
    rec = PlasticStrainRecorder()
    res = run(cfg, tmp_path / f"l{l}h{h}", verbose=False, on_step=rec)
    assert res.completed, res.diagnosis
    k = int(np.argmax(rec.stress))
    assert 0 < k < len(rec.stress) - 2 and rec.stress[-1] < 0.85 * rec.stress[k]  # softened
    g = cfg["geometry"]
    return rec.band(g["width"], g["height"], 4.0, h / 4), band_from_h5(
        tmp_path / f"l{l}h{h}" / "fem.h5")


@pytest.mark.slow
def test_dem_sized_band_follows_the_width_law_and_cauchy_limit_shrinks_with_h(tmp_path):
    """l = 0.125 mm, h = 0.7 mm (the quick setting for a DEM band of ~5 mm): one band from the
    weak corner whose width normal to it is the rule's (band_width_for_internal_length,
    fitted on h = 0.5: measured 5.32 against 5.28 mm). l = 0 (Cauchy): the band is a few
    elements wide and narrows with the mesh (h = 1 -> 0.5 mm: 2.44 -> 1.57 mm), far outside
    the 10 % of mesh objectivity (not monotone: 0.77 mm on h = 0.7)."""
    from micropolar_fem.band import band_width_for_internal_length

    b, g = _dem_quick_band(tmp_path, 0.125, 0.7)
    assert g["bands_per_cut"] == 1 and g["rotation_coherence"] > 0.9
    assert b["since_peak"]["width"] == pytest.approx(band_width_for_internal_length(0.125),
                                                     rel=0.05)
    assert 40 < b["since_peak"]["inclination_deg"] < 60
    w = [_dem_quick_band(tmp_path, 0.0, h)[0]["since_peak"]["width"] for h in (1.0, 0.5)]
    assert w[1] < 0.8 * w[0], w
    # set by the mesh: a few elements (measured 2.4 and 3.1 h; 1.1 h on h = 0.7 mm)
    assert all(wi < 4 * h for wi, h in zip(w, (1.0, 0.5), strict=True)), w
