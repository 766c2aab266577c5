"""The workflows CLI: list/status, input validation (exit 2, message names the field), and
the MPI sweep (slow: two tiny DEM runs side by side under mpirun)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "workflows", *args], cwd=ROOT,
                          capture_output=True, text=True, **kw)


def test_list_and_status(tmp_path):
    p = cli("list")
    assert p.returncode == 0
    for st in ("dem_mono2d", "homog_mono2d", "calibrate", "fem", "compare", "report"):
        assert st in p.stdout
    s = cli("status", "--size", "tiny", "--out", str(tmp_path))
    assert s.returncode == 0 and s.stdout.count("missing") == 9


@pytest.mark.parametrize("args,field", [
    (("run", "papr"), "workflow"),
    (("run", "paper", "--size", "huge"), "--size"),
    (("run", "paper", "--quick", "--force", "nothing"), "--force"),
    (("run", "paper", "--quick", "-j", "0"), "--jobs"),
    (("run", "paper", "--quick", "--set", "calibrate.internal_length=width"),
     "calibrate.internal_length"),
    (("run", "paper", "--quick", "--set", "calibrate.band_width_per_length=-3"),
     "calibrate.band_width_per_length"),
    (("run", "paper", "--quick", "--set", "calibrte.min_h=0.4"), "calibrte"),
    (("run", "paper", "--quick", "--set", "calibrate"), "--set"),
    (("sweep", "gravity", "--values", "1"), "param"),
    (("sweep", "pressure", "--values", "-5"), "--values"),
    (("sweep", "pressure", "--values", "a,b"), "--values"),
])
def test_bad_input_exit_2_before_any_work(tmp_path, args, field):
    out = tmp_path / "o"
    p = cli(*args, "--out", str(out))
    assert p.returncode == 2, p.stderr
    assert field in p.stderr
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.slow
@pytest.mark.mpi
def test_pressure_sweep_runs_cases_on_two_mpi_workers(tmp_path):
    p = cli("sweep", "pressure", "--values", "10,20", "--size", "tiny", "--out",
            str(tmp_path), "-n", "2", timeout=900)
    assert p.returncode == 0, p.stderr[-2000:]
    rows = json.loads((tmp_path / "sweep.json").read_text())
    assert [r["value"] for r in rows] == [10.0, 20.0]
    assert {r["rank"] for r in rows} == {1, 2}       # one case per worker, in parallel
    assert all(r["phi_peak_deg"] > 5 for r in rows)
    assert (tmp_path / "case_10" / "dem" / "stage.json").exists()


def test_set_overrides_reach_the_stage_config():
    """`--set` values are TOML (numbers, booleans, quoted strings) or plain strings."""
    from workflows.cli import parse_sets
    from workflows.paper import paper_stages

    ov = parse_sets(["calibrate.min_h=0.4", "calibrate.internal_length=grain_diameter",
                     "calibrate.fit_softening=true", "fem.quick=false"])
    assert ov == {"calibrate": {"min_h": 0.4, "internal_length": "grain_diameter",
                                "fit_softening": True}, "fem": {"quick": False}}
    cal = next(s for s in paper_stages("quick", ov) if s.name == "calibrate").config
    assert cal["min_h"] == 0.4 and cal["internal_length"] == "grain_diameter"
