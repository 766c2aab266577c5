"""The `paper` workflow: every stage of Bidier & Ehlers, from packings to Fig. 6.

Stages (OUT/<stage>/, cached by config hash, see stages.py):

| stage        | what                                                   | tool                      |
|--------------|--------------------------------------------------------|---------------------------|
| dem_mono2d   | 2-d monodisperse biaxial test (Fig. 1)                 | `python -m dem run`       |
| dem_poly2d   | 2-d polydisperse (inflation) biaxial test (Figs. 2, 3) | `python -m dem run`       |
| dem_mono3d   | 3-d monodisperse plane-strain check                    | `python -m dem run`       |
| homog_mono2d | homogenised fields of the last 2-d mono frame (Fig. 5) | `python -m homogenisation`|
| homog_poly2d | the same for the polydisperse run                      | `python -m homogenisation`|
| calibrate    | FEM material from the DEM curves, l from its band      | calibrate.py              |
| fem          | micropolar biaxial test with that material             | `python -m micropolar_fem`|
| compare      | bands, cuts, agreement metrics, Fig. 6                 | `comparison.compare`      |
| report       | figures + tables -> OUT/report.html                    | report.py                 |

Every tool runs as a subprocess of the venv's Python (its own memory, its own CLI
validation); a DEM stage that finds its checkpoint from an interrupted run resumes it.
Sizes: `quick` (the scenes' [quick] tables, minutes on 2 cores), `full` (the paper's sizes),
`tiny` (seconds; for the end-to-end test).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

from common.config import ConfigError, deep_merge
from common.h5meta import atomic_write_text

from .calibrate import CALIBRATION_DEFAULTS, validate_calibration
from .stages import IN_PROCESS, Stage, StageContext
from .tomlw import dumps as toml_dumps

ROOT = Path(__file__).resolve().parent.parent
DEM_SCENES = ROOT / "dem" / "scenes"

SIZES = ("tiny", "quick", "full")
EXIT_PAUSED = 4     # a tool stopped by SIGTERM after a checkpoint (dem, micropolar_fem)

# DEM scene overrides per size (merged on the built-in scene; quick = the scene's [quick])
DEM_TINY = {
    "biaxial-2d-mono": {"packing": {"nx": 10, "ny": 20}, "loading": {"final_strain": 0.01},
                        "output": {"n_frames": 3, "progress": False}},
    "biaxial-2d-poly": {"packing": {"n_particles": 150, "max_cycles": 40},
                        "specimen": {"width": 10.0, "height": 20.0},
                        # half the strain: its small grains cut dt by 3 (test time)
                        "loading": {"final_strain": 0.005},
                        "output": {"n_frames": 3, "progress": False}},
    "biaxial-3d-mono": {"packing": {"nx": 5, "ny": 10, "nz": 2},
                        "loading": {"final_strain": 0.005},
                        "output": {"n_frames": 2, "progress": False}},
}
FEM_SIZE = {
    "tiny": {"geometry": {"h": 2.5}, "loading": {"n_steps": 6},
             "output": {"every": 2, "grid_spacing": 1.0}},
    "quick": {"output": {"grid_spacing": 0.5}},
    "full": {"loading": {"n_steps": 80},
             "output": {"every": 4, "grid_spacing": 0.5}},
}
# The sources whose code computes each stage's files (cache key, stages.source_hash); the
# workflow's own glue (this module) is not part of them, so editing a report caption does
# not rerun an hour of DEM.
CODE = {
    "dem": ("dem", "common"),
    "homog": ("homogenisation", "workflows/calibrate.py", "common"),  # + reference frame rule
    "calibrate": ("workflows/calibrate.py", "micropolar_fem", "comparison", "common"),
    "fem": ("micropolar_fem", "common"),
    "compare": ("comparison", "common"),
    "report": ("workflows/report.py", "workflows/figures.py", "workflows/calibrate.py",
               "comparison", "dem/plot.py", "homogenisation/plot.py", "micropolar_fem/plot.py",
               "common"),
}
HOMOG = {size: {"rev_size": 1.0, "frames": "last", "reference": "consolidated"}
         for size in SIZES}


def dem_scene(name: str, size: str, overrides: dict | None = None) -> dict:
    """The fully resolved scene dict: DEM defaults + built-in TOML (+ its [quick] table for
    quick/tiny) + size overrides + user overrides, each merged by common.config.deep_merge
    (an unknown key, e.g. a typo in a sweep override, is a ConfigError before any run);
    written as the stage's scene.toml."""
    from dem.config import DEFAULTS

    with (DEM_SCENES / f"{name}.toml").open("rb") as f:
        scene = tomllib.load(f)
    quick = scene.pop("quick", {})
    scene = deep_merge(DEFAULTS, scene)
    if size in ("quick", "tiny"):
        scene = deep_merge(scene, quick, "quick.")
    if size == "tiny":
        scene = deep_merge(scene, DEM_TINY[name])
    if overrides:
        scene = deep_merge(scene, overrides)
    return scene


# ---------------------------------------------------------------- subprocess helper


def run_tool(ctx: StageContext, args: list[str], log_name: str = "log.txt",
             ok_codes=(0,)) -> int:
    """`python -m ...` in the repository root; output to the stage's log; raise on failure.
    The tool runs in its own process group and ends with the workflow (common.lifeline);
    a tool stopped by the workflow's own termination (exit 4 after a checkpoint, or a
    signal) raises KeyboardInterrupt: the stage is interrupted, not failed."""
    from common import lifeline

    env = dict(os.environ)
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    if ctx.jobs > 1:   # concurrent stages: one Numba thread each, not a pool per stage
        env["NUMBA_NUM_THREADS"] = "1"
    log = ctx.dir / log_name
    cmd = [sys.executable, "-m", *args]
    ctx.log(f"[workflow] {ctx.name}: {' '.join(cmd[2:])}")
    with log.open("a") as fh:
        fh.write("$ " + " ".join(cmd) + "\n")
        fh.flush()
        code = lifeline.wait(lifeline.spawn(cmd, cwd=ROOT, env=env, stdout=fh,
                                            stderr=subprocess.STDOUT))
    if code not in ok_codes and (code == EXIT_PAUSED or code < 0):
        raise KeyboardInterrupt(f"`{' '.join(cmd[2:])}` stopped ({code})")
    if code not in ok_codes:
        tail = "".join(log.read_text().splitlines(keepends=True)[-15:])
        raise RuntimeError(f"`{' '.join(cmd[2:])}` exited with {code}; log "
                           f"{log}:\n{tail}")
    return code


# ---------------------------------------------------------------- stage functions


def stage_dem(ctx: StageContext) -> dict:
    """One DEM biaxial test; continues its checkpoint after an interruption (`dem run
    --resume`, when the checkpoint is of this scene: dem.checkpoint.run_hash). A run the
    DEM stopped with a diagnosis (exit 3: divergence, membrane failure; dem.h5 keeps the
    frames so far and says `status = "diverged: ..."`) is a result, not a crash: the stage
    records it (`completed: false`, `stopped`) and the report shows what there is; a rerun
    of the same scene keeps it (the DEM is deterministic, it would stop again)."""
    from dem.checkpoint import checkpoint_hash, run_hash
    from dem.config import load_config

    d = ctx.dir
    scene_toml = d / "scene.toml"
    scene = toml_dumps(ctx.config["scene"])
    if not (scene_toml.is_file() and scene_toml.read_text() == scene):
        atomic_write_text(scene_toml, scene)
    want = run_hash(load_config(scene_toml))
    status, made_by = _dem_status(d / "dem.h5")
    if made_by == want and status is not None and status.startswith("diverged"):
        ctx.log(f"[workflow] {ctx.name}: keeping the stopped run of this scene ({status})")
    else:   # a checkpoint of another scene is not resumed: `dem run` starts afresh
        resume = ["--resume"] if checkpoint_hash(d) == want else []
        run_tool(ctx, ["dem", "run", str(scene_toml), "--out", str(d), "--no-progress",
                       *resume], ok_codes=(0, 3))
        status, made_by = _dem_status(d / "dem.h5")
    if status is None or made_by != want:
        raise RuntimeError(f"the DEM wrote no dem.h5 of this scene in {d}")
    from .figures import dem_summary
    with IN_PROCESS:
        try:
            summary = dem_summary(d / "dem.h5")
        except Exception as err:  # noqa: BLE001 - e.g. a run stopped before shearing
            summary = {"summary_error": f"{type(err).__name__}: {err}"}
    out = {"files": {"dem_h5": "dem.h5", "scene": "scene.toml"}, **summary,
           "completed": status == "complete"}
    if status != "complete":
        out["stopped"] = status
    return out


def _dem_status(path: Path) -> tuple[str | None, str | None]:
    """dem.h5's `status` ("complete", "diverged: ...") and `config_hash` attributes; Nones
    without a readable file."""
    if not path.is_file():
        return None, None
    import h5py
    try:
        with IN_PROCESS, h5py.File(path, "r") as f:
            return str(f.attrs.get("status", "complete")), f.attrs.get("config_hash")
    except OSError:
        return None, None


def stage_homog(ctx: StageContext) -> dict:
    """u, φ (hence ε, κ) measured from the consolidated frame (reference "consolidated": the
    first frame whose stage is "shearing"; frame 0 is the as-packed state)."""
    c = ctx.config
    src = ctx.input_file(c["dem"], "dem_h5")
    ref = str(c.get("reference", "consolidated"))
    if ref == "consolidated":
        from .calibrate import consolidated_frame
        with IN_PROCESS:
            ref = str(consolidated_frame(src))
    run_tool(ctx, ["homogenisation", "run", str(src), "--rev-size", str(c["rev_size"]),
                   "--frames", str(c["frames"]), "--reference", ref,
                   "--out", str(ctx.dir / "homog.h5"), "--quiet"])
    return {"files": {"homog_h5": "homog.h5"}, "reference": ref}


def stage_calibrate(ctx: StageContext) -> dict:
    """The FEM config from the 2-d mono DEM: material from its curves, internal length from
    its homogenised band's width (calibrate.py)."""
    from .calibrate import calibrate_fem
    dem_h5 = ctx.input_file("dem_mono2d", "dem_h5")
    homog_h5 = ctx.input_file("homog_mono2d", "homog_h5")
    with IN_PROCESS:
        fem_cfg, report = calibrate_fem(dem_h5, ctx.config, homog_h5)
    (ctx.dir / "fem.toml").write_text(toml_dumps(fem_cfg))
    (ctx.dir / "calibration.json").write_text(json.dumps(report, indent=1, default=float))
    return {"files": {"fem_toml": "fem.toml", "calibration": "calibration.json"},
            "calibration": report}


def stage_fem(ctx: StageContext) -> dict:
    cfg_path = ctx.input_file("calibrate", "fem_toml")
    args = ["micropolar_fem", "run", "biaxial", "--config", str(cfg_path), "--out",
            str(ctx.dir), "--quiet"]
    if ctx.config.get("quick"):
        args.insert(3, "--quick")
    # exit 3: the FEM stopped (Newton failure after cutbacks) and kept the steps so far
    code = run_tool(ctx, args, ok_codes=(0, 3))
    if not (ctx.dir / "fem.h5").is_file():
        raise RuntimeError(f"micropolar_fem exited with {code} and wrote no fem.h5")
    return {"files": {"fem_h5": "fem.h5"}, "completed": code == 0}


def stage_compare(ctx: StageContext) -> dict:
    from comparison import compare
    homog = ctx.input_file("homog_mono2d", "homog_h5")
    fem = ctx.input_file("fem", "fem_h5")
    with IN_PROCESS:
        res = compare(homog, fem, out=ctx.dir, **ctx.config)
    files = {"metrics": "metrics.json", "figure": "cmp_fig6.png", "profiles": "profiles.h5"}
    if "figure_normal" in res:
        files["figure_normal"] = "cmp_fig6_normal.png"
    return {"files": files, "band_agreement": res["band_agreement"],
            "patterns": {m: (res[m]["pattern"] or {}).get("kind") for m in ("dem", "fem")}}


def stage_report(ctx: StageContext) -> dict:
    from .report import write_report
    with IN_PROCESS:
        path = write_report(ctx.workflow_out, ctx.inputs, ctx.dir, ctx.config)
    return {"files": {"report": os.path.relpath(path, ctx.dir)}}


# ---------------------------------------------------------------- the workflow


def paper_stages(size: str = "quick", overrides: dict | None = None) -> list[Stage]:
    """The stage list; `overrides` maps a stage name to a config update (or, with key
    'fn', a replacement stage function - the tests' stand-ins)."""
    if size not in SIZES:
        from common.config import ConfigError
        raise ConfigError("size", size, ", ".join(SIZES))
    ov = overrides or {}
    fem_over = FEM_SIZE[size]
    stages = [
        Stage("dem_mono2d", stage_dem, {"scene": dem_scene("biaxial-2d-mono", size)},
              doc="2-d monodisperse biaxial test (Fig. 1)", code=CODE["dem"]),
        Stage("dem_poly2d", stage_dem, {"scene": dem_scene("biaxial-2d-poly", size)},
              doc="2-d polydisperse biaxial test (Figs. 2, 3)", code=CODE["dem"]),
        Stage("dem_mono3d", stage_dem, {"scene": dem_scene("biaxial-3d-mono", size)},
              doc="3-d monodisperse plane-strain check", code=CODE["dem"]),
        Stage("homog_mono2d", stage_homog, {"dem": "dem_mono2d", **HOMOG[size]},
              deps=("dem_mono2d",), doc="homogenised 2-d mono fields (Fig. 5)",
              code=CODE["homog"]),
        Stage("homog_poly2d", stage_homog, {"dem": "dem_poly2d", **HOMOG[size]},
              deps=("dem_poly2d",), doc="homogenised 2-d poly fields", code=CODE["homog"]),
        Stage("calibrate", stage_calibrate,
              {**CALIBRATION_DEFAULTS, "fem": fem_over, "quick": size != "full"},
              deps=("dem_mono2d", "homog_mono2d"),
              doc="Ehlers parameters from the DEM curves, l from its band width",
              code=CODE["calibrate"]),
        Stage("fem", stage_fem, {"quick": size != "full"}, deps=("calibrate",),
              doc="micropolar FEM biaxial test", code=CODE["fem"]),
        Stage("compare", stage_compare, {"cut": "horizontal", "seed": 0},
              deps=("homog_mono2d", "fem"), doc="bands, cut, metrics (Fig. 6)",
              code=CODE["compare"]),
        Stage("report", stage_report, {"size": size},
              deps=("dem_mono2d", "dem_poly2d", "dem_mono3d", "homog_mono2d",
                    "homog_poly2d", "calibrate", "fem", "compare"),
              doc="report.html", code=CODE["report"]),
    ]
    unknown = sorted(set(ov) - {st.name for st in stages})
    if unknown:
        from common.config import ConfigError
        raise ConfigError(unknown[0], ov[unknown[0]],
                          "a stage name: " + ", ".join(st.name for st in stages))
    for st in stages:
        o = ov.get(st.name)
        if not o:
            continue
        o = dict(o)
        if "fn" in o:
            st.fn = o.pop("fn")
        st.config = deep_merge(st.config, o, st.name + ".")
    validate_stage_configs(stages)
    return stages


def validate_stage_configs(stages: list[Stage]) -> None:
    """Every stage's config checked before any stage runs (ConfigError names the stage
    and the field): the DEM scenes, the homogenisation options, the calibration with its
    FEM overrides, the comparison's cut."""
    from comparison.cuts import parse_cut
    from dem.config import validate as validate_scene
    from micropolar_fem.config import build_config

    for st in stages:
        c = st.config
        try:
            if st.fn is stage_dem and "scene" in c:
                validate_scene(c["scene"])
            elif st.fn is stage_homog:
                _validate_homog(c)
            elif st.name == "calibrate":
                validate_calibration(c)
                build_config(c.get("fem") or None, quick=bool(c.get("quick")))
            elif st.fn is stage_compare and "cut" in c:
                parse_cut(str(c["cut"]))
        except ConfigError as err:
            field = err.field
            if st.fn is stage_dem:
                field = f"{st.name}.scene.{field}"
            elif st.name == "calibrate" and not field.startswith("calibrate."):
                field = f"calibrate.fem.{field}"
            elif not field.startswith(st.name + "."):
                field = f"{st.name}.{field}"
            raise ConfigError(field, err.value, err.allowed) from err


def _validate_homog(c: dict) -> None:
    from common.config import check_choice, check_number

    check_number(c, "rev_size", lo=0.5)
    if "volume" in c:
        check_choice(c, "volume", ["polygon", "tessellation"])
    ref = c.get("reference", "consolidated")
    if ref not in ("consolidated", "first", "previous", "x0") and not str(ref).isdigit():
        raise ConfigError("reference", ref, "consolidated, first, previous, x0 or a frame")



WORKFLOWS = {"paper": paper_stages}
