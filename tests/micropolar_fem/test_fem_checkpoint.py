"""Checkpoint and resume: a run killed between checkpoints, or paused by --max-steps, and then
resumed ends in the same state as the uninterrupted run, bit for bit (serial); a checkpoint of
another config or another MPI rank count is refused before any work.

The case is elasto-plastic through the peak with step growth and cutbacks, so the restored
history variables and step size matter: a resume that dropped either would change the load
curve.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from common.config import ConfigError
from micropolar_fem import checkpoint
from micropolar_fem.config import build_config
from micropolar_fem.run import run

ROOT = Path(__file__).resolve().parents[2]
MPIRUN = Path(sys.executable).parent / "mpirun"
USER = {"geometry": {"h": 4.0},
        "loading": {"axial_strain": 0.04, "n_steps": 10, "max_step_factor": 2.0},
        "newton": {"max_iter": 8},
        "output": {"grid_spacing": 4.0, "checkpoint_every": 2, "fields": False}}
TOML = """[geometry]
h = 4.0
[loading]
axial_strain = 0.04
n_steps = 10
max_step_factor = 2.0
[newton]
max_iter = 8
[output]
grid_spacing = 4.0
checkpoint_every = 2
"""


class Killed(Exception):
    pass


def _fem_h5(path):
    with h5py.File(path) as f:
        curve = {k: f["load_curve"][k][:] for k in f["load_curve"]}
        steps = {s: {k: f["steps"][s][k][:] for k in f["steps"][s]} for s in f["steps"]}
        return curve, steps, bool(f.attrs["complete"])


def _assert_same_run(a, b, exact=True):
    (ca, sa, _), (cb, sb, _) = a, b
    assert list(ca) == list(cb) and list(sa) == list(sb)
    for k in ca:
        if exact:
            assert np.array_equal(ca[k], cb[k]), k
        else:
            assert np.allclose(ca[k], cb[k], rtol=1e-8, atol=1e-12), k
    for s in sa:
        for k in sa[s]:
            if exact:
                assert np.array_equal(sa[s][k], sb[s][k], equal_nan=True), (s, k)
            else:
                assert np.allclose(sa[s][k], sb[s][k], rtol=1e-6, atol=1e-9,
                                   equal_nan=True), (s, k)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    res = run(build_config(USER), out, verbose=False)
    assert res.completed and not (out / checkpoint.DIRNAME).exists()
    a = _fem_h5(out / "fem.h5")
    t = a[0]["load_factor"]
    assert a[2] and t[-1] == 1.0
    assert a[0]["axial_stress"].max() > a[0]["axial_stress"][-1]  # past the peak
    assert len(np.unique(np.round(np.diff(t[4:]), 12))) >= 2  # step sizes change after step 4
    return a


def test_killed_run_resumes_to_the_uninterrupted_state(tmp_path, monkeypatch, uninterrupted):
    """Killed while writing the checkpoint of step 6: the one of step 4 is intact and the
    resumed run recomputes steps 5 and 6."""
    cfg = build_config(USER)
    write_h5 = checkpoint.atomic_h5

    def dying(path, *args, **kwargs):
        if path.name == "state.h5" and path.parent.name == "step-000006":
            raise Killed
        return write_h5(path, *args, **kwargs)

    stale = tmp_path / "fields-from-000099.xdmf"  # a segment of an older run here
    stale.write_text("old")
    monkeypatch.setattr(checkpoint, "atomic_h5", dying)
    with pytest.raises(Killed):
        run(cfg, tmp_path, verbose=False)
    monkeypatch.undo()
    assert not stale.exists()  # a fresh run removed it
    ck = tmp_path / checkpoint.DIRNAME
    assert (ck / "step-000004/state.h5").is_file()
    assert not (ck / "step-000006/state.h5").exists()  # half-written: not a checkpoint
    assert checkpoint.latest(tmp_path, cfg_comm()) == ck / "step-000004"
    curve, _, complete = _fem_h5(tmp_path / "fem.h5")  # what the kill left readable
    assert not complete and list(curve["step"]) == [0, 1, 2, 3, 4]
    res = run(cfg, tmp_path, verbose=False, resume=True)
    assert res.completed and not ck.exists()
    b = _fem_h5(tmp_path / "fem.h5")
    assert b[2]
    _assert_same_run(uninterrupted, b)


def cfg_comm():
    from mpi4py import MPI

    return MPI.COMM_WORLD


def _cli(*args, mpi=0):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    pre = [str(MPIRUN), "-n", str(mpi)] if mpi else []
    return subprocess.run(pre + [sys.executable, "-m", "micropolar_fem", *map(str, args)],
                          cwd=ROOT, capture_output=True, text=True, env=env, timeout=300)


def test_sigterm_pauses_the_cli_run_and_resume_completes_it(tmp_path, uninterrupted):
    """A real SIGTERM to the CLI once the checkpoint of step 2 exists: the run stops after the
    step it is on with a checkpoint (exit 4); a resume with another config is refused
    before any work; `resume DIR` completes it to the uninterrupted state."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(TOML + 'format = "vtx"\n')
    out = tmp_path / "o"
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    p = subprocess.Popen([sys.executable, "-m", "micropolar_fem", "run", str(cfg), "--out",
                          str(out), "--quiet"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    while not (out / "checkpoint/step-000002/state.h5").exists() and p.poll() is None:
        assert time.monotonic() - t0 < 240
        time.sleep(0.02)
    p.send_signal(signal.SIGTERM)
    stdout, stderr = p.communicate(timeout=240)
    assert p.returncode == 4, stderr
    assert "resume" in stdout
    (folder,) = (out / "checkpoint").iterdir()
    stop = int(folder.name.split("-")[1])
    assert 3 <= stop < 10 and (folder / "state.h5").is_file()
    fem_h5 = (out / "fem.h5").read_bytes()
    other = tmp_path / "other.toml"
    other.write_text(TOML.replace("n_steps = 10", "n_steps = 12"))
    r = _cli("run", other, "--out", out, "--resume", "--quiet")
    assert r.returncode == 2
    assert "checkpoint" in r.stderr and "loading.n_steps (10 -> 12)" in r.stderr
    assert "allowed" in r.stderr
    assert (out / "fem.h5").read_bytes() == fem_h5  # refused before any work
    # `resume DIR` takes the config stored in the checkpoint
    r = _cli("resume", out, "--quiet")
    assert r.returncode == 0, r.stderr
    b = _fem_h5(out / "fem.h5")
    assert b[2]
    _assert_same_run(uninterrupted, b)
    from test_fem_output_vtx import bp4_steps

    n = len(b[1])  # snapshots: steps 0..3 before the pause, the rest after it
    assert bp4_steps(out / "fields.bp") == stop + 1  # steps 0 .. stop, then the resumed ones
    assert bp4_steps(out / f"fields-from-{stop:06d}.bp") == n - (stop + 1)
    r = _cli("resume", out)
    assert r.returncode == 2 and "checkpoint" in r.stderr  # the completed run removed it


def test_checkpoint_check_refuses_other_config_and_rank_count(tmp_path):
    class TwoRanks:
        size, rank = 2, 0

        def bcast(self, x, root=0):
            return x

        def barrier(self):
            pass

    cfg = build_config(USER)
    st = checkpoint.LoadState(0.25, 1, 0.2, {"step": [0, 1]}, [])
    from micropolar_fem.run import build_setup

    setup = build_setup(cfg, cfg_comm())
    folder = checkpoint.write(tmp_path, cfg_comm(), cfg, setup.solver, st)
    checkpoint.check(folder, cfg, cfg_comm())  # its own config: accepted
    fmt = build_config({**USER, "output": {**USER["output"], "format": "both"}})
    checkpoint.check(folder, fmt, cfg_comm())  # output format: free on resume
    with pytest.raises(ConfigError, match=r"material\.mu_c \(\S+ -> 150\.0\)"):
        checkpoint.check(folder, build_config({**USER, "material": {"mu_c": 150.0}}),
                         cfg_comm())
    with pytest.raises(ConfigError, match="1 MPI rank"):
        checkpoint.check(folder, cfg, TwoRanks())
    st2 = checkpoint.restore(folder, cfg_comm(), setup.solver)
    assert (st2.t, st2.step, st2.dt, st2.curve) == (0.25, 1, 0.2, {"step": [0, 1]})
    # same config, other mesh (e.g. an edited .msh file under the same name): refused
    other = build_setup(build_config({**USER, "geometry": {"h": 5.0}}), cfg_comm())
    with pytest.raises(ConfigError, match="same mesh and partition"):
        checkpoint.restore(folder, cfg_comm(), other.solver)


@pytest.mark.mpi
@pytest.mark.skipif(not MPIRUN.exists(), reason="the venv's mpirun is missing")
def test_two_rank_checkpoint_resumes_on_two_ranks_only(tmp_path):
    """Per-rank checkpoint files; a resume on another rank count is refused; the 2-rank
    paused-and-resumed run equals the serial one (a shorter plastic case, to save time)."""
    short = {"axial_strain": 0.025, "n_steps": 5}
    ref = tmp_path / "serial"
    assert run(build_config({**USER, "loading": {**USER["loading"], **short}}), ref,
               verbose=False).completed
    cfg = tmp_path / "c.toml"
    cfg.write_text(TOML.replace("axial_strain = 0.04", "axial_strain = 0.025")
                   .replace("n_steps = 10", "n_steps = 5") + "fields = false\n")
    out = tmp_path / "p"
    r = _cli("run", cfg, "--out", out, "--max-steps", 2, "--quiet", mpi=2)
    assert r.returncode == 4, r.stderr
    assert "mpirun -n 2" in r.stdout
    assert {p.name for p in (out / "checkpoint/step-000002").iterdir()} == {
        "rank-0.h5", "rank-1.h5", "state.h5"}
    r = _cli("resume", out, "--quiet")
    assert r.returncode == 2 and "2 MPI rank" in r.stderr
    r = _cli("resume", out, "--quiet", mpi=2)
    assert r.returncode == 0, r.stderr
    a, b = _fem_h5(ref / "fem.h5"), _fem_h5(out / "fem.h5")
    assert len(a[0]["step"]) > 3 and a[0]["newton_iterations"].max() > 2  # plastic steps
    # 2 ranks vs serial: the same to the round-off of the partitioned sums
    _assert_same_run(a, b, exact=False)


def test_rejected_first_step_after_resume_falls_back_to_the_checkpointed_state(tmp_path):
    """With viscosity a new material call at the converged strain relaxes the overstress, so
    `solver.restore()` after a failed first step must give back the checkpoint's own stress
    and tangent, not a recomputed one."""
    cfg = build_config(USER)
    assert cfg["material"]["eta"] > 0  # the viscous case is the one that can fail
    res = run(cfg, tmp_path, verbose=False, max_steps=4)
    assert not res.completed
    folder = checkpoint.latest(tmp_path, cfg_comm())
    with h5py.File(folder / "rank-0.h5") as f:
        stress, tangent = f["stress"][:], f["tangent"][:]
    from micropolar_fem.run import build_setup

    s = build_setup(cfg, cfg_comm()).solver
    checkpoint.restore(folder, cfg_comm(), s)
    s.w.x.array[:] += 1e-3  # a rejected iterate
    s.update_material()
    assert not np.array_equal(s.stress(), stress)
    s.restore()
    assert np.array_equal(s.stress(), stress) and np.array_equal(s.q_C.x.array, tangent)
