"""`python -m workflows run paper [--quick|--size S] [--out DIR] [--force STAGE]
[--set STAGE.KEY=VALUE]`,
`python -m workflows list`, `python -m workflows status [--out DIR]`,
`python -m workflows sweep PARAM --values A,B [--size S] [--out DIR] [-n 2]`."""

from __future__ import annotations

import argparse
import signal
import sys
import tomllib
from pathlib import Path

from common.config import ConfigError, cli_main
from common.outdir import check_writable

from .paper import SIZES, WORKFLOWS
from .stages import StageFailed, run_stages, status


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m workflows", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a named workflow (stages cached by config hash)")
    r.add_argument("workflow", help="|".join(WORKFLOWS))
    r.add_argument("--quick", action="store_true", help="same as --size quick")
    r.add_argument("--size", default=None, help="tiny | quick | full (default full)")
    r.add_argument("--out", default=None, help="output directory (default results/<wf>-<size>)")
    r.add_argument("--force", action="append", default=[], metavar="STAGE",
                   help="rerun this stage (and what depends on it) even if cached")
    r.add_argument("-j", "--jobs", type=int, default=2,
                   help="stages run concurrently when their inputs are ready (default 2)")
    _add_set(r)
    sub.add_parser("list", help="named workflows and their stages")
    s = sub.add_parser("status", help="which stages of a run directory are cached")
    s.add_argument("workflow", nargs="?", default="paper")
    s.add_argument("--quick", action="store_true")
    s.add_argument("--size", default=None)
    s.add_argument("--out", default=None)
    _add_set(s)
    w = sub.add_parser("sweep", help="independent cases in parallel (mpirun, mpi4py.futures)")
    w.add_argument("param", help="pressure | polydispersity | rev_size")
    w.add_argument("--values", required=True, help="comma-separated values")
    w.add_argument("--size", default="quick")
    w.add_argument("--out", default=None)
    w.add_argument("-n", type=int, default=2, help="MPI workers (default 2)")
    return p


def _interrupt(signum, _frame):
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _add_set(p):
    p.add_argument("--set", action="append", default=[], metavar="STAGE.KEY=VALUE",
                   help="override a stage's config (VALUE in TOML syntax, else a string), "
                        "e.g. calibrate.internal_length=grain_diameter; repeatable")


def parse_sets(items: list[str]) -> dict:
    """`--set a.b.c=v` items -> {"a": {"b": {"c": v}}} (v parsed as a TOML value)."""
    out: dict = {}
    for item in items:
        key, eq, text = item.partition("=")
        parts = key.strip().split(".")
        if not eq or len(parts) < 2 or not all(parts):
            raise ConfigError("--set", item, "STAGE.KEY=VALUE (e.g. calibrate.min_h=0.4)")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def _size(a) -> str:
    size = a.size or ("quick" if a.quick else "full")
    if size not in SIZES:
        raise ConfigError("--size", size, ", ".join(SIZES))
    if a.quick and a.size not in (None, "quick"):
        raise ConfigError("--size", a.size, "nothing or quick together with --quick")
    return size


def _workflow(name: str):
    if name not in WORKFLOWS:
        raise ConfigError("workflow", name, ", ".join(WORKFLOWS))
    return WORKFLOWS[name]


def _out(a, name, size) -> Path:
    return Path(a.out) if a.out else Path("results") / f"{name}-{size}"


@cli_main
def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    if a.cmd == "list":
        for name, fn in WORKFLOWS.items():
            print(f"{name}:")
            for st in fn("quick"):
                deps = f"  (needs {', '.join(st.deps)})" if st.deps else ""
                print(f"  {st.name:<13} {st.doc}{deps}")
        return 0
    if a.cmd == "sweep":
        from .sweep import launch
        try:
            values = [float(v) for v in a.values.split(",") if v]
        except ValueError as err:
            raise ConfigError("--values", a.values, "comma-separated numbers") from err
        out = Path(a.out) if a.out else Path("results") / f"sweep-{a.param}-{a.size}"
        print(launch(a.param, values, a.size, out, a.n))
        return 0
    size = _size(a)
    stages = _workflow(a.workflow)(size, parse_sets(a.set) or None)
    out = _out(a, a.workflow, size)
    if a.cmd == "status":
        rows = status(stages, out)
        for r in rows:
            w = f"{r['wall_s']:.1f} s" if r["wall_s"] is not None else ""
            print(f"{r['stage']:<13} {r['state']:<12} {r['key']}  {w}")
        return 0
    if not 1 <= a.jobs <= 16:
        raise ConfigError("--jobs", a.jobs, "an integer in [1, 16]")
    check_writable(out, "--out")
    # SIGTERM (a batch system, `kill`) ends the workflow as Ctrl-C does: the running tools
    # are terminated first (they checkpoint), and a rerun continues
    old = signal.signal(signal.SIGTERM, _interrupt)
    try:
        recs = run_stages(stages, out, force=a.force, jobs=a.jobs)
    except StageFailed as err:
        print(f"error: {err}\n(completed stages are cached; fix and rerun the same command)",
              file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print(f"workflow: interrupted; completed stages are cached, rerun the same command "
              f"to continue ({out})", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, old)
    total = sum(r["wall_s"] for r in recs.values())
    print(f"workflow {a.workflow} ({size}): {len(recs)} stages, {total:.0f} s of stage time; "
          f"report: {out / 'report.html'}")
    return 0
