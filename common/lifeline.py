"""Child processes that end with their parent.

A workflow runs each stage tool as a child process (`spawn`). The child gets its own
process group, so that `terminate` reaches the tool and anything it started (and, on Linux,
its descendants that left the group: MPICH's mpirun puts every rank in a group of its own,
so a signal to mpirun's group alone would leave the ranks running), and the read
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
    """SIGTERM to the child's process tree, SIGKILL after grace_s to whatever still runs."""
    if p.poll() is None:
        _end_trees({p.pid: (p, _signal_tree(p, signal.SIGTERM))}, grace_s)


def terminate_all(grace_s: float = GRACE_S) -> None:
    """terminate() every live child of this process (all at once, then wait)."""
    with _lock:
        procs = [p for p, _ in _children.values()]
    _end_trees({p.pid: (p, _signal_tree(p, signal.SIGTERM)) for p in procs
                if p.poll() is None}, grace_s)
    for p in procs:
        _forget(p)


def _end_trees(trees: dict, grace_s: float) -> None:
    """Wait up to grace_s for the signalled children and their descendants (MPI ranks that
    write a checkpoint after mpirun has gone), then SIGKILL what is left."""
    deadline = time.monotonic() + grace_s

    def alive(p, tree):
        return p.poll() is None or any(_start_time(pid) == t for pid, t in tree)

    while any(alive(p, tree) for p, tree in trees.values()) and time.monotonic() < deadline:
        time.sleep(0.1)
    for p, tree in trees.values():
        if alive(p, tree):
            _signal_tree(p, signal.SIGKILL, tree)
        p.wait()


def _signal_tree(p: subprocess.Popen, sig: int, known: set | None = None) -> set:
    """Send sig to p's process group and to every descendant of p: those seen now and the
    `known` ones from an earlier call, which an exited parent has orphaned. Returns the
    descendants, each as (pid, start time) so that a reused pid is never hit."""
    tree = set(known or ()) | _descendants(p.pid)
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        pass
    for pid, started in tree:
        if _start_time(pid) == started:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
    return tree


def _stat(pid) -> list[bytes] | None:
    """The fields of /proc/PID/stat after the command name (state, ppid, ...); None when
    the process is gone or there is no /proc."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rpartition(b")")[2].split()
    except OSError:
        return None


def _start_time(pid: int, fields: list[bytes] | None = None) -> int | None:
    """The process's start time in clock ticks (field 22 of /proc/PID/stat); None when
    it is gone (or a zombie) or there is no /proc."""
    fields = _stat(pid) if fields is None else fields
    return None if fields is None or fields[0] == b"Z" else int(fields[19])


def _descendants(root: int) -> set:
    """{(pid, start time)} of every live descendant of root, from /proc (empty elsewhere)."""
    try:
        entries = [int(n) for n in os.listdir("/proc") if n.isdigit()]
    except OSError:
        return set()
    children: dict[int, list[tuple[int, int | None]]] = {}
    for pid in entries:
        if (fields := _stat(pid)) is not None:
            children.setdefault(int(fields[1]), []).append((pid, _start_time(pid, fields)))
    out, todo = set(), list(children.get(root, ()))
    while todo:
        pid, started = todo.pop()
        if started is not None:
            out.add((pid, started))
        todo.extend(children.get(pid, ()))
    return out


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
