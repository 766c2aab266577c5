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
    from workflows.paper import paper_stages
    names = [st.name for st in paper_stages("tiny")]
    for st in ("dem_mono2d", "locate_mono2d", "homog_mono2d", "calibrate_mono2d",
               "compare_poly2d", "revstudy_mono2d", "verdict", "report"):
        assert st in names and st in p.stdout
    s = cli("status", "--size", "tiny", "--out", str(tmp_path))
    assert s.returncode == 0 and s.stdout.count("missing") == len(names)


@pytest.mark.parametrize("args,field", [
    (("run", "papr"), "workflow"),
    (("run", "paper", "--size", "huge"), "--size"),
    (("run", "paper", "--quick", "--force", "nothing"), "--force"),
    (("run", "paper", "--quick", "-j", "0"), "--jobs"),
    (("run", "paper", "--quick", "--set",
      "calibrate_mono2d.calibration.internal_length.rule=width"),
     "calibrate_mono2d.calibration.internal_length.rule"),
    (("run", "paper", "--quick", "--set",
      "calibrate_poly2d.calibration.internal_length.tol=-3"),
     "calibrate_poly2d.calibration.internal_length.tol"),
    (("run", "paper", "--quick", "--set", "calibrte_mono2d.calibration.mesh.min_h=0.4"),
     "calibrte_mono2d"),
    (("run", "paper", "--quick", "--set", "calibrate_mono2d"), "--set"),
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

    ov = parse_sets(["calibrate_mono2d.calibration.mesh.min_h=0.4",
                     "calibrate_mono2d.calibration.internal_length.rule=grain_diameter",
                     "compare_poly2d.own_band_cuts=false"])
    assert ov == {"calibrate_mono2d": {"calibration": {
        "mesh": {"min_h": 0.4}, "internal_length": {"rule": "grain_diameter"}}},
        "compare_poly2d": {"own_band_cuts": False}}
    stages = {s.name: s.config for s in paper_stages("quick", ov)}
    cal = stages["calibrate_mono2d"]["calibration"]
    assert cal["mesh"]["min_h"] == 0.4 and cal["internal_length"]["rule"] == "grain_diameter"
    assert stages["calibrate_poly2d"]["calibration"]["mesh"]["min_h"] == 0.5   # the default
    assert stages["compare_poly2d"]["own_band_cuts"] is False


def test_full_size_starts_its_loop_from_the_quick_calibration(tmp_path, capsys):
    """`workflows status/run paper --out ROOT/paper-full` builds its calibrate stages with
    l0 = the l of ROOT/paper-quick's calibration of the same run (and 0, automatic, for a
    run the quick result lacks)."""
    from workflows import cli

    quick = tmp_path / "paper-quick" / "calibrate_mono2d"
    quick.mkdir(parents=True)
    (quick / "calibration.json").write_text(json.dumps({"internal_length": {"l": 0.0808}}))
    seen = {}
    real = cli._workflow("paper")

    def spy(size, overrides=None, out=None):
        stages = real(size, overrides, out)
        seen.update({s.name: s.config for s in stages})
        return stages

    cli.WORKFLOWS["paper"] = spy
    try:
        assert cli.main(["status", "paper", "--out", str(tmp_path / "paper-full")]) == 0
    finally:
        cli.WORKFLOWS["paper"] = real
    il = lambda run: seen[f"calibrate_{run}"]["calibration"]["internal_length"]  # noqa: E731
    assert il("mono2d")["l0"] == 0.0808 and il("poly2d")["l0"] == 0.0
