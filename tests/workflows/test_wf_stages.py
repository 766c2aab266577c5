"""The stage runner: cache by config hash, invalidation downstream, resume, --force, failures.

Stand-in stages (small functions writing files) exercise the runner alone; the real stages
run in test_wf_paper.py."""

import json

import pytest

from common.config import ConfigError
from workflows.stages import Stage, StageFailed, run_stages, status

CALLS: list[str] = []


def make(name, text="x"):
    def fn(ctx):
        CALLS.append(name)
        inp = "".join((ctx.input_file(d, "out")).read_text() for d in sorted(ctx.inputs))
        (ctx.dir / "out.txt").write_text(inp + f"{name}:{ctx.config}")
        return {"files": {"out": "out.txt"}, "value": len(inp)}
    return fn


def chain(cfg_b=1, fn_b=None):
    return [Stage("a", make("a"), {"n": 1}),
            Stage("b", fn_b or make("b"), {"n": cfg_b}, deps=("a",)),
            Stage("c", make("c"), {"n": 3}, deps=("b",)),
            Stage("d", make("d"), {"n": 4}, deps=("a",))]


@pytest.fixture(autouse=True)
def _reset():
    CALLS.clear()


def test_second_run_hits_the_cache(tmp_path):
    r1 = run_stages(chain(), tmp_path)
    assert CALLS == ["a", "b", "c", "d"]
    CALLS.clear()
    r2 = run_stages(chain(), tmp_path)
    assert CALLS == []
    assert {k: v["key"] for k, v in r1.items()} == {k: v["key"] for k, v in r2.items()}
    assert all(s["state"] == "cached" for s in status(chain(), tmp_path))
    # the output of c carries the whole chain's content
    assert (tmp_path / "c" / "out.txt").read_text().startswith("a:")


def test_changed_config_reruns_the_stage_and_its_downstream_only(tmp_path):
    run_stages(chain(), tmp_path)
    CALLS.clear()
    st = status(chain(cfg_b=2), tmp_path)
    assert [s["state"] for s in st] == ["cached", "stale", "stale", "cached"]
    run_stages(chain(cfg_b=2), tmp_path)
    assert CALLS == ["b", "c"]


def test_missing_output_file_invalidates_the_cache(tmp_path):
    run_stages(chain(), tmp_path)
    CALLS.clear()
    (tmp_path / "b" / "out.txt").unlink()
    run_stages(chain(), tmp_path)
    assert CALLS == ["b", "c"]


def test_interrupted_run_resumes_at_the_interrupted_stage(tmp_path):
    def boom(ctx):
        (ctx.dir / "partial.txt").write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_stages(chain(fn_b=boom), tmp_path)
    assert CALLS == ["a"]
    assert [s["state"] for s in status(chain(), tmp_path)][:2] == ["cached", "interrupted"]
    CALLS.clear()
    seen = {}

    def resume_b(ctx):
        seen["partial"] = (ctx.dir / "partial.txt").read_text()  # its partial work is kept
        return make("b")(ctx)

    run_stages(chain(fn_b=resume_b), tmp_path)
    assert CALLS == ["b", "c", "d"] and seen["partial"] == "half"


def test_force_reruns_one_stage_and_dependants(tmp_path):
    run_stages(chain(), tmp_path)
    CALLS.clear()
    run_stages(chain(), tmp_path, force=["b"])
    assert CALLS == ["b", "c"]
    with pytest.raises(ConfigError, match="--force"):
        run_stages(chain(), tmp_path, force=["nope"])


def test_failure_names_the_stage_and_keeps_completed_ones(tmp_path):
    def bad(ctx):
        raise ValueError("no band found")

    with pytest.raises(StageFailed) as err:
        run_stages(chain(fn_b=bad), tmp_path)
    assert err.value.stage == "b" and "no band found" in str(err.value)
    assert "ValueError" in (tmp_path / "b" / "error.txt").read_text()
    rec = json.loads((tmp_path / "a" / "stage.json").read_text())
    assert rec["wall_s"] >= 0 and rec["config"] == {"n": 1}
    CALLS.clear()
    run_stages(chain(), tmp_path)
    assert CALLS == ["b", "c", "d"]
    assert not (tmp_path / "b" / "error.txt").exists()


def test_parallel_jobs_give_the_same_records_and_respect_dependencies(tmp_path):
    r1 = run_stages(chain(), tmp_path / "serial")
    CALLS.clear()
    r2 = run_stages(chain(), tmp_path / "parallel", jobs=2)
    assert sorted(CALLS) == ["a", "b", "c", "d"]
    assert CALLS.index("a") < CALLS.index("b") < CALLS.index("c")
    assert CALLS.index("a") < CALLS.index("d")
    assert {k: v["key"] for k, v in r1.items()} == {k: v["key"] for k, v in r2.items()}
    assert (tmp_path / "parallel" / "c" / "out.txt").read_text() == \
        (tmp_path / "serial" / "c" / "out.txt").read_text()


def test_parallel_failure_is_raised_after_running_stages_finish(tmp_path):
    def bad(ctx):
        raise ValueError("broken")

    with pytest.raises(StageFailed, match="broken"):
        run_stages(chain(fn_b=bad), tmp_path, jobs=2)
    assert (tmp_path / "d" / "stage.json").exists()   # d ran beside the failing b
    assert not (tmp_path / "c").exists()


def test_dem_stage_resumes_its_checkpoint_only_for_the_same_scene(tmp_path, monkeypatch):
    """An interrupted DEM stage continues from the DEM's checkpoint (`dem resume`); a stage
    whose scene changed starts afresh and drops the old checkpoint."""
    from wf_helpers import write_dem_h5

    import workflows.paper as paper
    from workflows.stages import StageContext
    from workflows.tomlw import dumps

    calls = []

    def fake_tool(ctx, args, **kw):
        calls.append(args[:2])
        write_dem_h5(ctx.dir / "dem.h5")
        return 0

    monkeypatch.setattr(paper, "run_tool", fake_tool)
    scene = paper.dem_scene("biaxial-2d-mono", "tiny")
    d = tmp_path / "dem_mono2d"
    d.mkdir()
    (d / "scene.toml").write_text(dumps(scene))
    (d / "checkpoint.npz").write_bytes(b"")
    ctx = StageContext("dem_mono2d", d, {"scene": scene}, {}, tmp_path, log=lambda m: None)
    paper.stage_dem(ctx)
    assert calls[-1] == ["dem", "resume"]
    (d / "dem.h5").unlink()
    other = paper.dem_scene("biaxial-2d-mono", "tiny", {"loading": {"pressure": 10.0}})
    paper.stage_dem(StageContext("dem_mono2d", d, {"scene": other}, {}, tmp_path,
                                 log=lambda m: None))
    assert calls[-1] == ["dem", "run"] and not (d / "checkpoint.npz").exists()
    assert "pressure = 10.0" in (d / "scene.toml").read_text()
