"""Load-path control: steps with growth and cutbacks, outputs, and a diagnosis on failure.

    result = run(cfg, out_dir)      # cfg from micropolar_fem.config (validated)

Each accepted step appends a load-curve row; every `output.every` steps (and the last one)
the fields are written to fields.xdmf / fields.bp (`output.format`) and sampled for fem.h5,
on its grid and at the config's probes (`[probes.NAME]`, docs/micropolar_fem.md). If
Newton fails after all cutbacks, the run stops with a `diagnosis` (step, load factor, residual
histories, where the return mapping failed) that is printed, written to diagnosis.json and
into fem.h5, which still holds every step computed so far.

Every `output.checkpoint_every` accepted steps a checkpoint is written (micropolar_fem.checkpoint)
together with fem.h5 and load_curve.csv of the steps so far (attribute complete = false);
`run(..., resume=True)` continues from the newest one to the same final state, writing the
fields of the continued steps to fields-from-NNNNNN.*; `max_steps` stops after that many
accepted steps with a checkpoint (a job that must end before its time limit), and so does
`checkpoint.request_stop()`, which the CLI calls on SIGTERM.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mpi4py import MPI

from common.config import ConfigError
from common.h5meta import atomic_write_text
from common.progress import Progress
from micropolar_fem import checkpoint, problems
from micropolar_fem.config import probe_points
from micropolar_fem.mesh import bounding_box
from micropolar_fem.output import PROBE_FIELDS, FieldOutput, PointSampler, probe_key, write_fem_h5


@dataclass
class RunResult:
    curve: dict[str, list] = field(default_factory=dict)
    diagnosis: dict | None = None
    wall_s: float = 0.0
    n_dofs: int = 0
    newton_time_s: float = 0.0
    newton_total_iterations: int = 0
    setup: object = None
    stopped: bool = False  # by max_steps, with a checkpoint to resume from

    @property
    def completed(self) -> bool:
        return self.diagnosis is None and not self.stopped


def build_setup(cfg: dict, comm=MPI.COMM_WORLD) -> problems.Setup:
    if cfg["problem"] == "biaxial":
        return problems.biaxial_setup(cfg, comm)
    return problems.mesh_setup(cfg, comm)


def run(cfg: dict, out_dir: str | Path | None, comm=MPI.COMM_WORLD, verbose: bool = True,
        setup: problems.Setup | None = None, resume: bool = False,
        max_steps: int | None = None, on_step=None) -> RunResult:
    """`on_step(step, row, setup)`, if given, is called on every rank after each converged
    step (step 0 included) with the load-curve row: studies read quadrature-point history
    there (e.g. `band.quadrature_band_width`) without a file format for it."""
    t_start = time.perf_counter()
    out = Path(out_dir) if out_dir is not None else None
    ckpt = checkpoint.latest(out, comm) if resume and out is not None else None
    if ckpt is not None:
        checkpoint.check(ckpt, cfg, comm)  # another config or rank count: refused before work
    setup = setup or build_setup(cfg, comm)
    s = setup.solver
    sampler = PointSampler(s, setup.points) if out is not None else None
    probes = probe_points(cfg) if out is not None else {}
    probe_sampler = _probe_sampler(s, probes, comm) if probes else None
    if out is not None and ckpt is None:
        # a fresh run: no checkpoint to resume from later, nothing of an older run's results
        checkpoint.remove(out, comm, (checkpoint.DIRNAME, "fields-from-*", *RESULT_FILES))
    if out is not None and comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    checkpoint.rearm_stop_handler()
    res = RunResult(setup=setup, n_dofs=s.W.dofmap.index_map.size_global)
    write_fields = out is not None and cfg["output"]["fields"]
    resumed = checkpoint.restore(ckpt, comm, s) if ckpt is not None else None
    stem = "fields" if resumed is None else f"fields-from-{resumed.step:06d}"
    fo = None
    try:
        fo = FieldOutput(s, out / stem if write_fields else None, cfg["output"]["format"])
        _load_path(cfg, out, comm, verbose, setup, res, resumed, fo, sampler, probes,
                   probe_sampler, max_steps, on_step, ckpt)
    except BaseException:
        # an error (not a Newton failure, which is diagnosed) or an interrupt: the field
        # files of this run hold no result unless a checkpoint of it can continue them
        # nothing collective here: the other ranks may be anywhere (or gone) on an error
        if fo is not None and comm.size == 1:
            fo.close()
        if out is not None and comm.rank == 0:
            _remove_unresumable_fields(out, stem)
        raise
    res.wall_s = time.perf_counter() - t_start
    return res


# a run's result files (a fresh run in a used folder removes those of the older run first)
RESULT_FILES = ("fem.h5", "load_curve.csv", "diagnosis.json", "fields.xdmf", "fields.h5",
                "fields.bp", "fields_p2.bp")


def _remove_unresumable_fields(out: Path, stem: str) -> None:
    """The field files of a run that failed, unless a checkpoint can continue them."""
    if any((out / checkpoint.DIRNAME).glob("step-*/state.h5")):
        return
    for name in (f"{stem}.xdmf", f"{stem}.h5", f"{stem}.bp", f"{stem}_p2.bp"):
        path = out / name
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)


def _probe_sampler(solver, probes: dict[str, dict], comm) -> PointSampler:
    """One sampler for all probe points (rule "linear"); a probe with no point in the mesh
    is refused (ConfigError on every rank), a line's points outside it get NaN."""
    pts = np.concatenate([p["points"] for p in probes.values()])
    ps = PointSampler(solver, pts, rule="linear")
    bad = None
    if comm.rank == 0:
        k = 0
        for name, p in probes.items():
            n = len(p["points"])
            if not ps.found[k:k + n].any():
                bad = (name, p["kind"], p["points"].tolist())
                break
            k += n
    bad = comm.bcast(bad, root=0)
    if bad is not None:
        name, kind, pts = bad
        lo, hi = bounding_box(solver.msh)
        value = pts[0] if kind == "point" else [pts[0], pts[-1]]
        raise ConfigError(f"probes.{name}.{kind}", value, "a point inside the mesh (its "
                          f"bounding box is [{lo[0]:g}, {hi[0]:g}] x [{lo[1]:g}, {hi[1]:g}] mm)"
                          if kind == "point" else "a line with points inside the mesh")
    return ps


def _load_path(cfg, out, comm, verbose, setup, res, resumed, fo, sampler, probes,
               probe_sampler, max_steps, on_step, ckpt) -> None:
    """The steps from the initial state (or the checkpoint's) to the end of the load."""
    s = setup.solver
    snapshots = []
    ld, nw = cfg["loading"], cfg["newton"]
    dt0 = 1.0 / ld["n_steps"]
    dt, dt_max = dt0, ld["max_step_factor"] * dt0
    dt_min = dt0 * ld["cutback"] ** ld["max_cutbacks"]
    t, step = 0.0, 0
    curve: dict[str, list] = {"step": [], "load_factor": [], "newton_iterations": []}
    prog = Progress("micropolar_fem", 1.0, enabled=verbose and comm.rank == 0)
    failed_attempts: list[dict] = []

    def record(it):
        row = setup.measure()
        curve["step"].append(step)
        curve["load_factor"].append(t)
        curve["newton_iterations"].append(it)
        for k, v in row.items():
            curve.setdefault(k, []).append(v)
        if on_step is not None:
            on_step(step, row, setup)
        return row

    def snapshot(row):
        if fo.writers:
            fo.update()
            fo.write(t)
        if sampler is not None:
            fields = sampler.sample()
            at_probes = probe_sampler.sample() if probe_sampler is not None else None
            if comm.rank == 0:
                k = 0
                for name, p in probes.items():
                    n = len(p["points"])
                    fields.update({probe_key(name, f): at_probes[f][k:k + n]
                                   for f in PROBE_FIELDS})
                    k += n
                meta = {"step": step, "load_factor": t}
                meta.update({k: v for k, v in row.items() if k == "axial_strain"})
                snapshots.append((meta, fields))

    ck_every, steps_here = cfg["output"]["checkpoint_every"], 0

    def write_results(complete: bool):
        if comm.rank == 0:
            attrs = dict(setup.attrs)
            attrs.update(n_dofs=res.n_dofs, mpi_ranks=comm.size)
            write_fem_h5(out / "fem.h5", cfg, attrs, setup.points, setup.spacing, curve,
                         snapshots, res.diagnosis, complete=complete, probes=probes)
            write_load_curve_csv(out / "load_curve.csv", curve)

    if resumed is not None:  # the converged state of the checkpoint's step
        t, step, dt = resumed.t, resumed.step, resumed.dt
        curve, snapshots = resumed.curve, resumed.snapshots
        res.newton_time_s = resumed.newton_time_s
        res.newton_total_iterations = resumed.newton_total_iterations
        setup.set_load(t)
        if verbose and comm.rank == 0:
            print(f"micropolar_fem: resuming {ckpt} (load factor {t:.6g})", file=sys.stderr)
    else:  # step 0: the initial (isotropic) state
        setup.set_load(0.0)
        r0 = s.newton(nw["max_iter"], nw["rtol"], nw["atol"])
        if r0.converged:
            s.commit()
            snapshot(record(r0.iterations))
        else:
            res.diagnosis = _diagnosis(0, 0.0, 0.0, [_attempt(0.0, r0)], "initial state")
    while res.diagnosis is None and t < 1.0 - 1e-12:
        dt = min(dt, 1.0 - t)
        setup.set_load(t + dt)
        s.material.set_time_increment(dt * setup.time_scale)  # viscous kernels: the step's dtau
        if nw["predictor"]:
            s.predict(dt)
        tn = time.perf_counter()
        r = s.newton(nw["max_iter"], nw["rtol"], nw["atol"])
        res.newton_time_s += time.perf_counter() - tn
        res.newton_total_iterations += len(r.residuals) - 1
        if r.converged:
            s.commit(dt)
            t += dt
            step += 1
            failed_attempts = []
            row = record(r.iterations)
            if step % cfg["output"]["every"] == 0 or t >= 1.0 - 1e-12:
                snapshot(row)
            prog.update(t, step=step, its=r.iterations, **{k: float(v) for k, v in row.items()
                                                           if k in ("axial_strain",
                                                                    "axial_stress")})
            if r.iterations <= ld["easy_iterations"]:
                dt = min(dt * ld["growth"], dt_max)
            steps_here += 1
            done = t >= 1.0 - 1e-12
            res.stopped = not done and ((max_steps is not None and steps_here >= max_steps)
                                        or checkpoint.stop_requested(comm))
            if out is not None and not done and (res.stopped or (ck_every and
                                                                 step % ck_every == 0)):
                checkpoint.write(out, comm, cfg, s, checkpoint.LoadState(
                    t, step, dt, curve, snapshots, res.newton_time_s,
                    res.newton_total_iterations))  # dt after its update: the same next step
                write_results(complete=False)
            if res.stopped:
                break
            continue
        failed_attempts.append(_attempt(t + dt, r))
        s.restore()
        setup.set_load(t)
        if dt * ld["cutback"] < dt_min * (1 - 1e-9):
            res.diagnosis = _diagnosis(step + 1, t, dt, failed_attempts,
                                       f"Newton failed after {len(failed_attempts)} attempts")
            break
        dt *= ld["cutback"]
    if res.diagnosis is not None:
        if step % cfg["output"]["every"] != 0 and step > 0:
            snapshot({k: v[-1] for k, v in curve.items()})
        if comm.rank == 0:
            print(_format_diagnosis(res.diagnosis), file=sys.stderr)
            if out is not None:
                atomic_write_text(out / "diagnosis.json",
                                  json.dumps(res.diagnosis, indent=1, default=str))
    fo.close()
    res.curve = curve
    if out is not None:
        write_results(complete=res.completed)
        if res.completed:
            checkpoint.remove(out, comm)
    prog.update(t, force=True, step=step)


def _attempt(t_target: float, r) -> dict:
    d = {"load_factor": t_target, "reason": r.reason, "iterations": r.iterations,
         "residuals": [float(x) for x in r.residuals]}
    if r.failed_points is not None and len(r.failed_points):
        d["return_map_failed_at"] = r.failed_points[:20].tolist()
        d["return_map_failed_count"] = len(r.failed_points)
    return d


def _diagnosis(step, t, dt, attempts, message) -> dict:
    return {"message": message, "step": step, "last_converged_load_factor": t,
            "last_step_size": dt, "attempts": attempts}


def _format_diagnosis(d: dict) -> str:
    lines = [f"micropolar_fem: {d['message']} at step {d['step']} (last converged load factor "
             f"{d['last_converged_load_factor']:.6g})"]
    for a in d["attempts"]:
        res = ", ".join(f"{x:.3e}" for x in a["residuals"])
        lines.append(f"  t={a['load_factor']:.6g}: {a['reason']}; residuals [{res}]")
        if "return_map_failed_at" in a:
            lines.append(f"    return mapping failed at {a['return_map_failed_count']} points, "
                         f"e.g. {np.round(a['return_map_failed_at'][:3], 3).tolist()}")
    return "\n".join(lines)


def write_load_curve_csv(path: Path, curve: dict[str, list]) -> None:
    keys = list(curve)
    rows = [",".join(keys)]
    for i in range(len(curve["step"])):
        rows.append(",".join(f"{curve[k][i]:.10g}" for k in keys))
    atomic_write_text(path, "\n".join(rows) + "\n")
