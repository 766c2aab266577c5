"""`python -m workflows run paper [--quick|--size S] [--out DIR] [--force STAGE]
[--set STAGE.KEY=VALUE]`,
`python -m workflows list`, `python -m workflows status [--out DIR]`,
`python -m workflows sweep PARAM --values A,B [--size S] [--out DIR] [-n 2]`."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

from common.config import ConfigError, cli_main
from common.outdir import check_writable
from common.schema import MISSING, Param, Parser, Schema

from .paper import SIZES, WORKFLOWS
from .stages import StageFailed, run_stages, status
from .sweep import PARAMS

P = Param
_SET = ("override a stage's config (VALUE in TOML syntax, else a string), e.g. "
        "calibrate_mono2d.calibration.mesh.min_h=0.4; repeatable (docs/workflows.md)")
SCHEMA = Schema("workflows-cli", [
    P("run.workflow", MISSING, choices=tuple(WORKFLOWS), help="the workflow to run",
      metavar="WORKFLOW"),
    P("run.quick", False, help="same as --size quick", flag="--quick"),
    P("run.size", None, choices=SIZES, help="specimen and mesh sizes (default: full)",
      flag="--size"),
    P("run.out", None, help="output directory (default: results/WORKFLOW-SIZE)",
      flag="--out", metavar="DIR"),
    P("run.force", [], help="rerun this stage (and what depends on it) even if cached; "
      "repeatable", flag="--force", metavar="STAGE"),
    P("run.jobs", 2, help="stages run concurrently when their inputs are ready", lo=1, hi=16,
      integer=True, flag="-j,--jobs"),
    P("run.set", [], help=_SET, flag="--set", metavar="STAGE.KEY=VALUE"),
    P("status.workflow", "paper", choices=tuple(WORKFLOWS), help="the workflow",
      metavar="WORKFLOW"),
    P("status.quick", False, help="same as --size quick", flag="--quick"),
    P("status.size", None, choices=SIZES, help="(default: full)", flag="--size"),
    P("status.out", None, help="output directory (default: results/WORKFLOW-SIZE)",
      flag="--out", metavar="DIR"),
    P("status.set", [], help=_SET, flag="--set", metavar="STAGE.KEY=VALUE"),
    P("sweep.param", MISSING, choices=PARAMS, help="the swept parameter", metavar="PARAM"),
    P("sweep.values", MISSING, help="the values of the cases", flag="--values",
      allowed="comma-separated numbers"),
    P("sweep.size", "quick", choices=SIZES, help="specimen size of every case",
      flag="--size"),
    P("sweep.out", None, help="output directory (default: results/sweep-PARAM-SIZE)",
      flag="--out", metavar="DIR"),
    P("sweep.n", 2, help="MPI workers", lo=1, integer=True, flag="-n"),
], prog="python -m workflows")


def _parser() -> Parser:
    many = {"action": "append"}
    return SCHEMA.parser(
        "The paper's workflow (DEM -> homogenisation -> calibration -> micropolar FEM -> "
        "comparison -> report.html) as cached stages, and parameter sweeps.",
        ["python -m workflows run paper --quick",
         "python -m workflows run paper --size full --out results/paper-full -j 2",
         "python -m workflows run paper --quick --set calibrate_mono2d.calibration.mesh.min_h=0.4",
         "python -m workflows status --quick",
         "python -m workflows sweep pressure --values 10,20,40 --size quick -n 2"],
        "0 done, 2 invalid input (nothing run), 3 a stage failed (completed stages stay "
        "cached; rerun the same command), 130 interrupted (Ctrl-C or SIGTERM; rerun to "
        "continue)", "docs/workflows.md",
        {"run": "run a named workflow (stages cached by config hash)",
         "list": "named workflows and their stages",
         "status": "which stages of a run directory are cached",
         "sweep": "independent cases in parallel (mpirun, mpi4py.futures)"},
        extra={"run.force": many, "run.set": many, "status.workflow": {"nargs": "?"},
               "status.set": many, "sweep.values": {"required": True}})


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
    out = _out(a, a.workflow, size)
    stages = _workflow(a.workflow)(size, parse_sets(a.set) or None, out)
    if a.cmd == "status":
        rows = status(stages, out)
        for r in rows:
            w = f"{r['wall_s']:.1f} s" if r["wall_s"] is not None else ""
            print(f"{r['stage']:<13} {r['state']:<12} {r['key']}  {w}")
        return 0
    SCHEMA["run.jobs"].check_value(a.jobs, "--jobs")
    check_writable(out, "--out")
    # SIGTERM ends the workflow as Ctrl-C does (common.config.cli_main): the running
    # tools are terminated first (they checkpoint), and a rerun continues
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
    total = sum(r["wall_s"] for r in recs.values())
    print(f"workflow {a.workflow} ({size}): {len(recs)} stages, {total:.0f} s of stage time; "
          f"report: {out / 'report.html'}")
    return 0
