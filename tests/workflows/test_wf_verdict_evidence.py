"""The measured reasons the verdict gives for unmet targets (workflows.verdict)."""

import math

from workflows.verdict import target_evidence, targets


def _runs(angle_dem_mono, angle_fem_mono, angle_dem_poly, angle_fem_poly, phi, psi):
    prof = {q: {"r": 0.95, "amplitude_ratio": 1.0} for q in
            ("eps11", "eps22", "eps12", "phi", "kappa1", "kappa2")}
    prof["eps12"]["amplitude_ratio"] = 3.0
    cal = {"phi_deg": phi, "psi_deg": psi, "stop": "bound", "internal_length": 0.02,
           "iterations": [{"l": 0.1}, {"l": 0.02}]}
    return {"mono": {"angle_dem_deg": angle_dem_mono, "angle_fem_deg": angle_fem_mono,
                     "width_ratio": 1.0, "profiles": prof, "calibration": {}},
            "poly": {"angle_dem_deg": angle_dem_poly, "angle_fem_deg": angle_fem_poly,
                     "width_ratio": 0.5, "profiles": prof, "calibration": cal}}


def _evidence(rows, start):
    return next(t for t in rows if t["name"].startswith(start)).get("evidence", "")


def test_poly_angle_names_the_nearest_of_the_continuum_angles():
    phi, psi = 30.0, 4.0                     # Roscoe 47, Arthur 53.5, Coulomb 60
    runs = _runs(55.0, 50.0, 59.5, 47.2, phi, psi)
    rows = target_evidence(targets(runs), runs, {})
    ev = _evidence(rows, "poly band angle")
    assert "FEM band (47.2°) lies nearest Roscoe's" in ev and "DEM's (59.5°) nearest Coulomb" in ev


def test_eps12_ratio_from_the_band_angles_and_the_loop_stop():
    runs = _runs(55.0, 50.0, 59.5, 47.2, 30.0, 4.0)
    rows = target_evidence(targets(runs), runs, {})
    k = math.cos(math.radians(110.0)) / math.cos(math.radians(100.0))
    assert f"ratio {abs(k):.2f}" in _evidence(rows, "mono amplitude ratio DEM/FEM eps12")
    assert "stopped (bound) at l = 0.02 mm after 2 FEM runs" in _evidence(
        rows, "poly band width ratio")
    assert all("evidence" not in t for t in rows if t["met"])      # only unmet targets


def test_a_correlation_reached_at_larger_revs_and_phi_sharing_the_strains_deficit(tmp_path):
    import json

    runs = _runs(55.0, 50.0, 47.0, 47.2, 30.0, 4.0)
    prof = runs["mono"]["profiles"] = {q: dict(p) for q, p in runs["mono"]["profiles"].items()}
    prof["kappa2"]["r"], prof["kappa1"]["r"] = 0.85, 0.5
    prof["phi"]["amplitude_ratio"], prof["phi"]["r"] = 0.6, 0.99
    prof["eps11"]["amplitude_ratio"], prof["eps22"]["amplitude_ratio"] = 0.5, 0.7
    rows_study = [{"rev_size": s, "correlation": {"kappa2": k2, "kappa1": 0.5}}
                  for s, k2 in ((1.0, 0.85), (2.0, 0.96), (3.0, 0.9))]
    (tmp_path / "rev_study.json").write_text(json.dumps({"rows": rows_study}))
    inputs = {"revstudy_mono2d": {"dir": str(tmp_path),
                                  "summary": {"files": {"study": "rev_study.json"}}}}
    rows = target_evidence(targets(runs), runs, inputs)
    assert "r = 0.85 at 1 d̄, 0.96 at 2 d̄, 0.90 at 3 d̄" in _evidence(
        rows, "mono band-normal r(kappa2)")
    # kappa1 is no target; and no REV reaches the target: no such evidence is claimed
    rows_study[1]["correlation"]["kappa2"] = rows_study[2]["correlation"]["kappa2"] = 0.88
    (tmp_path / "rev_study.json").write_text(json.dumps({"rows": rows_study}))
    rows = target_evidence(targets(runs), runs, inputs)
    assert _evidence(rows, "mono band-normal r(kappa2)") == ""
    ev = _evidence(rows, "mono amplitude ratio DEM/FEM phi")
    assert "ε11 0.50, ε22 0.70" in ev and "r = 0.99" in ev
