"""`kill -9` of a running workflow: its DEM tool does not outlive it (it checkpoints and
stops), and a rerun continues that checkpoint to the bits of an uninterrupted DEM run."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "dem"))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:    # a zombie is dead
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return True


@pytest.mark.slow
def test_kill_9_of_the_workflow_ends_its_tools_and_a_rerun_continues(tmp_path):
    from dem_helpers import same_bits

    from common.outdir import held_locks

    out = tmp_path / "wf"
    cmd = [sys.executable, "-m", "workflows", "run", "paper", "--size", "tiny", "--out",
           str(out), "-j", "1"]
    wf = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    dem_dir = out / "dem_mono2d"
    while not (dem_dir / "checkpoint.npz").is_file():     # the DEM tool is running
        assert wf.poll() is None
        time.sleep(0.05)
    pid = int(re.search(r"pid (\d+)", (dem_dir / ".lock").read_text()).group(1))
    assert pid != wf.pid and _alive(pid)
    wf.send_signal(signal.SIGKILL)
    wf.wait()
    end = time.monotonic() + 150     # its next history sample, at most GRACE_S
    while _alive(pid) and time.monotonic() < end:
        time.sleep(0.1)
    assert not _alive(pid), "the DEM tool outlived the killed workflow"
    assert held_locks(dem_dir) == []
    assert (dem_dir / "checkpoint.npz").is_file()       # it checkpointed on the way out
    assert subprocess.run(cmd, cwd=ROOT, capture_output=True).returncode == 0
    ref = tmp_path / "ref"
    subprocess.run([sys.executable, "-m", "dem", "run", str(dem_dir / "scene.toml"), "--out",
                    str(ref), "--no-progress"], cwd=ROOT, check=True, capture_output=True)
    same_bits(ref / "dem.h5", dem_dir / "dem.h5")
