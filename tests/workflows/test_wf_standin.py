"""The paper workflow end to end with stand-in DEM/homogenisation/FEM stages (synthetic
contract files, wf_helpers.py) and the real calibration, comparison and report: every stage
runs, the calibration reproduces the DEM's angles, the comparison finds both bands, the
report lists every figure, a rerun hits the cache and an interrupted run resumes."""

import re

import pytest
from wf_helpers import STANDINS, read_json, sources_frozen

from workflows.paper import paper_stages
from workflows.report import FIGURES
from workflows.stages import run_stages, status


def stages(extra=None):
    ov = dict(STANDINS)
    ov.update(extra or {})
    return paper_stages("tiny", ov)


@pytest.fixture(scope="module", autouse=True)
def _frozen_sources():
    with sources_frozen():
        yield


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_standin")
    logs = []
    # jobs=1: these stand-ins run in-process and HDF5 refuses concurrent file access from two
    # threads of one process (file locking); the real stages are subprocesses and run -j 2
    recs = run_stages(stages(), out, log=logs.append)
    return out, recs, logs


def test_every_stage_runs_and_the_numbers_flow_through(run):
    out, recs, logs = run
    assert list(recs) == [s.name for s in paper_stages("tiny")]
    cal = read_json(out / "calibrate" / "calibration.json")
    # the synthetic DEM curves carry φ = 30°, ψ = 8° (wf_helpers.dem_curves)
    assert cal["phi_peak_dem_deg"] == pytest.approx(30.0, abs=0.5)
    assert cal["psi_dem_deg"] == pytest.approx(8.0, abs=0.5)
    assert abs(cal["phi_peak_fit_deg"] - cal["phi_peak_dem_deg"]) < 0.5
    fem_cfg = (out / "fem" / "used_config.toml").read_text()
    assert "[material]" in fem_cfg and "width = " in fem_cfg
    # l from the homogenised DEM band (stand-in: FWHM 4 mm, seen through the 0.5 mm MLS
    # kernel as sqrt(4² + (2.3548 · 0.5)²) = 4.17 mm), the DEM's rough platens (tiny: h fixed)
    assert cal["internal_length_rule"] == "band_width"
    assert cal["dem_band_width"] == pytest.approx(4.17, rel=0.01)
    assert cal["internal_length"] == pytest.approx(cal["dem_band_width"] / 12.0, rel=1e-12)
    assert f"l = {cal['internal_length']!r}" in fem_cfg and 'top_platen = "rough"' in fem_cfg
    m = read_json(out / "compare" / "metrics.json")
    assert m["band_agreement"]["angle_difference_deg"] == pytest.approx(5.0, abs=0.5)
    mono = recs["dem_mono2d"]["summary"]["band"]
    assert mono["angle_deg"] == pytest.approx(60.0, abs=3.0)   # from particle rotations


def test_report_lists_every_figure_and_the_tables(run):
    out, recs, _ = run
    page = (out / "report.html").read_text()
    for key, _cap in FIGURES:
        assert f"id='{key}'" in page, key
    assert "not produced" not in page, re.findall(r"not produced[^<]*", page)
    assert page.count("data:image/png;base64,") == len(FIGURES)
    for name in recs:   # the stage table (the report stage itself is still running)
        assert f"<td>{name}</td>" in page or name == "report"
    for word in ("Mohr-Coulomb", "Roscoe", "Arthur", "correlation", "width_ratio"):
        assert word in page


def test_rerun_hits_the_cache_and_an_interrupted_run_resumes(run):
    out, _, _ = run
    logs = []
    run_stages(stages(), out, log=logs.append)
    assert sum(": cached (" in m for m in logs) == len(paper_stages("tiny"))

    def interrupted(ctx):
        (ctx.dir / "partial").write_text("")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_stages(stages({"compare": {"fn": interrupted}}), out, force=["compare"])
    st = {s["stage"]: s["state"] for s in status(stages(), out)}
    assert st["compare"] == "interrupted" and st["fem"] == "cached"
    logs.clear()
    run_stages(stages(), out, log=logs.append)
    ran = [mt.group(1) for m in logs
           if (mt := re.match(r"^\[workflow\] (\w+): (running|resuming) \(", m))]
    assert ran == ["compare", "report"]
    assert any("compare: resuming" in m for m in logs)
