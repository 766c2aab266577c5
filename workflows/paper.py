"""The `paper` workflow: every stage of Bidier & Ehlers, from packings to Fig. 6, and a
verdict on where the micropolar continuum reproduces the granular assembly.

Stages (OUT/<stage>/, cached by config hash, see stages.py); RUN is mono2d and poly2d:

| stage            | what                                                    | tool                      |
|------------------|---------------------------------------------------------|---------------------------|
| dem_RUN          | 2-d mono (Fig. 1) / poly (Figs. 2, 3) biaxial test      | `python -m dem run`       |
| dem_mono3d       | 3-d monodisperse plane-strain check                     | `python -m dem run`       |
| locate_RUN       | band onset, collapse, the compared frame                | calibration.locate        |
| homog_RUN        | homogenised compared frame, REV 1 d (Fig. 5)            | `python -m homogenisation`|
| homog3_RUN       | the same at the moduli REV (3 d)                        | `python -m homogenisation`|
| calibrate_RUN    | material at onset, μc and B, l by FEM reruns            | calibration.calibrate     |
| compare_RUN      | bands, cuts, agreement metrics (Fig. 6)                 | comparison.compare        |
| revstudy_mono2d  | moduli and correlations against the REV size (1-5 d)    | calibration.rev_study     |
| verdict          | verdict.json at the output root                         | verdict.py                |
| report           | figures + tables -> OUT/report.html                     | report.py                 |

Every tool runs as a subprocess of the venv's Python or in-process through its API; a DEM
stage that finds its checkpoint from an interrupted run resumes it, a calibration reuses its
finished FEM runs. Sizes: `quick` (the scenes' [quick] tables, minutes on 2 cores), `full`
(the paper's sizes; its calibration starts from the quick result when OUT/../paper-quick
holds one), `tiny` (seconds; for the end-to-end test).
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
from common.tomlw import dumps as toml_dumps

from .stages import IN_PROCESS, Stage, StageContext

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
# The calibration's options per size (calibration.DEFAULTS merged under them): the FEM's
# steps and sampling grid, the loop's iteration cap, the element size floor.
CALIBRATE_SIZE = {
    "tiny": {"internal_length": {"max_iter": 2},
             "mesh": {"min_h": 2.0, "max_h": 2.5},
             "fem": {"n_steps": 6, "grid_spacing": 1.0}},
    "quick": {"internal_length": {"max_iter": 4},
              "fem": {"n_steps": 20, "grid_spacing": 0.5}},
    "full": {"internal_length": {"max_iter": 4},
             "fem": {"n_steps": 40, "grid_spacing": 0.5, "ranks": os.cpu_count() or 1}},
}
RUNS = {"mono2d": "biaxial-2d-mono", "poly2d": "biaxial-2d-poly"}
# The sources whose code computes each stage's files (cache key, stages.source_hash); the
# workflow's own glue (this module) is not part of them, so editing a report caption does
# not rerun an hour of DEM.
CODE = {
    "dem": ("dem", "common"),
    "locate": ("calibration", "homogenisation", "common"),
    "homog": ("homogenisation", "common"),
    "calibrate": ("calibration", "micropolar_fem", "comparison", "homogenisation", "common"),
    "compare": ("comparison", "common"),
    "revstudy": ("calibration", "comparison", "homogenisation", "common"),
    "verdict": ("workflows/verdict.py", "comparison", "common"),
    "report": ("workflows/report.py", "workflows/figures.py", "workflows/verdict.py",
               "comparison", "dem/plot.py", "homogenisation/plot.py", "micropolar_fem/plot.py",
               "common"),
}
HOMOG_REV = {"homog": 1.0, "homog3": 3.0}     # REV sizes in mean diameters (paper: one)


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
             ok_codes=(0,), ranks: int = 1) -> int:
    """`python -m ...` in the repository root (under the venv's `mpirun -n ranks` when
    ranks > 1, once common.cores has that many free); output to the stage's log; raise on
    failure. The tool runs in its own process group and ends with the workflow
    (common.lifeline: every rank inherits the lifeline); a tool stopped by the workflow's own termination (exit 4 after a
    checkpoint, or a signal) raises KeyboardInterrupt: the stage is interrupted, not
    failed."""
    from common import lifeline
    from common.cores import CORES

    env = dict(os.environ)
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    if ctx.jobs > 1:   # concurrent stages: one Numba thread each, not a pool per stage
        env["NUMBA_NUM_THREADS"] = "1"
    log = ctx.dir / log_name
    shown = " ".join(args)
    ctx.log(f"[workflow] {ctx.name}: {shown}")
    with CORES.take(ranks, exact=True) as n, log.open("a") as fh:
        mpi = [str(Path(sys.executable).parent / "mpirun"), "-n", str(n)] if n > 1 else []
        cmd = [*mpi, sys.executable, "-m", *args]
        fh.write("$ " + " ".join(cmd) + "\n")
        fh.flush()
        code = lifeline.wait(lifeline.spawn(cmd, cwd=ROOT, env=env, stdout=fh,
                                            stderr=subprocess.STDOUT))
    if code not in ok_codes and (code == EXIT_PAUSED or code < 0):
        raise KeyboardInterrupt(f"`{shown}` stopped ({code})")
    if code not in ok_codes:
        tail = "".join(log.read_text().splitlines(keepends=True)[-15:])
        raise RuntimeError(f"`{shown}` exited with {code}; log "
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
        sc = ctx.config["scene"]   # engine = "lammps": its rank count from the scene
        ranks = sc["lammps"]["ranks"] if sc.get("engine") == "lammps" else 1
        run_tool(ctx, ["dem", "run", str(scene_toml), "--out", str(d), "--no-progress",
                       *resume], ok_codes=(0, 3), ranks=ranks)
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


def stage_locate(ctx: StageContext) -> dict:
    """Band onset, collapse and the compared frame (calibration.locate)."""
    from calibration import locate
    src = ctx.input_file(ctx.config["dem"], "dem_h5")
    with IN_PROCESS:
        loc = locate(src, ctx.config.get("calibration", {}))
    (ctx.dir / "located.json").write_text(json.dumps(loc, indent=1, default=float))
    return {"files": {"located": "located.json"},
            **{k: v for k, v in loc.items() if k != "concentration"}}


def stage_homog(ctx: StageContext) -> dict:
    """The compared frame homogenised at `rev_size` diameters; u, φ (hence ε, κ) measured
    from the consolidated frame (the first frame whose stage is "shearing"; frame 0 is the
    as-packed state)."""
    from common.demh5 import consolidated_frame
    c = ctx.config
    src = ctx.input_file(c["dem"], "dem_h5")
    frame = int(ctx.inputs[c["locate"]]["summary"]["compared_frame"])
    with IN_PROCESS:
        ref = str(consolidated_frame(src))
    run_tool(ctx, ["homogenisation", "run", str(src), "--rev-size", str(c["rev_size"]),
                   "--frames", str(frame), "--reference", ref,
                   "--out", str(ctx.dir / "homog.h5"), "--quiet"])
    return {"files": {"homog_h5": "homog.h5"}, "reference": ref, "frame": frame}


def stage_calibrate(ctx: StageContext) -> dict:
    """The FEM calibrated on one DEM run (calibration.calibrate): its FEM runs are the
    stage's fem_NN/ directories, the chosen one is `fem_h5`."""
    from calibration import calibrate
    run = ctx.config["run"]
    dem_h5 = ctx.input_file(f"dem_{run}", "dem_h5")
    located = json.loads(ctx.input_file(f"locate_{run}", "located").read_text())
    report = calibrate(dem_h5, ctx.input_file(f"homog_{run}", "homog_h5"),
                       ctx.input_file(f"homog3_{run}", "homog_h5"), ctx.dir,
                       ctx.config["calibration"], located=located, log=ctx.log,
                       lock=IN_PROCESS)   # held for the HDF5 work, not the FEM runs
    return {"files": {"calibration": "calibration.json",
                      "fem_h5": f"{report['fem_dir']}/fem.h5",
                      "fem_toml": f"{report['fem_dir']}/fem.toml"},
            "calibration": {k: report[k] for k in (
                "onset_axial_strain", "compared_strain", "phi_deg", "psi_deg", "E", "nu",
                "fem_dir")},
            "internal_length": {k: report["internal_length"][k] for k in (
                "l", "width_ratio", "converged", "stop")}}


def stage_compare(ctx: StageContext) -> dict:
    from comparison import compare
    run = ctx.config["run"]
    homog = ctx.input_file(f"homog_{run}", "homog_h5")
    fem = ctx.input_file(f"calibrate_{run}", "fem_h5").parent
    opts = {k: v for k, v in ctx.config.items() if k != "run"}
    with IN_PROCESS:
        res = compare(homog, fem, out=ctx.dir, **opts)
    files = {"metrics": "metrics.json", "figure": "cmp_fig6.png", "profiles": "profiles.h5"}
    if "figure_normal" in res:
        files["figure_normal"] = "cmp_fig6_normal.png"
    return {"files": files, "band_agreement": res["band_agreement"],
            "patterns": {m: (res[m]["pattern"] or {}).get("kind") for m in ("dem", "fem")}}


def stage_revstudy(ctx: StageContext) -> dict:
    """Fitted moduli and profile correlations against the REV size (calibration.rev_study)."""
    from calibration.rev_study import rev_study
    run = ctx.config["run"]
    dem_h5 = ctx.input_file(f"dem_{run}", "dem_h5")
    frame = int(ctx.inputs[f"homog_{run}"]["summary"]["frame"])
    ref = int(ctx.inputs[f"homog_{run}"]["summary"]["reference"])
    fem = ctx.input_file(f"calibrate_{run}", "fem_h5").parent
    cal = json.loads(ctx.input_file(f"calibrate_{run}", "calibration").read_text())
    with IN_PROCESS:
        res = rev_study(dem_h5, frame, ref, fem, ctx.dir, sizes=ctx.config["sizes"],
                        mu=float(cal["material"]["mu"]))
    return {"files": {"study": "rev_study.json", "figure": "rev_study.png"},
            "sizes": res["sizes"]}


def stage_verdict(ctx: StageContext) -> dict:
    from .verdict import write_verdict
    with IN_PROCESS:
        v = write_verdict(ctx.workflow_out, ctx.inputs)
    (ctx.dir / "verdict.json").write_text(json.dumps(v, indent=1))
    return {"files": {"verdict": "verdict.json"},
            "figures": {f["figure"]: f["verdict"] for f in v["figures"]}}


def stage_report(ctx: StageContext) -> dict:
    from .report import write_report
    with IN_PROCESS:
        path = write_report(ctx.workflow_out, ctx.inputs, ctx.dir, ctx.config)
    return {"files": {"report": os.path.relpath(path, ctx.dir)}}


# ---------------------------------------------------------------- the workflow


def calibration_config(size: str, out_root: Path | None = None, run: str = "mono2d") -> dict:
    """calibration options of one size; the full size starts its internal-length loop from
    the quick result of the same run when OUT/../paper-quick has one."""
    from calibration import DEFAULTS
    cfg = deep_merge(DEFAULTS, CALIBRATE_SIZE[size])
    if size == "full" and out_root is not None:
        quick = Path(out_root).parent / "paper-quick" / f"calibrate_{run}" / "calibration.json"
        if quick.is_file():
            try:
                cfg["internal_length"]["l0"] = float(
                    json.loads(quick.read_text())["internal_length"]["l"])
            except (KeyError, ValueError, TypeError):
                pass
    return cfg


def paper_stages(size: str = "quick", overrides: dict | None = None,
                 out: Path | None = None) -> list[Stage]:
    """The stage list; `overrides` maps a stage name to a config update (or, with key
    'fn', a replacement stage function - the tests' stand-ins); `out` (the output root)
    lets the full size start from the quick calibration."""
    if size not in SIZES:
        from common.config import ConfigError
        raise ConfigError("size", size, ", ".join(SIZES))
    ov = overrides or {}
    stages = [
        Stage("dem_mono2d", stage_dem, {"scene": dem_scene("biaxial-2d-mono", size)},
              doc="2-d monodisperse biaxial test (Fig. 1)", code=CODE["dem"]),
        Stage("dem_poly2d", stage_dem, {"scene": dem_scene("biaxial-2d-poly", size)},
              doc="2-d polydisperse biaxial test (Figs. 2, 3)", code=CODE["dem"]),
        Stage("dem_mono3d", stage_dem, {"scene": dem_scene("biaxial-3d-mono", size)},
              doc="3-d monodisperse plane-strain check", code=CODE["dem"]),
    ]
    for run in RUNS:
        cal = calibration_config(size, out, run)
        stages += [
            Stage(f"locate_{run}", stage_locate, {"dem": f"dem_{run}", "calibration": {
                k: cal[k] for k in ("onset", "collapse")}}, deps=(f"dem_{run}",),
                  doc="band onset, collapse, compared frame", code=CODE["locate"]),
            *(Stage(f"{kind}_{run}", stage_homog,
                    {"dem": f"dem_{run}", "locate": f"locate_{run}", "rev_size": rev},
                    deps=(f"dem_{run}", f"locate_{run}"),
                    doc=f"homogenised compared frame, REV {rev:g} d", code=CODE["homog"])
              for kind, rev in HOMOG_REV.items()),
            Stage(f"calibrate_{run}", stage_calibrate, {"run": run, "calibration": cal},
                  deps=(f"dem_{run}", f"locate_{run}", f"homog_{run}", f"homog3_{run}"),
                  doc="material at onset, mu_c and B, l by FEM reruns",
                  code=CODE["calibrate"]),
            Stage(f"compare_{run}", stage_compare,
                  {"run": run, "cut": "horizontal", "seed": 0, "n_points": 201,
                   "own_band_cuts": True, "window": "rev"},
                  deps=(f"homog_{run}", f"calibrate_{run}"),
                  doc="bands, cuts, metrics (Fig. 6)", code=CODE["compare"]),
        ]
    stages += [
        Stage("revstudy_mono2d", stage_revstudy, {"run": "mono2d", "sizes": [1, 2, 3, 4, 5]},
              deps=("dem_mono2d", "homog_mono2d", "calibrate_mono2d"),
              doc="moduli and correlations against the REV size", code=CODE["revstudy"]),
        Stage("verdict", stage_verdict, {"size": size},
              deps=tuple(s.name for s in stages) + ("revstudy_mono2d",),
              doc="verdict.json", code=CODE["verdict"]),
    ]
    stages.append(Stage("report", stage_report, {"size": size},
                        deps=tuple(s.name for s in stages),
                        doc="report.html", code=CODE["report"]))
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
        # FEM sections for the calibration's FEM runs: any keys, checked by the FEM's own
        # validation (validate_stage_configs), not against the (empty) default table
        fem_over = None
        if isinstance(o.get("calibration"), dict) and "overrides" in o["calibration"]:
            o["calibration"] = dict(o["calibration"])
            fem_over = o["calibration"].pop("overrides")
        st.config = deep_merge(st.config, o, st.name + ".")
        if fem_over is not None:
            cal = st.config["calibration"]
            cal["overrides"] = {**cal.get("overrides", {}), **fem_over}
    validate_stage_configs(stages)
    return stages


def validate_stage_configs(stages: list[Stage]) -> None:
    """Every stage's config checked before any stage runs (ConfigError names the stage
    and the field): the DEM scenes, the homogenisation options, the calibration with its
    FEM overrides, the comparison's cut."""
    from calibration import validate as validate_calibration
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
            elif st.fn is stage_calibrate:
                c["calibration"] = validate_calibration(c["calibration"])
                build_config(c["calibration"]["overrides"] or None)
            elif st.fn is stage_compare and "cut" in c:
                parse_cut(str(c["cut"]))
        except ConfigError as err:
            field = err.field
            if st.fn is stage_dem:
                field = f"{st.name}.scene.{field}"
            elif st.fn is stage_calibrate and not field.startswith("calibration."):
                field = f"{st.name}.calibration.overrides.{field}"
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
