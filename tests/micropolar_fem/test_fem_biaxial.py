"""Biaxial test (DESIGN.md §6): a peak, softening, localised plastic strain and
micro-rotation started by the weak zone; band width against mesh size (slow)."""

import numpy as np
import pytest

from micropolar_fem.band import band_from_h5
from micropolar_fem.config import build_config
from micropolar_fem.run import run


def _run(tmp_path, h, l=1.0, name="b"):
    cfg = build_config({"geometry": {"h": h}, "material": {"l": l},
                        "loading": {"axial_strain": 0.06, "n_steps": 20},
                        "output": {"every": 2, "grid_spacing": 0.5, "fields": False}})
    res = run(cfg, tmp_path / name, verbose=False)
    return cfg, res, tmp_path / name / "fem.h5"


def test_biaxial_softens_and_localises(tmp_path):
    cfg, res, h5 = _run(tmp_path, h=3.0)
    assert res.completed, res.diagnosis
    sig = np.array(res.curve["axial_stress"])
    k = int(np.argmax(sig))
    assert 0 < k < len(sig) - 2  # a peak inside the path
    assert sig[k] > 3 * cfg["material"]["p0"]  # friction: q/p far above the confinement
    assert sig[-1] < 0.95 * sig[k]  # softening branch reached
    b = band_from_h5(h5)
    assert b["localisation"] > 0.4  # uniform field: 0.2
    assert b["rotation_localisation"] > 0.4
    assert res.newton_total_iterations / (len(sig) - 1) < 10


@pytest.mark.slow
def test_band_width_mesh_objective_with_l_and_mesh_dependent_without(tmp_path):
    """l = 1 mm: the half-maximum band width agrees within 10 % on h = 2, 1.5, 1 mm
    (measured 21.3, 22.1, 21.7 mm) and so does the peak (81.38, 81.41, 81.36 N/mm²).
    l = 0.05 mm (Cauchy limit): Newton stops at the peak with a diagnosis (consistent with
    the loss of ellipticity), earlier and lower on the finer mesh (74.39 N/mm² at 2.66 % on
    h = 2, 73.26 at 2.59 % on h = 1.5): the mesh dependence the Cosserat length removes."""
    w_l, peak_l = [], []
    for h in (2.0, 1.5, 1.0):
        _, res, h5 = _run(tmp_path, h, 1.0, f"l{h}")
        assert res.completed
        w_l.append(band_from_h5(h5)["width"])
        peak_l.append(max(res.curve["axial_stress"]))
    assert (max(w_l) - min(w_l)) / np.mean(w_l) < 0.10, w_l
    assert (max(peak_l) - min(peak_l)) / np.mean(peak_l) < 2e-3, peak_l
    stop = []
    for h in (2.0, 1.5):
        _, res0, _ = _run(tmp_path, h, 0.05, f"z{h}")
        sig = res0.curve["axial_stress"]
        assert not res0.completed and res0.diagnosis["step"] > 0
        assert res0.curve["axial_strain"][-1] < 0.03 and sig[-1] == max(sig)  # at the peak
        stop.append(sig[-1])
    assert stop[1] < 0.995 * stop[0], stop
