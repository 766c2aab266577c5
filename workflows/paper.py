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

from common.config import deep_merge

from .calibrate import CALIBRATION_DEFAULTS, validate_calibration
from .stages import IN_PROCESS, Stage, StageContext
from .tomlw import dumps as toml_dumps

ROOT = Path(__file__).resolve().parent.parent
DEM_SCENES = ROOT / "dem" / "scenes"

SIZES = ("tiny", "quick", "full")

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
             ok_codes=(0,), ranks: int = 1) -> int:
    """`python -m ...` in the repository root (under the venv's `mpirun -n ranks` when
    ranks > 1); output to the stage's log; raise on failure."""
    env = dict(os.environ)
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    if ctx.jobs > 1:   # concurrent stages: one Numba thread each, not a pool per stage
        env["NUMBA_NUM_THREADS"] = "1"
    log = ctx.dir / log_name
    mpi = [str(Path(sys.executable).parent / "mpirun"), "-n", str(ranks)] if ranks > 1 else []
    cmd = [*mpi, sys.executable, "-m", *args]
    ctx.log(f"[workflow] {ctx.name}: {' '.join(cmd[len(mpi) + 2:])}")
    with log.open("a") as fh:
        fh.write("$ " + " ".join(cmd) + "\n")
        fh.flush()
        p = subprocess.run(cmd, cwd=ROOT, env=env, stdout=fh, stderr=subprocess.STDOUT)
    if p.returncode not in ok_codes:
        tail = "".join(log.read_text().splitlines(keepends=True)[-15:])
        raise RuntimeError(f"`{' '.join(cmd[2:])}` exited with {p.returncode}; log "
                           f"{log}:\n{tail}")
    return p.returncode


# ---------------------------------------------------------------- stage functions


def stage_dem(ctx: StageContext) -> dict:
    """One DEM biaxial test; resumes from DIR/checkpoint.npz after an interruption. A run the
    DEM stopped with a diagnosis (exit 3: divergence, membrane failure; dem.h5 keeps the
    frames so far and says `status = "diverged: ..."`) is a result, not a crash: the stage
    records it (`completed: false`, `stopped`) and the report shows what there is; a rerun
    of the same scene keeps it (the DEM is deterministic, it would stop again)."""
    d = ctx.dir
    scene = toml_dumps(ctx.config["scene"])
    same = (d / "scene.toml").is_file() and (d / "scene.toml").read_text() == scene
    status = _dem_status(d / "dem.h5") if same else None
    if status is not None and status.startswith("diverged"):
        ctx.log(f"[workflow] {ctx.name}: keeping the stopped run of this scene ({status})")
    elif same and (d / "checkpoint.npz").is_file() and not (d / "dem.h5").is_file():
        run_tool(ctx, ["dem", "resume", str(d), "--no-progress"], ok_codes=(0, 3))
    else:   # fresh (a checkpoint of another scene must not be resumed)
        for old in ("checkpoint.npz", "dem.h5", "dem.h5.partial"):
            (d / old).unlink(missing_ok=True)
        (d / "scene.toml").write_text(scene)
        sc = ctx.config["scene"]   # engine = "lammps": its rank count from the scene
        ranks = sc["lammps"]["ranks"] if sc.get("engine") == "lammps" else 1
        run_tool(ctx, ["dem", "run", str(d / "scene.toml"), "--out", str(d), "--no-progress"],
                 ok_codes=(0, 3), ranks=ranks)
    status = _dem_status(d / "dem.h5")
    if status is None:
        raise RuntimeError(f"the DEM wrote no dem.h5 in {d}")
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


def _dem_status(path: Path) -> str | None:
    """dem.h5's `status` attribute ("complete", "diverged: ..."), None without the file."""
    if not path.is_file():
        return None
    import h5py
    with IN_PROCESS, h5py.File(path, "r") as f:
        return str(f.attrs.get("status", "complete"))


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
    validate_calibration(next(s for s in stages if s.name == "calibrate").config)
    return stages


WORKFLOWS = {"paper": paper_stages}
