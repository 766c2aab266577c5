"""Stage graph runner with caching by config hash and resume (docs/design.md §8).

A workflow is an ordered list of `Stage`s. Each stage runs in its own directory OUT/<name>/
and, when it succeeds, writes OUT/<name>/stage.json (atomically) with its key, config, input
keys, wall time and a JSON summary (including the output files it promises). The key is
`config_hash(name, config, {dep: key of dep}, source_hash(code))`, `code` being the source
paths whose modules compute the stage's files (e.g. `dem/` and `common/` for a DEM run): a
changed config, a changed source file of the stage's tool (committed or not: the files on
disk are hashed, not `git describe`) or a changed upstream stage invalidates everything
downstream and nothing else.

- cached: stage.json exists, its key equals the current key and its files exist -> skipped;
- interrupted: the directory exists without stage.json -> the stage runs again (stage
  functions may continue partial work themselves, e.g. the DEM resumes from its checkpoint);
- `force`: the named stages run even if cached (their downstream stages then run too, since
  their input record is rewritten - keys are unchanged for deterministic stages, but a forced
  run of stage X also reruns the stages that read X's files, to keep them consistent).

The workflow folder is locked for the run (common.outdir.hold: a second workflow on it is
refused, exit 2). A stage starts only when no process of an earlier, killed workflow still
holds its folder (its tools end with the workflow, common.lifeline, after a checkpoint).
When the workflow is interrupted (Ctrl-C, SIGTERM) its running tools are terminated first.
"""

from __future__ import annotations

import hashlib
import json
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from common import lifeline
from common.config import config_hash
from common.h5meta import atomic_write_text, code_version
from common.outdir import held_locks, hold, wait_free

RECORD = "stage.json"
ROOT = Path(__file__).resolve().parent.parent
EARLIER_RUN_WAIT_S = lifeline.GRACE_S + 30   # an orphaned tool's checkpoint and exit

# In-process work of stages (reading/writing HDF5 through h5py) is serialised: HDF5 refused
# concurrent opens from two threads of one process (file locking), measured here. Only the
# subprocess parts of stages (the DEM, homogenisation and FEM runs) overlap.
IN_PROCESS = threading.Lock()


@dataclass
class Stage:
    name: str
    fn: Callable[[StageContext], dict]
    config: dict
    deps: tuple[str, ...] = ()
    doc: str = ""
    code: tuple[str, ...] = ()       # source files/packages (relative to the repo root)


@dataclass
class StageContext:
    name: str
    dir: Path
    config: dict
    inputs: dict[str, dict]          # dep name -> its stage record (dir, summary, ...)
    workflow_out: Path
    log: Callable[[str], None] = print
    jobs: int = 1                    # stages run concurrently (run_stages' `jobs`)

    def input_dir(self, dep: str) -> Path:
        return Path(self.inputs[dep]["dir"])

    def input_file(self, dep: str, key: str) -> Path:
        return Path(self.inputs[dep]["dir"]) / self.inputs[dep]["summary"]["files"][key]


@dataclass
class StageFailed(RuntimeError):
    stage: str
    message: str
    completed: list[str] = field(default_factory=list)

    def __str__(self):
        return f"stage {self.stage!r} failed: {self.message}"


def source_hash(paths, root: Path = ROOT) -> str:
    """Hash of the contents of every `*.py` file under `paths` (files or directories,
    relative to `root`), in sorted path order: the code version of a stage. Editing a
    comment counts too (conservative: a rerun too many, never a stale result)."""
    h = hashlib.sha256()
    for p in sorted(paths):
        base = Path(root) / p
        files = [base] if base.is_file() else sorted(base.rglob("*.py"))
        if not files or not base.exists():
            raise FileNotFoundError(f"stage source {p!r} not found under {root}")
        for f in files:
            h.update(str(f.relative_to(root) if f.is_relative_to(root) else f).encode())
            h.update(b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def stage_key(stage: Stage, dep_keys: dict[str, str], code: dict | None = None) -> str:
    """`code`: path tuple -> source_hash memo of one runner call (hashing once per call)."""
    parts = [stage.name, stage.config, dep_keys]
    if stage.code:
        memo = {} if code is None else code
        if stage.code not in memo:
            memo[stage.code] = source_hash(stage.code)
        parts.append(memo[stage.code])
    return config_hash(*parts)


def read_record(out: Path, name: str) -> dict | None:
    p = Path(out) / name / RECORD
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def record_valid(rec: dict | None, key: str) -> bool:
    if rec is None or rec.get("key") != key:
        return False
    d = Path(rec["dir"])
    return all((d / f).exists() for f in rec.get("summary", {}).get("files", {}).values())


def status(stages: list[Stage], out: Path) -> list[dict]:
    """Per stage: cached | stale (config or inputs changed) | stale-code (its own sources
    changed) | interrupted | missing."""
    keys: dict[str, str] = {}
    rows = []
    memo: dict = {}
    for st in stages:
        key = stage_key(st, {d: keys[d] for d in st.deps}, memo)
        keys[st.name] = key
        rec = read_record(out, st.name)
        if record_valid(rec, key):
            state = "cached"
        elif rec is not None:
            state = "stale"
            if st.code and rec.get("source_hash") not in (None, memo[st.code]):
                state = "stale-code"
        elif (Path(out) / st.name).exists():
            state = "interrupted"
        else:
            state = "missing"
        rows.append({"stage": st.name, "state": state, "key": key,
                     "wall_s": rec.get("wall_s") if rec else None,
                     "finished": rec.get("finished") if rec else None})
    return rows


def run_stages(stages: list[Stage], out: str | Path, force=(), jobs: int = 1,
               log: Callable[[str], None] | None = None) -> dict[str, dict]:
    """Run (or reuse) every stage; returns name -> record (in stage order).

    `jobs` > 1 runs stages whose inputs are ready concurrently (a thread per stage; the
    stages themselves are subprocesses), e.g. the three DEM runs of the paper workflow."""
    out = Path(out).resolve()     # the stage tools run with the repository as cwd
    names = [s.name for s in stages]
    for f in force:               # refused before anything (the lock) is written
        if f not in names:
            from common.config import ConfigError
            raise ConfigError("--force", f, "one of " + ", ".join(names))
    with hold(out, "--out"):
        return _run_stages(stages, out, force, jobs, log)


def _stage_folder_free(sdir: Path, log) -> None:
    """Wait for tools of an earlier (killed) workflow that still write the stage folder."""
    if held_locks(sdir):
        log(f"[workflow] {sdir.name}: waiting for an earlier run's process to release it")
        wait_free(sdir, EARLIER_RUN_WAIT_S)


def _run_stages(stages, out: Path, force, jobs, log) -> dict[str, dict]:
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    names = [s.name for s in stages]
    keys: dict[str, str] = {}
    todo: set[str] = set()
    records: dict[str, dict] = {}
    memo: dict = {}     # the sources are hashed once, before any stage runs
    for st in stages:
        keys[st.name] = key = stage_key(st, {d: keys[d] for d in st.deps}, memo)
        rec = read_record(out, st.name)
        if st.name in force or any(d in todo for d in st.deps) or not record_valid(rec, key):
            todo.add(st.name)
        else:
            log(f"[workflow] {st.name}: cached ({key})")
            records[st.name] = rec
    by_name = {s.name: s for s in stages}

    def execute(st: Stage) -> dict:
        # the key is taken again when the stage starts: a source edited while earlier stages
        # ran is the code this stage runs with (downstream keys follow through `records`)
        fresh = {st.code: source_hash(st.code)} if st.code else {}
        memo.update(fresh)
        key = stage_key(st, {d: records[d]["key"] for d in st.deps}, fresh)
        keys[st.name] = key
        sdir = out / st.name
        rec = read_record(out, st.name)
        if rec is not None:           # stale or forced: drop the old record, keep the dir
            (sdir / RECORD).unlink()
        state = "resuming" if sdir.exists() and rec is None else "running"
        sdir.mkdir(parents=True, exist_ok=True)
        _stage_folder_free(sdir, log)
        log(f"[workflow] {st.name}: {state} ({key})")
        ctx = StageContext(st.name, sdir, st.config, {d: records[d] for d in st.deps}, out, log,
                           jobs)
        t0 = time.perf_counter()
        try:
            summary = st.fn(ctx) or {}
        except KeyboardInterrupt:
            log(f"[workflow] {st.name}: interrupted; rerun the same command to resume")
            raise
        except Exception as err:  # noqa: BLE001 - reported with the stage name, then re-raised
            (sdir / "error.txt").write_text(traceback.format_exc())
            raise StageFailed(st.name, f"{type(err).__name__}: {err}", list(records)) from err
        wall = time.perf_counter() - t0
        summary.setdefault("files", {})
        rec = {"name": st.name, "key": key, "dir": str(sdir.resolve()), "config": st.config,
               "inputs": {d: records[d]["key"] for d in st.deps}, "wall_s": wall,
               "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
               "code_version": code_version(), "code": list(st.code),
               "source_hash": fresh.get(st.code), "summary": summary}
        atomic_write_text(sdir / RECORD, json.dumps(rec, indent=1, default=str))
        (sdir / "error.txt").unlink(missing_ok=True)
        log(f"[workflow] {st.name}: done in {wall:.1f} s")
        return rec

    pending = [n for n in names if n in todo]
    if jobs <= 1:
        for n in pending:
            records[n] = execute(by_name[n])
    else:
        from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
        running: dict = {}
        failure = None
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            try:
                while pending or running:
                    if failure is None:
                        for n in list(pending):
                            if len(running) < jobs and all(d in records
                                                           for d in by_name[n].deps):
                                pending.remove(n)
                                running[pool.submit(execute, by_name[n])] = n
                    if not running:
                        break
                    done, _ = wait(running, return_when=FIRST_COMPLETED)
                    for fut in done:
                        n = running.pop(fut)
                        try:
                            records[n] = fut.result()
                        except BaseException as err:  # noqa: BLE001 - re-raised below
                            failure = failure or err
            except BaseException:   # interrupted: end the tools before the pool waits
                lifeline.terminate_all()
                raise
        if failure is not None:
            raise failure
    return {n: records[n] for n in names if n in records}
