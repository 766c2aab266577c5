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
    """An interrupted DEM stage continues the DEM's checkpoint (`dem run --resume`) only
    when the checkpoint is of its scene (dem.checkpoint.run_hash); a stage whose scene
    changed starts afresh (`dem run` then drops the old checkpoint), and a dem.h5 of another
    scene is not taken for this stage's result."""
    import h5py
    import numpy as np
    from wf_helpers import write_dem_h5

    import workflows.paper as paper
    from dem.checkpoint import run_hash
    from dem.config import load_config
    from workflows.stages import StageContext

    calls = []

    def fake_tool(ctx, args, **kw):
        calls.append(args)
        write_dem_h5(ctx.dir / "dem.h5")
        with h5py.File(ctx.dir / "dem.h5", "a") as f:
            f.attrs["config_hash"] = run_hash(load_config(ctx.dir / "scene.toml"))
        return 0

    monkeypatch.setattr(paper, "run_tool", fake_tool)
    scene = paper.dem_scene("biaxial-2d-mono", "tiny")
    d = tmp_path / "dem_mono2d"
    d.mkdir()
    ctx = StageContext("dem_mono2d", d, {"scene": scene}, {}, tmp_path, log=lambda m: None)
    (d / "scene.toml").write_text(paper.toml_dumps(scene))
    mine = run_hash(load_config(d / "scene.toml"))
    np.savez(d / "checkpoint.npz", meta=np.array(json.dumps({"config_hash": mine})))
    paper.stage_dem(ctx)
    assert calls[-1][:2] == ["dem", "run"] and calls[-1][-1] == "--resume"
    (d / "dem.h5").unlink()
    other = paper.dem_scene("biaxial-2d-mono", "tiny", {"loading": {"pressure": 10.0}})
    paper.stage_dem(StageContext("dem_mono2d", d, {"scene": other}, {}, tmp_path,
                                 log=lambda m: None))
    assert calls[-1][:2] == ["dem", "run"] and "--resume" not in calls[-1]
    assert "pressure = 10.0" in (d / "scene.toml").read_text()
    monkeypatch.setattr(paper, "run_tool", lambda ctx, args, **kw: 0)   # writes nothing
    with pytest.raises(RuntimeError, match="no dem.h5 of this scene"):
        paper.stage_dem(ctx)        # the dem.h5 on disk is of the other scene


def test_code_change_invalidates_the_stage_and_its_downstream_only(tmp_path):
    """The key holds a hash of the stage's sources: editing a source file of
    stage b reruns b and c (which reads b), not a or d; a non-Python file or a compiled
    cache beside the sources does not count."""
    src = tmp_path / "src" / "tool_b"
    src.mkdir(parents=True)
    (src / "kernel.py").write_text("K = 1\n")

    def stages():
        st = chain()
        st[1].code = (str(src),)
        return st

    out = tmp_path / "out"
    run_stages(stages(), out)
    rec = json.loads((out / "b" / "stage.json").read_text())
    assert rec["code"] == [str(src)] and rec["source_hash"]
    CALLS.clear()
    (src / "notes.txt").write_text("not code")
    (src / "__pycache__").mkdir()
    run_stages(stages(), out)
    assert CALLS == []
    (src / "kernel.py").write_text("K = 2\n")
    assert [s["state"] for s in status(stages(), out)] == ["cached", "stale-code", "stale",
                                                           "cached"]
    run_stages(stages(), out)
    assert CALLS == ["b", "c"]
    CALLS.clear()
    (src / "sub").mkdir()
    (src / "sub" / "extra.py").write_text("")      # a new module in the package counts
    run_stages(stages(), out)
    assert CALLS == ["b", "c"]


def test_source_edited_while_upstream_runs_is_the_one_recorded(tmp_path):
    """The key of a stage is taken when it starts, so a source edited while an upstream
    stage ran does not leave a record claiming the old code."""
    src = tmp_path / "b_src.py"
    src.write_text("v = 1\n")

    def a_edits_b(ctx):
        src.write_text("v = 2\n")       # e.g. a commit during a long DEM run
        return make("a")(ctx)

    st = chain()
    st[0].fn = a_edits_b
    st[1].code = (str(src),)
    run_stages(st, tmp_path)
    CALLS.clear()
    st[0].fn = make("a")
    run_stages(st, tmp_path)
    assert CALLS == []


def test_every_paper_stage_hashes_existing_sources():
    from workflows.paper import paper_stages
    from workflows.stages import source_hash

    for st in paper_stages("tiny"):
        assert st.code, st.name
        assert len(source_hash(st.code)) == 16
    with pytest.raises(FileNotFoundError, match="no_such_pkg"):
        source_hash(("no_such_pkg",))


def test_a_dem_run_stopped_with_a_diagnosis_is_kept_not_rerun(tmp_path, monkeypatch):
    """The full 3-d DEM stops in consolidation (membrane failure, exit 3, dem.h5 with
    status "diverged: ..."): the stage records it as a result (completed: false, the
    diagnosis) so the report still runs, and a rerun of the same scene keeps it."""
    import h5py
    from wf_helpers import write_dem_h5

    import workflows.paper as paper
    from dem.checkpoint import run_hash
    from dem.config import load_config
    from workflows.stages import StageContext

    calls = []

    def fake_tool(ctx, args, ok_codes=(0,), **kw):

        calls.append((args[:2], tuple(ok_codes)))
        write_dem_h5(ctx.dir / "dem.h5")
        with h5py.File(ctx.dir / "dem.h5", "a") as f:
            f.attrs["status"] = "diverged: membrane failure at step 22200"
            f.attrs["config_hash"] = run_hash(load_config(ctx.dir / "scene.toml"))
        return 3

    monkeypatch.setattr(paper, "run_tool", fake_tool)
    scene = paper.dem_scene("biaxial-3d-mono", "tiny")
    d = tmp_path / "dem_mono3d"
    d.mkdir()
    ctx = StageContext("dem_mono3d", d, {"scene": scene}, {}, tmp_path, log=lambda m: None)
    s = paper.stage_dem(ctx)
    assert calls == [(["dem", "run"], (0, 3))]
    assert s["completed"] is False and "membrane failure" in s["stopped"]
    s2 = paper.stage_dem(ctx)
    assert len(calls) == 1 and s2["stopped"] == s["stopped"]
