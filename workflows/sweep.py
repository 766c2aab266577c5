"""Parameter sweeps: independent cases run in parallel by MPI (mpi4py.futures).

`python -m workflows sweep PARAM --values A,B,C [--size quick] [--out DIR] [-n 2]`
re-launches itself as `mpirun -n (n+1) python -m mpi4py.futures -m workflows.sweep SPEC`
(rank 0 hands out cases, n workers run them; MPI_Comm_spawn is not used, it fails in the
wheel's MPICH singleton mode). Every case is a small stage list with its own cache under
OUT/case_<value>/, so an interrupted sweep resumes case by case.

PARAM:
- `pressure`: confining pressure p of the 2-d monodisperse DEM (N/mm²) -> peak friction,
  dilatancy and band angle against p;
- `polydispersity`: d_max/d_min of the 2-d inflation packing (mean diameter 1 mm kept);
- `rev_size`: REV radius (in mean diameters) of the homogenisation of one 2-d mono run
  (the DEM runs once, before the pool; the homogenisations run in parallel).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from common.config import ConfigError
from common.h5meta import atomic_write_text

from .paper import CODE, ROOT, dem_scene, stage_dem, stage_homog, stage_locate
from .stages import Stage, run_stages

PARAMS = ("pressure", "polydispersity", "rev_size")


def case_stages(param: str, value: float, size: str) -> list[Stage]:
    if param == "pressure":
        scene = dem_scene("biaxial-2d-mono", size, {"loading": {"pressure": float(value)}})
        return [Stage("dem", stage_dem, {"scene": scene}, code=CODE["dem"])]
    if param == "polydispersity":
        r = float(value)
        d_min = 2.0 / (1.0 + r)            # mean of the uniform draw stays 1 mm
        scene = dem_scene("biaxial-2d-poly", size,
                          {"packing": {"d_min": d_min, "d_max": r * d_min}})
        return [Stage("dem", stage_dem, {"scene": scene}, code=CODE["dem"])]
    if param == "rev_size":
        return [Stage("homog_mono2d", stage_homog,
                      {"dem": "dem_mono2d", "locate": "locate_mono2d", "rev_size": float(value)},
                      deps=("dem_mono2d", "locate_mono2d"), code=CODE["homog"])]
    raise ConfigError("param", param, ", ".join(PARAMS))


def shared_stages(param: str, size: str) -> list[Stage]:
    if param == "rev_size":   # one DEM run and its compared frame, homogenised per case
        return [Stage("dem_mono2d", stage_dem, {"scene": dem_scene("biaxial-2d-mono", size)},
                      code=CODE["dem"]),
                Stage("locate_mono2d", stage_locate, {"dem": "dem_mono2d"},
                      deps=("dem_mono2d",), code=CODE["locate"])]
    return []


def run_case(args) -> dict:
    """One case (runs on an MPI worker): its stages, then its numbers."""
    param, value, size, out = args
    out = Path(out)
    shared = run_stages(shared_stages(param, size), out.parent / "shared",
                        log=lambda m: None) if shared_stages(param, size) else {}
    stages = case_stages(param, value, size)
    # a case's deps on shared stages are satisfied from the shared records
    recs = dict(shared)
    for st in stages:
        pre = {d: shared[d] for d in st.deps if d in shared}
        recs.update(_run_with_inputs(st, out, pre))
    row = {"param": param, "value": value, "rank": _rank()}
    if "dem" in recs:
        from dem.plot import band_inclination
        s = recs["dem"]["summary"]
        row.update({k: s.get(k) for k in ("phi_peak_deg", "psi_end_deg", "peak_deviator",
                                          "n_particles")})
        b = band_inclination(Path(recs["dem"]["dir"]) / "dem.h5")   # particle rotations
        row["band_angle_deg"], row["band_width"] = b["current"], b["width"]
        row["wall_s"] = recs["dem"]["wall_s"]
    if "homog_mono2d" in recs:
        from comparison.compare import band_width
        from comparison.fields import read_homog
        h = Path(recs["homog_mono2d"]["dir"]) / "homog.h5"
        st = read_homog(h)
        b, err = band_width(st)
        row.update({"band_angle_deg": b.angle_deg if b else None,
                    "band_width": b.width if b else None,
                    "couple_stress_rms": float(np.sqrt(np.nanmean(st.fields["M"] ** 2))),
                    "skew_stress_rms": float(np.sqrt(np.nanmean(
                        (0.5 * (st.fields["T"][:, 0, 1] - st.fields["T"][:, 1, 0])) ** 2))),
                    "wall_s": recs["homog_mono2d"]["wall_s"]})
    return row


def _run_with_inputs(stage: Stage, out: Path, pre: dict) -> dict:
    """run_stages for one stage whose deps were computed elsewhere (shared records)."""
    import time

    from .stages import StageContext, read_record, record_valid, stage_key

    key = stage_key(stage, {d: r["key"] for d, r in pre.items()})
    rec = read_record(out, stage.name)
    if record_valid(rec, key):
        return {stage.name: rec}
    sdir = out / stage.name
    sdir.mkdir(parents=True, exist_ok=True)
    ctx = StageContext(stage.name, sdir, stage.config, pre, out, log=lambda m: None)
    t0 = time.perf_counter()
    summary = stage.fn(ctx) or {}
    rec = {"name": stage.name, "key": key, "dir": str(sdir.resolve()), "config": stage.config,
           "inputs": {d: r["key"] for d, r in pre.items()}, "wall_s": time.perf_counter() - t0,
           "summary": summary}
    atomic_write_text(sdir / "stage.json", json.dumps(rec, indent=1, default=str))
    return {stage.name: rec}


def _rank() -> int:
    try:
        from mpi4py import MPI
        return MPI.COMM_WORLD.Get_rank()
    except ImportError:  # pragma: no cover
        return 0


def validate_sweep(param: str, values: list[float], size: str, n: int) -> None:
    if param not in PARAMS:
        raise ConfigError("param", param, ", ".join(PARAMS))
    lo = {"pressure": (0.0, 1e3), "polydispersity": (1.0, 10.0), "rev_size": (0.5, 10.0)}[param]
    if not values:
        raise ConfigError("--values", values, "a comma-separated list of numbers")
    for v in values:
        if not (lo[0] < v <= lo[1] or (param != "pressure" and v == lo[0])):
            raise ConfigError("--values", v, f"numbers in ({lo[0]}, {lo[1]}]")
    if not 1 <= n <= 64:
        raise ConfigError("-n", n, "an integer in [1, 64]")
    if size not in ("tiny", "quick", "full"):
        raise ConfigError("--size", size, "tiny, quick, full")


def launch(param: str, values: list[float], size: str, out: Path, n: int) -> Path:
    """Write the sweep spec and run it under the venv's mpirun with n workers."""
    validate_sweep(param, values, size, n)
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    spec = {"param": param, "values": values, "size": size, "out": str(out)}
    atomic_write_text(out / "sweep_spec.json", json.dumps(spec))
    mpirun = Path(sys.executable).parent / "mpirun"
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [str(mpirun), "-n", str(n + 1), sys.executable, "-m", "mpi4py.futures", "-m",
           "workflows.sweep", str(out / "sweep_spec.json")]
    p = subprocess.run(cmd, cwd=ROOT, env=env)
    if p.returncode != 0:
        raise RuntimeError(f"sweep failed (mpirun exit {p.returncode})")
    return out / "sweep.json"


def main_pool(spec_path: str) -> None:
    from mpi4py.futures import MPIPoolExecutor
    spec = json.loads(Path(spec_path).read_text())
    out = Path(spec["out"])
    cases = [(spec["param"], v, spec["size"], str(out / f"case_{v:g}")) for v in spec["values"]]
    if spec["param"] == "rev_size":  # the one DEM run all cases share, before the pool
        run_stages(shared_stages("rev_size", spec["size"]), out / "shared")
    with MPIPoolExecutor() as ex:
        rows = list(ex.map(run_case, cases))
    atomic_write_text(out / "sweep.json", json.dumps(rows, indent=1, default=float))
    cols = [k for k in rows[0] if k != "param"]
    md = [f"# sweep over {spec['param']} ({spec['size']})", "",
          "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        md.append("| " + " | ".join(f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c])
                                    for c in cols) + " |")
    atomic_write_text(out / "sweep.md", "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main_pool(sys.argv[1])
