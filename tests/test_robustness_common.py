"""Data-integrity building blocks in common/: unique temporary names, read-back before a
file is marked done, the output lock, write checks that write nothing, child processes that
end with their parent."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from common.config import ConfigError
from common.h5meta import UnreadableOutput, atomic_h5, atomic_path, check_input_h5, read_back_h5
from common.outdir import OutputBusy, check_writable, held_locks, hold

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, **kw) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, text=True, **kw)


def _gone(pid: int, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        try:   # a zombie child of this process counts as gone
            if os.waitpid(pid, os.WNOHANG)[0] == pid:
                return True
        except ChildProcessError:
            pass
        time.sleep(0.05)
    return False


def test_two_writers_of_one_target_never_share_a_temporary_name(tmp_path):
    target = tmp_path / "out.h5"
    with atomic_path(target) as a, atomic_path(target) as b:
        assert a != b and a.parent == b.parent == tmp_path
        a.write_text("a")
        b.write_text("b")
    assert target.read_text() == "a"       # the last to finish (a) wins, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.h5"]


def test_a_file_that_does_not_read_back_never_replaces_the_target(tmp_path):
    target = tmp_path / "r.h5"
    with atomic_h5(target, "t-1") as f:
        f["a"] = np.arange(10.0)
    before = target.read_bytes()
    with pytest.raises(UnreadableOutput), atomic_path(target, check=read_back_h5) as tmp:
        with h5py.File(tmp, "w") as f:
            f["big"] = np.arange(1e5)
        data = tmp.read_bytes()
        tmp.write_bytes(data[: len(data) // 2])    # e.g. a second writer truncated it
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.h5"]
    assert read_back_h5(target) == 1


@pytest.mark.parametrize("damage", ["empty", "random", "truncated", "text"])
def test_a_damaged_input_file_is_refused_naming_it(tmp_path, damage):
    good = tmp_path / "good.h5"
    with h5py.File(good, "w") as f:
        f["frames/000000/x"] = np.random.default_rng(0).random((2000, 2))
    bad = tmp_path / "bad.h5"
    data = good.read_bytes()
    bad.write_bytes({"empty": b"", "random": np.random.default_rng(1).bytes(4096),
                     "truncated": data[: len(data) // 3], "text": b"x,y\n1,2\n"}[damage])
    with pytest.raises(ConfigError) as err:
        check_input_h5(bad, "dem_h5", "dem.h5", ("frames",))
    assert err.value.field == "dem_h5" and str(bad) in str(err.value)
    assert check_input_h5(good, "dem_h5", "dem.h5", ("frames",)) == good


def test_a_second_run_on_a_locked_output_is_refused_until_the_holder_dies(tmp_path):
    out = tmp_path / "run"
    holder = _python(f"""
        import sys, time
        from common.outdir import hold
        with hold({str(out)!r}):
            print("held", flush=True)
            time.sleep(600)
    """)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(OutputBusy) as err:
            with hold(out):
                pass
        assert f"pid {holder.pid}" in str(err.value) and str(out) in str(err.value)
        assert held_locks(out) == [out / ".lock"]
        holder.kill()                          # kill -9: the kernel drops the lock
        holder.wait()
        with hold(out), hold(out):             # free at once, and re-entrant in a process
            assert held_locks(out) == []
    finally:
        holder.kill()


def test_an_unwritable_output_is_refused_and_nothing_is_created(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(ConfigError, match="is a file"):
        check_writable(blocker / "sub" / "out", "--out")
    with pytest.raises(ConfigError, match="this is a file"):
        check_writable(blocker, "--out")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:   # root writes into read-only folders; sysfs refuses new files to root too
        where = ro if not os.access(ro, os.W_OK) else Path("/sys")
        if where == Path("/sys") and not where.is_dir():
            pytest.skip("no read-only folder for this user")
        with pytest.raises(ConfigError, match="writable"):
            check_writable(where / "deep" / "out.h5", "--out", is_file=True)
    finally:
        ro.chmod(0o755)
    check_writable(tmp_path / "new" / "deeper", "--out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "ro"]


def test_a_spawned_tool_ends_when_its_parent_is_killed_with_sigkill(tmp_path):
    """The workflow's tools must not outlive it: the child's lifeline thread reads EOF when
    the parent dies and ends the child (SIGTERM; the DEM checkpoints on it)."""
    parent = _python("""
        import sys
        from common import lifeline
        child = lifeline.spawn([sys.executable, "-c",
            "import time; from common.lifeline import watch_parent; watch_parent(); "
            "print('up', flush=True); time.sleep(600)"], stdout=sys.stdout)
        print(child.pid, flush=True)
        child.wait()
    """)
    child = int(parent.stdout.readline())
    assert parent.stdout.readline().strip() == "up"
    assert os.getpgid(child) == child            # its own process group
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    assert _gone(child, 10.0)


def test_terminate_reaches_the_tools_process_group(tmp_path):
    from common import lifeline

    child = lifeline.spawn([sys.executable, "-c", "import subprocess, sys, time; "
                            "p = subprocess.Popen([sys.executable, '-c', "
                            "'import time; time.sleep(600)']); print(p.pid, flush=True); "
                            "time.sleep(600)"], stdout=subprocess.PIPE, text=True)
    grandchild = int(child.stdout.readline())
    lifeline.terminate(child, grace_s=5.0)
    lifeline.wait(child)
    assert child.returncode == -signal.SIGTERM and _gone(grandchild, 10.0)


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs /proc")
def test_terminate_reaches_mpi_ranks_outside_mpiruns_process_group(tmp_path):
    """MPICH's mpirun gives every rank a process group of its own: a tool's FEM ranks that
    ignore SIGTERM (busy in a long step) must still end when the grace time is over, not
    run on as orphans after mpirun has been killed."""
    from common import lifeline

    mpirun = Path(sys.executable).parent / "mpirun"
    if not mpirun.is_file():
        pytest.skip("no mpirun in the venv")
    rank = ("import os, signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
            "print(os.getpid(), os.getpgrp(), flush=True); time.sleep(600)")
    p = lifeline.spawn([str(mpirun), "-n", "2", sys.executable, "-c", rank],
                       stdout=subprocess.PIPE, text=True)
    ranks = [tuple(map(int, p.stdout.readline().split())) for _ in range(2)]
    assert all(pgid != p.pid for _, pgid in ranks)     # the premise: outside mpirun's group
    t0 = time.monotonic()
    lifeline.terminate(p, grace_s=2.0)
    lifeline.wait(p)
    assert all(_gone(pid, 10.0) for pid, _ in ranks)
    assert time.monotonic() - t0 < 12.0


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs /proc")
def test_terminate_waits_for_orphaned_ranks_to_finish_their_checkpoint(tmp_path):
    """A tool that dies at once on SIGTERM leaves its MPI ranks writing their checkpoint:
    terminate must give them the grace time, not kill them when the tool has gone."""
    from common import lifeline

    mpirun = Path(sys.executable).parent / "mpirun"
    if not mpirun.is_file():
        pytest.skip("no mpirun in the venv")
    up, done = tmp_path / "up", tmp_path / "ckpt"
    rank = ("import os, signal, sys, time\n"
            "def stop(*a):\n"
            "    time.sleep(1.5)\n"
            "    open(os.path.join(sys.argv[2], str(os.getpid())), 'w').close()\n"
            "    os._exit(4)\n"
            "signal.signal(signal.SIGTERM, stop)\n"
            "open(os.path.join(sys.argv[1], str(os.getpid())), 'w').close()\n"
            "time.sleep(600)\n")
    tool = ("import subprocess, sys, time; "
            f"p = subprocess.Popen([{str(mpirun)!r}, '-n', '2', sys.executable, '-c', "
            f"{rank!r}, {str(up)!r}, {str(done)!r}]); time.sleep(600)")
    up.mkdir()
    done.mkdir()
    p = lifeline.spawn([sys.executable, "-c", tool])
    deadline = time.monotonic() + 30
    while len(list(up.iterdir())) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    ranks = sorted(int(f.name) for f in up.iterdir())
    assert len(ranks) == 2
    lifeline.terminate(p, grace_s=20.0)
    lifeline.wait(p)
    assert p.returncode == -signal.SIGTERM                   # the tool died at once
    assert sorted(int(f.name) for f in done.iterdir()) == ranks


def test_terminate_all_gives_every_tool_one_grace_time_not_one_each(tmp_path):
    """The workflow's stop must be bounded by one grace time however many tools run."""
    from common import lifeline

    ignore = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(600)"
    procs = [lifeline.spawn([sys.executable, "-c", ignore]) for _ in range(3)]
    time.sleep(1.0)
    t0 = time.monotonic()
    lifeline.terminate_all(grace_s=2.0)
    assert all(p.returncode == -signal.SIGKILL for p in procs)
    assert time.monotonic() - t0 < 4.0           # one 2 s grace, not three in a row


def test_a_cli_tool_passes_sigterm_on_to_the_tools_it_started(tmp_path):
    """A tool without its own handler (calibration, homogenisation) turns SIGTERM into an
    interruption: the FEM it started is terminated first (it checkpoints), then it exits
    130, instead of dying at once and leaving its children on their own."""
    tool = _python(f"""
        import signal, sys, time
        from common import lifeline
        from common.config import cli_main

        @cli_main
        def main(argv):
            child = lifeline.spawn([sys.executable, "-c",
                "import signal, sys, time\\n"
                "def stop(*a):\\n"
                "    open({str(tmp_path / 'checkpoint')!r}, 'w').close()\\n"
                "    sys.exit(4)\\n"
                "signal.signal(signal.SIGTERM, stop)\\n"
                "print('up', flush=True)\\n"
                "time.sleep(600)\\n"], stdout=sys.stdout)
            return lifeline.wait(child)

        sys.exit(main([]))
    """, stderr=subprocess.PIPE)
    assert tool.stdout.readline().strip() == "up"
    tool.send_signal(signal.SIGTERM)
    assert tool.wait(timeout=30) == 130
    assert (tmp_path / "checkpoint").is_file()


def test_core_pool_never_oversubscribes_and_hands_out_what_is_free():
    """Tools started side by side never hold more cores than the machine has: a tool asking
    for 2 of 2 cores while one is busy starts on the free one; one asking while none is
    free waits for a release."""
    import threading

    from common.cores import CorePool

    pool = CorePool(2)
    held, peak, got = [0], [0], {}
    lock = threading.Lock()
    release = threading.Event()

    def tool(name, n, hold_until):
        with pool.take(n) as k:
            with lock:
                got[name] = k
                held[0] += k
                peak[0] = max(peak[0], held[0])
            hold_until.wait(5)
            with lock:
                held[0] -= k

    dem = threading.Thread(target=tool, args=("dem", 1, release))
    dem.start()
    while pool.free != 1:
        time.sleep(0.01)
    fem = threading.Thread(target=tool, args=("fem", 2, release))
    fem.start()
    while pool.free != 0:
        time.sleep(0.01)
    at_once = threading.Event()
    at_once.set()
    late = threading.Thread(target=tool, args=("late", 2, at_once))
    late.start()
    time.sleep(0.2)
    assert "late" not in got          # no core free: it waits
    release.set()
    for t in (dem, fem, late):
        t.join(10)
    assert got["dem"] == 1 and got["fem"] == 1   # the FEM got the one free core
    # the waiting tool starts on the first core freed (1 or 2, by which release it saw)
    assert got["late"] >= 1 and peak[0] == 2 and pool.free == 2
    with pool.take(2) as k:                       # an idle pool hands out all it has
        assert k == 2

    # a tool whose rank count is part of its result (LAMMPS) waits for all it asks for
    release.clear()
    dem = threading.Thread(target=tool, args=("dem", 1, release))
    dem.start()
    while pool.free != 1:
        time.sleep(0.01)

    def lammps():
        with pool.take(2, exact=True) as k:
            got["lammps"] = k

    t = threading.Thread(target=lammps)
    t.start()
    time.sleep(0.2)
    assert "lammps" not in got        # one core free, two asked: it waits
    release.set()
    for th in (dem, t):
        th.join(10)
    assert got["lammps"] == 2 and pool.free == 2
