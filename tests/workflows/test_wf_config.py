"""Workflow configuration: overrides are merged by common.config.deep_merge (a typo is a
ConfigError naming the field before any stage runs), and concurrent subprocess stages get
one Numba thread each."""

import subprocess
import sys

import pytest

import workflows.paper as paper
from common.config import ConfigError
from workflows.stages import StageContext


def test_scene_override_typo_is_rejected_naming_the_field():
    with pytest.raises(ConfigError) as e:
        paper.dem_scene("biaxial-2d-mono", "quick", {"loading": {"presure": 10.0}})
    assert e.value.field == "loading.presure"
    ok = paper.dem_scene("biaxial-2d-mono", "quick", {"loading": {"pressure": 10.0}})
    assert ok["loading"]["pressure"] == 10.0


def test_stage_override_typo_is_rejected_naming_the_stage():
    with pytest.raises(ConfigError) as e:
        paper.paper_stages("tiny", {"compare_mono2d": {"cutt": "normal"}})
    assert e.value.field == "compare_mono2d.cutt"


@pytest.mark.parametrize("jobs,expect", [(2, "1"), (1, "inherited")])
def test_concurrent_subprocess_stages_get_one_numba_thread(tmp_path, monkeypatch, jobs, expect):
    from common import lifeline

    seen = {}

    def fake_spawn(cmd, env, **kw):
        seen.update(env)
        return subprocess.Popen([sys.executable, "-c", ""])

    monkeypatch.setattr(lifeline, "spawn", fake_spawn)
    monkeypatch.setenv("NUMBA_NUM_THREADS", "inherited")
    ctx = StageContext("x", tmp_path, {}, {}, tmp_path, log=lambda m: None, jobs=jobs)
    paper.run_tool(ctx, ["dem", "--help"])
    assert seen["NUMBA_NUM_THREADS"] == expect
