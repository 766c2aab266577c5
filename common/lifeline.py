"""Child processes that end with their parent.

A workflow runs each stage tool as a child process (`spawn`). The child gets its own
process group, so that `terminate` reaches the tool and anything it started, and the read
end of a pipe whose write end only the parent holds: when the parent dies, even by
`kill -9`, the kernel closes the write end, the child's `watch_parent` thread reads EOF and
sends its own process SIGTERM (the DEM then checkpoints at its next history sample and
stops), then SIGKILL after GRACE_S seconds. A pipe works wherever the parent's death
closes its descriptors, which is everywhere, where a parent-death signal (prctl) is Linux
only and fires on the end of the spawning thread rather than of the process.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time

ENV = "GRANULAR_LIFELINE_FD"
GRACE_S = 120.0      # after the parent's death: SIGTERM, then SIGKILL this much later

_children: dict[int, tuple[subprocess.Popen, int]] = {}   # pid -> (process, write fd)
_lock = threading.Lock()


def spawn(cmd: list[str], env: dict | None = None, **popen_kw) -> subprocess.Popen:
    """subprocess.Popen(cmd) in a new process group, tied to this process's life."""
    r, w = os.pipe()            # both ends close-on-exec; only r is passed to the child
    env = dict(os.environ if env is None else env)
    env[ENV] = str(r)
    try:
        p = subprocess.Popen(cmd, env=env, pass_fds=(r,), process_group=0, **popen_kw)
    except BaseException:
        os.close(w)
        raise
    finally:
        os.close(r)
    with _lock:
        _children[p.pid] = (p, w)
    return p


def wait(p: subprocess.Popen) -> int:
    """Wait for a spawned child; on any interruption (Ctrl-C, SIGTERM turned into an
    exception) terminate it first. Returns its exit status."""
    try:
        return p.wait()
    except BaseException:
        terminate(p)
        raise
    finally:
        _forget(p)


def _forget(p: subprocess.Popen) -> None:
    with _lock:
        entry = _children.pop(p.pid, None)
    if entry is not None:
        os.close(entry[1])


def terminate(p: subprocess.Popen, grace_s: float = GRACE_S) -> None:
    """SIGTERM to the child's process group, SIGKILL after grace_s if it still runs."""
    if p.poll() is not None:
        return
    _signal_group(p, signal.SIGTERM)
    try:
        p.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        _signal_group(p, signal.SIGKILL)
        p.wait()


def terminate_all(grace_s: float = GRACE_S) -> None:
    """terminate() every live child of this process (all at once, then wait)."""
    with _lock:
        procs = [p for p, _ in _children.values()]
    for p in procs:
        if p.poll() is None:
            _signal_group(p, signal.SIGTERM)
    for p in procs:
        terminate(p, grace_s)
        _forget(p)


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        pass


def watch_parent() -> None:
    """In a child started by `spawn`: end this process when the parent dies. No-op in a
    process not started that way."""
    fd = os.environ.pop(ENV, None)
    if fd is None:
        return
    try:
        fd = int(fd)
        os.set_inheritable(fd, False)   # not passed on to our own children
    except (ValueError, OSError):
        return

    def _watch():
        try:
            while os.read(fd, 1):
                pass
        except OSError:
            pass
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(GRACE_S)
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=_watch, name="lifeline", daemon=True).start()
