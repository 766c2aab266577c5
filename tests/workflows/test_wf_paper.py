"""The paper workflow end to end on its `tiny` size with the real stages (real DEM x 3,
location, homogenisation x 4, calibrations with FEM reruns, comparisons, REV study,
verdict, report; the stages two at a time): every stage runs, the outputs obey the file
contracts, the report lists every figure, a rerun hits the cache, and an interrupted run
resumes where it stopped."""

import json
import re

import h5py
import numpy as np
import pytest
from wf_helpers import sources_frozen

from workflows.paper import paper_stages
from workflows.report import FIGURES
from workflows.stages import run_stages, status

DEM_FRAME = ("x", "u", "phi", "v", "omega", "pair", "force", "point", "state", "dissipation",
             "kind")
HOMOG_FRAME = ("centre", "x", "volume", "n_particles", "n_boundary", "T", "M", "Mbar", "eps",
               "kappa", "phi", "residual_force", "residual_moment", "valid")
FEM_STEP = ("u", "phi", "T", "M", "eps", "kappa", "eps_p_eq", "yield_state")
ROOT_ATTRS = ("format_version", "units", "created", "code_version", "config")

# In the default suite; test_wf_standin.py is its twin with stand-in DEM, homogenisation
# and FEM runs.


@pytest.fixture(scope="module", autouse=True)
def _frozen_sources():
    with sources_frozen():
        yield


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_tiny")
    logs = []
    recs = run_stages(paper_stages("tiny"), out, log=logs.append, jobs=2)
    return out, recs, logs


def _check_root(f):
    for a in ROOT_ATTRS:
        assert a in f.attrs, a
    assert f.attrs["units"] == "mm-N-s-t"


def test_every_stage_ran_and_outputs_obey_the_contracts(run):
    out, recs, logs = run
    assert list(recs) == [s.name for s in paper_stages("tiny")]
    assert not any("cached" in m for m in logs)
    for name in ("dem_mono2d", "dem_poly2d", "dem_mono3d"):
        with h5py.File(out / name / "dem.h5") as f:
            _check_root(f)
            assert f.attrs["dim"] == (3 if "3d" in name else 2)
            last = f["frames"][sorted(f["frames"], key=int)[-1]]
            assert all(k in last for k in DEM_FRAME)
            assert all(k in f["history"] for k in ("axial_strain", "axial_stress",
                                                    "volumetric_strain"))
    for run_name in ("mono2d", "poly2d"):
        loc = json.loads((out / f"locate_{run_name}" / "located.json").read_text())
        for kind, rev in (("homog", 1.0), ("homog3", 3.0)):
            with h5py.File(out / f"{kind}_{run_name}" / "homog.h5") as f:
                _check_root(f)
                assert f.attrs["rev_size"] == rev and "source" in f.attrs
                # the compared frame only, measured from the consolidated frame
                assert [int(k) for k in f["frames"]] == [loc["compared_frame"]]
                g = f["frames"][f"{loc['compared_frame']:06d}"]
                assert all(k in g for k in HOMOG_FRAME)
    cal = json.loads((out / "calibrate_mono2d" / "calibration.json").read_text())
    with h5py.File(out / "calibrate_mono2d" / cal["fem_dir"] / "fem.h5") as f:
        _check_root(f)
        for a in ("width", "height", "pressure", "internal_length"):
            assert a in f.attrs
        step = f["steps"][sorted(f["steps"], key=int)[-1]]
        assert all(k in step for k in FEM_STEP)
        # the FEM got the DEM's consolidated specimen (the first "shearing" frame, not the
        # as-packed frame 0), pressure, calibrated length, and ends at the compared strain
        with h5py.File(out / "dem_mono2d" / "dem.h5") as d:
            names = sorted(d["frames"], key=int)
            n1 = next(n for n in names if d["frames"][n].attrs["stage"] == "shearing")
            r = d["particles/radius"][()]
            x = d["frames"][n1]["x"][()]
            x_packed = d["frames"][names[0]]["x"][()]
        ext = lambda x: ((x[:, :2] + r[:, None]).max(0) - (x[:, :2] - r[:, None]).min(0))  # noqa: E731
        assert int(n1) > 0 and not np.allclose(ext(x), ext(x_packed), rtol=1e-4)
        assert f.attrs["width"] == pytest.approx(ext(x)[0], rel=1e-5)
        assert f.attrs["height"] == pytest.approx(ext(x)[1], rel=1e-5)
        assert f.attrs["pressure"] == pytest.approx(cal["specimen"]["pressure"])
        assert f.attrs["internal_length"] == pytest.approx(cal["internal_length"]["l"])
        assert f["load_curve/axial_strain"][-1] == pytest.approx(
            max(cal["compared_strain"], 0.002), rel=1e-6)
    with h5py.File(out / "homog_mono2d" / "homog.h5") as f:
        assert f.attrs["reference"] == str(int(n1))
        assert all(g.attrs["reference_frame"] == int(n1) for g in f["frames"].values())
    # the fit must reproduce the DEM's friction and dilatancy at the calibration point to
    # its tolerances (0.05°, 0.1°); a DEM still compacting there (ψ < 0, the tiny run's 1 %
    # of strain) gets the model's least dilatancy, isochoric flow (ψ2 = 0: ψ = 0)
    assert abs(cal["phi_deg"] - cal["phi_target_deg"]) < 0.06
    assert abs(cal["psi_deg"] - max(cal["psi_target_deg"], 0.0)) < 0.11
    assert cal["fit_converged"] or cal["psi_target_deg"] < 0
    for it in cal["internal_length"]["iterations"]:
        assert (out / "calibrate_mono2d" / it["dir"] / "fem.toml").is_file()
    m = json.loads((out / "compare_mono2d" / "metrics.json").read_text())
    assert {"dem", "fem", "cut", "quantities"} <= set(m)
    v = json.loads((out / "verdict.json").read_text())
    assert {f["figure"] for f in v["figures"]} == {"Fig. 1", "Fig. 2", "Fig. 3", "Fig. 5",
                                                   "Fig. 6"}


def test_report_lists_every_figure(run):
    out, recs, _ = run
    page = (out / "report.html").read_text()
    for key, _cap in FIGURES:
        assert f"id='{key}'" in page, key
    assert page.count("data:image/png;base64,") >= 6
    for name in recs:   # the per-stage wall-time table
        assert f"<td>{name}</td>" in page or name == "report"


def test_rerun_hits_the_cache_and_interrupted_run_resumes(run):
    out, _, _ = run
    logs = []
    run_stages(paper_stages("tiny"), out, log=logs.append)
    assert all(s["state"] == "cached" for s in status(paper_stages("tiny"), out))
    assert sum("cached" in m for m in logs) == len(paper_stages("tiny"))

    def interrupted(ctx):
        raise KeyboardInterrupt

    stages = paper_stages("tiny", {"compare_mono2d": {"fn": interrupted}})
    with pytest.raises(KeyboardInterrupt):
        run_stages(stages, out, force=["compare_mono2d"])
    st = {s["stage"]: s["state"] for s in status(paper_stages("tiny"), out)}
    assert st["compare_mono2d"] == "interrupted" and st["calibrate_mono2d"] == "cached"
    logs.clear()
    run_stages(paper_stages("tiny"), out, log=logs.append)
    ran = [mt.group(1) for m in logs
           if (mt := re.match(r"^\[workflow\] (\w+): (running|resuming) \(", m))]
    assert ran == ["compare_mono2d", "verdict", "report"]
