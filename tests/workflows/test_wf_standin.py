"""The paper workflow end to end with stand-in DEM and homogenisation stages (synthetic
contract files, wf_helpers.py), a stand-in FEM whose band width follows a known law of l,
and the real locate, calibration loop, comparison, REV study, verdict and report: every
stage runs, the loop finds the l of the known law, verdict.json has its schema, the report
opens with the verdict, a rerun hits the cache and an interrupted run resumes."""

import re

import pytest
from wf_helpers import STANDINS, read_json, sources_frozen, standin_run_fem

from workflows.paper import paper_stages
from workflows.report import FIGURES
from workflows.stages import run_stages, status


def stages(extra=None):
    ov = {k: dict(v) for k, v in STANDINS.items()}
    ov.update(extra or {})
    return paper_stages("tiny", ov)


@pytest.fixture(scope="module", autouse=True)
def _frozen_sources():
    with sources_frozen():
        yield


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    import calibration.api

    out = tmp_path_factory.mktemp("paper_standin")
    logs = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(calibration.api, "run_fem", standin_run_fem)
        recs = run_stages(stages(), out, log=logs.append)
    return out, recs, logs


def test_every_stage_runs_and_the_loop_finds_the_known_length(run):
    out, recs, logs = run
    assert list(recs) == [s.name for s in paper_stages("tiny")]
    cal = read_json(out / "calibrate_mono2d" / "calibration.json")
    # the synthetic DEM curves carry φ = 30°, ψ = 8° at their peak (wf_helpers.dem_curves);
    # three frames give no onset: the calibration point is the peak of the stress ratio
    assert cal["calibration_point"].startswith("peak stress ratio")
    assert cal["phi_deg"] == pytest.approx(cal["phi_target_deg"], abs=0.06)
    il = cal["internal_length"]
    assert il["rule"] == "inverse" and il["converged"], il
    assert abs(il["width_ratio"] - 1) <= il["tolerance"]
    # the stand-in FEM's band widens with l, and so do the widths the loop measured
    its = sorted(il["iterations"], key=lambda i: i["l"])
    assert all(a["width"] < b["width"] for a, b in zip(its, its[1:], strict=False))
    assert len(its) >= 2 or il["l0"] == il["l"]
    assert [i["l"] for i in il["iterations"]][0] == il["l0"]
    assert (out / "calibrate_mono2d" / cal["fem_dir"] / "fem.h5").is_file()


def test_verdict_json_has_the_schema_scripts_read(run):
    out, _, _ = run
    v = read_json(out / "verdict.json")
    for run_key in ("mono", "poly"):
        r = v["runs"][run_key]
        assert {"angle_dem_deg", "angle_fem_deg", "width_ratio", "profiles"} <= set(r)
        assert set(r["profiles"]) == {"eps11", "eps22", "eps12", "phi", "kappa1", "kappa2",
                                      "skew_stress", "m1", "m2"}
        for m in r["profiles"].values():
            assert {"r", "amplitude_ratio"} <= set(m)
    cal = v["calibration"]
    assert {"iterations", "mu_c", "couple_modulus", "onset_axial_strain", "phi_deg",
            "psi_deg"} <= set(cal)
    assert all({"l", "width_ratio"} <= set(i) for i in cal["iterations"])
    figs = {f["figure"]: f for f in v["figures"]}
    assert set(figs) == {"Fig. 1", "Fig. 2", "Fig. 3", "Fig. 5", "Fig. 6"}
    for f in figs.values():
        assert f["verdict"] in ("agree", "partly", "disagree")
        assert f["metric"] and f["why"]
    # the stand-in mono DEM band is at 60°, the stand-in FEM's at 55°
    assert v["runs"]["mono"]["angle_dem_deg"] == pytest.approx(60.0, abs=0.5)
    assert v["runs"]["mono"]["angle_fem_deg"] == pytest.approx(55.0, abs=0.5)
    assert figs["Fig. 1"]["verdict"] == "agree"


def test_report_opens_with_the_verdict_and_lists_every_figure(run):
    out, recs, _ = run
    page = (out / "report.html").read_text()
    assert page.index("<h2>Verdict</h2>") < page.index("<h2>Figures</h2>")
    for key, _cap in FIGURES:
        assert f"id='{key}'" in page, key
    for word in ("reproduced?", "Quantitative targets", "Internal length iterations",
                 "amplitude ratio DEM/FEM", "centre offset [mm]", "width ratio DEM/FEM"):
        assert word in page, word
    assert "{" not in page.split("<body>")[1].replace("{border", "")   # no raw JSON
    assert "benchmarks" not in page
    for name in recs:   # the stage table (the report stage itself is still running)
        assert f"<td>{name}</td>" in page or name == "report"


def test_rerun_hits_the_cache_and_an_interrupted_run_resumes(run):
    import calibration.api

    out, _, _ = run
    logs = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(calibration.api, "run_fem", standin_run_fem)
        run_stages(stages(), out, log=logs.append)
        assert sum(": cached (" in m for m in logs) == len(paper_stages("tiny"))

        def interrupted(ctx):
            (ctx.dir / "partial").write_text("")
            raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            run_stages(stages({"compare_mono2d": {"fn": interrupted}}), out,
                       force=["compare_mono2d"])
        st = {s["stage"]: s["state"] for s in status(stages(), out)}
        assert st["compare_mono2d"] == "interrupted" and st["calibrate_mono2d"] == "cached"
        logs.clear()
        run_stages(stages(), out, log=logs.append)
    ran = [mt.group(1) for m in logs
           if (mt := re.match(r"^\[workflow\] (\w+): (running|resuming) \(", m))]
    assert ran == ["compare_mono2d", "verdict", "report"]
    assert any("compare_mono2d: resuming" in m for m in logs)
