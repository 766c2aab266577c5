"""Bad input to `python -m dem` exits 2 with one line naming the file or field and writes
nothing; one run per output folder; a checkpoint belongs to its config; SIGTERM
checkpoints; kill -9 at random moments, then resume, gives the bits of an uninterrupted
run."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from dem_helpers import same_bits, small_biaxial_cfg

from common.tomlw import dumps
from dem.biaxial import build_packing, run_biaxial
from dem.checkpoint import CHECKPOINT, EXIT_PAUSED, SNAPSHOT
from dem.cli import main
from dem.config import from_dict

ROOT = Path(__file__).resolve().parents[2]


def _exit2(argv, capsys, *needles):
    """main(argv) exits 2 with exactly one stderr line that contains every needle."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:"), err
    for n in needles:
        assert str(n) in err[0], (n, err[0])
    return err[0]


def _damaged(path: Path, damage: str, good: Path | None = None) -> Path:
    data = good.read_bytes() if good is not None else b""
    path.write_bytes({"empty": b"", "random": np.random.default_rng(2).bytes(5000),
                      "truncated": data[: len(data) // 2]}[damage])
    return path


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny biaxial run (dem.h5 to damage and to read)."""
    out = tmp_path_factory.mktemp("finished")
    run_biaxial(small_biaxial_cfg(loading={"final_strain": 0.001}), out, progress=False)
    return out


# ------------------------------------------------------------------ damaged files
@pytest.mark.parametrize("damage", ["empty", "random", "truncated"])
@pytest.mark.parametrize("verb", ["info", "plot"])
def test_info_and_plot_refuse_a_damaged_dem_h5(tmp_path, capsys, finished, damage, verb):
    bad = _damaged(tmp_path / "dem.h5", damage, finished / "dem.h5")
    png = tmp_path / "figs" / "x.png"
    argv = [verb, str(bad)] + (["--out", str(png)] if verb == "plot" else [])
    _exit2(argv, capsys, bad)
    assert not png.parent.exists()


@pytest.mark.parametrize("damage", ["empty", "random", "truncated"])
def test_resume_refuses_a_damaged_checkpoint(tmp_path, capsys, damage):
    d = tmp_path / "run"
    d.mkdir()
    good = tmp_path / "good.npz"
    np.savez(good, meta=np.array("{}"), **{"sim/x": np.zeros((400, 2))})
    _damaged(d / CHECKPOINT, damage, good)
    _exit2(["resume", str(d), "--no-progress"], capsys, d / CHECKPOINT)
    assert sorted(p.name for p in d.iterdir()) == [".lock", CHECKPOINT]   # nothing else


# ------------------------------------------------------------------ file scenes
def _scene(tmp_path, rows: str, **file_keys) -> Path:
    (tmp_path / "grains.csv").write_text("x,y,radius,density\n" + rows)
    cfg = {"scene": "file", "dim": 2,
           "file": {"particles": "grains.csv", "duration": 1e-9, "n_frames": 2, **file_keys},
           "output": {"progress": False}}
    path = tmp_path / "scene.toml"
    path.write_text(dumps(cfg))
    return path


GRAINS = "0,0,0.5,2.65e-9\n1.0,0,0.5,2.65e-9\n3,0,0.5,2.65e-9\n"


def test_a_nan_density_is_refused(tmp_path, capsys):
    scene = _scene(tmp_path, GRAINS.replace("3,0,0.5,2.65e-9", "3,0,0.5,nan"))
    _exit2(["run", str(scene), "--out", str(tmp_path / "out")], capsys, "density",
           "grains.csv", "particle 2")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("rows, pair", [
    (GRAINS + "3,0,0.5,2.65e-9\n", "particles 2 and 3"),           # a duplicated row
    ("0,0,0.5,2.65e-9\n0.9,0,0.5,2.65e-9\n", "particles 0 and 1"),  # 0.1 mm overlap
])
def test_overlapping_grains_are_refused_naming_the_pair(tmp_path, capsys, rows, pair):
    scene = _scene(tmp_path, rows)
    line = _exit2(["run", str(scene), "--out", str(tmp_path / "out")], capsys, pair,
                  "file.allow_overlap")
    assert ("overlap by 1 mm" in line) == ("2 and 3" in pair)   # duplicate: 2 r
    assert not (tmp_path / "out").exists()


def test_allow_overlap_admits_a_given_overlap_only(tmp_path, capsys):
    rows = "0,0,0.5,2.65e-9\n0.98,0,0.5,2.65e-9\n"      # overlap 0.02 mm = 0.04 r
    _exit2(["run", str(_scene(tmp_path, rows, allow_overlap=0.039)), "--out",
            str(tmp_path / "a")], capsys, "particles 0 and 1")
    assert main(["run", str(_scene(tmp_path, rows, allow_overlap=0.041)), "--out",
                 str(tmp_path / "b"), "--no-progress"]) == 0
    with h5py.File(tmp_path / "b" / "dem.h5") as f:
        assert f.attrs["status"] == "complete"
        v = f["frames"][sorted(f["frames"])[-1]]["v"][()]
    assert v[0, 0] < 0 < v[1, 0]                        # the overlap pushed them apart


def test_dt_above_the_stability_limit_is_refused(tmp_path, capsys):
    scene = _scene(tmp_path, GRAINS, dt=1.0)
    _exit2(["run", str(scene), "--out", str(tmp_path / "out")], capsys, "file.dt",
           "stability limit")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("damage", ["empty", "random"])
def test_a_damaged_particles_h5_is_refused(tmp_path, capsys, damage):
    (tmp_path / "grains.h5").write_bytes(b"" if damage == "empty"
                                         else np.random.default_rng(3).bytes(3000))
    cfg = {"scene": "file", "dim": 2, "file": {"particles": "grains.h5", "duration": 1e-5},
           "output": {"progress": False}}
    (tmp_path / "scene.toml").write_text(dumps(cfg))
    _exit2(["run", str(tmp_path / "scene.toml"), "--out", str(tmp_path / "out")], capsys,
           "grains.h5")
    assert not (tmp_path / "out").exists()


def test_an_unwritable_out_is_refused_before_any_work(tmp_path, capsys):
    (tmp_path / "plain").write_text("")
    scene = _scene(tmp_path, GRAINS)
    _exit2(["run", str(scene), "--out", str(tmp_path / "plain" / "out")], capsys, "--out",
           "is a file")
    t0 = time.perf_counter()
    _exit2(["run", "biaxial-2d-mono", "--out", str(tmp_path / "plain" / "o")], capsys,
           "--out")
    assert time.perf_counter() - t0 < 5.0       # refused before the packing, not after


# ------------------------------------------------------------------ lock, ownership
def test_a_second_run_on_a_folder_in_use_is_refused(tmp_path, capsys):
    from common.outdir import hold

    out = tmp_path / "out"
    scene = _scene(tmp_path, GRAINS)
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from common.outdir "
                               f"import hold\nwith hold({str(out)!r}): print('x', flush=True);"
                               " time.sleep(600)"], cwd=ROOT, stdout=subprocess.PIPE,
                              env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        holder.stdout.readline()
        line = _exit2(["run", str(scene), "--out", str(out)], capsys, "in use",
                      f"pid {holder.pid}")
        assert str(out) in line
        assert sorted(p.name for p in out.iterdir()) == [".lock"]
    finally:
        holder.kill()
        holder.wait()
    with hold(out):
        pass


class _Stop(Exception):
    pass


def test_a_checkpoint_is_resumed_only_into_its_own_config(tmp_path, capsys, monkeypatch):
    """Run A killed mid-run leaves its checkpoint. `run B --resume` refuses it (exit 2,
    naming both hashes); a fresh `run B` deletes it before any work, so B killed before its
    own first checkpoint leaves nothing to resume."""
    import dem.biaxial as bx

    out = tmp_path / "out"
    a = small_biaxial_cfg(output={"checkpoint_every": 100}, loading={"final_strain": 0.002})
    test = bx.BiaxialTest(a, out, progress=False).start()

    def kill(sim):
        if sim.step_count >= 350:
            raise _Stop()
    test.sim.hooks.append(kill)
    with pytest.raises(_Stop):
        test.run()
    assert (out / CHECKPOINT).is_file() and (out / SNAPSHOT).is_file()
    b_path = tmp_path / "b.toml"
    b_path.write_text(dumps({"packing": {"nx": 11, "ny": 16},
                             "output": {"progress": False}}))
    line = _exit2(["run", str(b_path), "--out", str(out), "--resume"], capsys,
                  "it belongs to", test.hash)
    assert "run without --resume" in line

    def killed_packing(*args, **kw):
        raise _Stop()
    monkeypatch.setattr(bx, "build_packing", killed_packing)
    with pytest.raises(_Stop):
        main(["run", str(b_path), "--out", str(out), "--no-progress"])
    capsys.readouterr()
    assert not (out / CHECKPOINT).exists() and not (out / SNAPSHOT).exists()
    _exit2(["resume", str(out)], capsys, "checkpoint.npz")


def test_a_changed_input_file_refuses_the_resume(tmp_path, capsys):
    from dem.config import load_config
    from dem.scene_file import SceneRun

    scene = _scene(tmp_path, GRAINS.replace("1.0,0", "1.5,0"))
    cfg = load_config(scene)
    cfg["output"]["checkpoint_every"] = 100
    run = SceneRun(cfg, tmp_path / "out", progress=False).start()
    run.checkpoint()
    run.writer.abandon()
    (tmp_path / "grains.csv").write_text("x,y,radius,density\n" + GRAINS)   # edited
    _exit2(["resume", str(tmp_path / "out")], capsys, "input file was edited",
           run.hash)


# ------------------------------------------------------------------ packing checkpoints
def test_an_inflation_continued_from_a_cycle_checkpoint_is_bitwise_the_same():
    cfg = from_dict({"seed": 4, "packing": {"kind": "inflation", "n_particles": 60,
                                            "d_min": 0.6, "d_max": 1.2, "max_cycles": 60},
                     "specimen": {"width": 7.0, "height": 8.0}})
    ref = build_packing(cfg, np.random.default_rng(4))
    assert ref.info["cycles"] > 6
    saved = {}

    def cut(step, state):
        if len(saved) == 0 and step > 0 and state()["cycle"] == 5:
            saved.update(state())
            raise _Stop()
    with pytest.raises(_Stop):
        build_packing(cfg, np.random.default_rng(4), on_cycle=cut)
    got = build_packing(cfg, np.random.default_rng(99), state=saved)   # rng unused now
    assert np.array_equal(got.x, ref.x) and np.array_equal(got.radius, ref.radius)
    assert got.info["cycles"] == ref.info["cycles"]


# ------------------------------------------------------------------ kill and resume
def _scene_file(tmp_path, cfg: dict) -> Path:
    path = tmp_path / "kill.toml"
    path.write_text(dumps(cfg))
    return path


KILL_CFG = {"seed": 5, "packing": {"kind": "inflation", "n_particles": 50, "d_min": 0.7,
                                   "d_max": 1.2, "max_cycles": 60},
            "specimen": {"width": 6.5, "height": 8.0},
            "loading": {"final_strain": 0.002, "consolidation_tol": 0.01},
            "output": {"n_frames": 4, "history_every": 100, "checkpoint_every": 100,
                       "checkpoint_every_s": 0.0, "progress": False}}


def _dem(*args) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "dem", *map(str, args)], cwd=ROOT,
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)


def kill_and_resume(tmp_path, cfg: dict, kills: int, seed: int) -> list[str]:
    """Reference in-process run, then `dem run --resume` killed with SIGKILL at `kills`
    random moments (uniform over the reference's wall time) and run on to the end; returns
    what each kill interrupted. The final dem.h5 must equal the reference bit for bit."""
    scene = _scene_file(tmp_path, cfg)
    ref = tmp_path / "ref"
    t0 = time.perf_counter()
    p = _dem("run", scene, "--out", ref, "--no-progress")
    assert p.wait() == 0, p.stderr.read()
    wall = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    out = tmp_path / "cut"
    seen = []
    for k in range(kills + 1):
        p = _dem("run", scene, "--out", out, "--no-progress", "--resume")
        if k < kills:
            try:
                p.wait(timeout=float(rng.uniform(0.05, 1.0)) * wall)
                seen.append("finished before the kill")
            except subprocess.TimeoutExpired:
                p.send_signal(signal.SIGKILL)
                p.wait()
                seen.append(_stage_of(out))
            if (out / "dem.h5").is_file() and not (out / CHECKPOINT).is_file():
                break                           # done: nothing left to kill
        else:
            assert p.wait() == 0, p.stderr.read()
    same_bits(ref / "dem.h5", out / "dem.h5")
    assert not (out / CHECKPOINT).exists() and not list(out.glob("*.partial"))
    return seen


def _stage_of(out: Path) -> str:
    from dem.checkpoint import load_checkpoint

    try:
        meta, g = load_checkpoint(out)
    except Exception:  # noqa: BLE001 - none yet
        return "before the first checkpoint"
    return f"{meta['stage']} (checkpoint at step {int(g['sim']['step_count'])})"


def test_kill_9_then_resume_gives_the_same_bits(tmp_path):
    """Fast variant: three kills of one run, each then resumed."""
    seen = kill_and_resume(tmp_path, KILL_CFG, kills=3, seed=1)
    assert len(seen) >= 1


def test_sigterm_checkpoints_and_stops_then_resume_gives_the_same_bits(tmp_path):
    cfg = dict(KILL_CFG, packing={"kind": "hexagonal", "nx": 8, "ny": 12},
               specimen={}, loading={"final_strain": 0.004})
    scene = _scene_file(tmp_path, cfg)
    p = _dem("run", scene, "--out", tmp_path / "ref", "--no-progress")
    assert p.wait() == 0
    out = tmp_path / "cut"
    p = _dem("run", scene, "--out", out, "--no-progress")
    while not (out / CHECKPOINT).is_file():
        assert p.poll() is None, p.stderr.read()
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=120) == EXIT_PAUSED
    assert "stopped by SIGTERM" in p.stderr.read()
    assert (out / CHECKPOINT).is_file() and not (out / "dem.h5").exists()
    assert main(["resume", str(out), "--no-progress"]) == 0
    same_bits(tmp_path / "ref" / "dem.h5", out / "dem.h5")


@pytest.mark.slow
def test_kill_9_at_ten_random_moments_then_resume_10_of_10(tmp_path):
    """The target of the robustness audit: ten independent runs, each killed once at a
    random moment and resumed, all equal to the uninterrupted run bit for bit."""
    seen = []
    for trial in range(10):
        d = tmp_path / f"t{trial}"
        d.mkdir()
        seen += kill_and_resume(d, KILL_CFG, kills=1, seed=100 + trial)
    print("\n".join(seen))
    assert len(seen) == 10
