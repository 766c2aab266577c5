"""Checkpoint and resume of a FEM run: a killed run continues to the same final state.

Layout in the run directory (one folder per checkpoint, only the newest complete one kept):

    checkpoint/step-NNNNNN/rank-R.h5   per MPI rank: the dofs of w = (u, phi) (owned and
        ghost), the quadrature-point state that `CosseratSolver.commit()` keeps (the history
        array: plastic strain, hardening variable, accumulated plastic strain, ...), stress,
        strain and yield status, and the quadrature-point coordinates, which identify the
        mesh and its partition
    checkpoint/step-NNNNNN/state.h5    rank 0, written after every rank's file (its presence
        marks the checkpoint complete): load factor, step, step size, the load curve, the
        fem.h5 snapshots so far, Newton counters, the config, its hash and the number of ranks

Every file is written under a temporary name and renamed when complete, so a kill at any
moment leaves the previous checkpoint intact. The history at the quadrature points and the
dofs are all a Newton step starts from (the stress and tangent are recomputed from them), so
a resumed run repeats the uninterrupted one operation by operation: the same numbers, bit for
bit, on the same number of ranks. A checkpoint restores only on the same number of MPI ranks
(the dof and quadrature-point layout is per rank); another count, mesh or partition is refused.
"""

from __future__ import annotations

import json
import shutil
import signal
import sys
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from common.config import ConfigError, config_hash
from common.h5meta import atomic_h5, code_version

FORMAT_VERSION = "1"
DIRNAME = "checkpoint"
# output settings that do not change the solution: they may differ on resume
FREE_ON_RESUME = (("output", "format"), ("output", "checkpoint_every"))


@dataclass
class LoadState:
    """The load-path controller's state after a converged step."""

    t: float
    step: int
    dt: float
    curve: dict[str, list] = field(default_factory=dict)
    snapshots: list[tuple[dict, dict]] = field(default_factory=list)  # rank 0 only
    newton_time_s: float = 0.0
    newton_total_iterations: int = 0


def solution_config(cfg: dict) -> dict:
    out = json.loads(json.dumps(cfg, default=str))
    for table, key in FREE_ON_RESUME:
        out.get(table, {}).pop(key, None)
    return out


def solution_hash(cfg: dict) -> str:
    return config_hash(solution_config(cfg))


_STOP = {"requested": False}


def request_stop(signum=None, frame=None) -> None:
    """Signal handler (the CLI installs it for SIGTERM, a batch system's notice before the
    kill): the run stops after the next converged step with a checkpoint."""
    _STOP["requested"] = True


def rearm_stop_handler() -> None:
    """Re-install request_stop for SIGTERM if the CLI installed it: gmsh and PETSc replace the
    C-level handler while they initialise (Python still reports its own), so the run calls
    this once its set-up is built."""
    if signal.getsignal(signal.SIGTERM) is request_stop:
        signal.signal(signal.SIGTERM, request_stop)


def stop_requested(comm) -> bool:
    """Collective: a signal that reached any rank stops all of them at the same step (and is
    consumed, so that a later run in the same process is not stopped by it)."""
    stop = comm.allreduce(int(_STOP["requested"])) > 0
    _STOP["requested"] = _STOP["requested"] and not stop
    return stop


def latest(out_dir: Path, comm) -> Path | None:
    """The newest complete checkpoint folder (the same answer on every rank)."""
    found = None
    if comm.rank == 0:
        done = sorted((out_dir / DIRNAME).glob("step-*/state.h5"))
        found = str(done[-1].parent) if done else None
    found = comm.bcast(found, root=0)
    return Path(found) if found else None


def stored_config(folder: Path) -> dict:
    with h5py.File(folder / "state.h5", "r") as f:
        return json.loads(f.attrs["config"])


def check(folder: Path, cfg: dict, comm) -> None:
    """Refuse (ConfigError, before any work) a checkpoint of another config or rank count."""
    with h5py.File(folder / "state.h5", "r") as f:
        stored = json.loads(f.attrs["config"])
        n_ranks = int(f.attrs["mpi_ranks"])
        version = str(f.attrs["code_version"])
        fmt = str(f.attrs["format_version"])
    if fmt != FORMAT_VERSION:
        raise ConfigError("checkpoint", str(folder), f"checkpoint format {FORMAT_VERSION} "
                          f"(this one has {fmt}): start the run afresh")
    if solution_hash(stored) != solution_hash(cfg):
        diff = ", ".join(_differences(solution_config(stored), solution_config(cfg))) or "?"
        raise ConfigError("checkpoint", str(folder),
                          f"a checkpoint of the same config (its hash {solution_hash(stored)}, "
                          f"this config's {solution_hash(cfg)}; they differ in: {diff})")
    if n_ranks != comm.size:
        raise ConfigError("checkpoint", str(folder),
                          f"a resume on {n_ranks} MPI rank(s), as it was written "
                          f"(this run has {comm.size})")
    if comm.rank == 0 and version != code_version():
        print(f"micropolar_fem: warning: checkpoint written by code {version}, resuming with "
              f"{code_version()}", file=sys.stderr)


def _differences(a, b, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{prefix}{k} ({'added' if k not in a else 'removed'})")
            else:
                out += _differences(a[k], b[k], f"{prefix}{k}.")
        return out
    return [] if a == b else [f"{prefix.rstrip('.')} ({a!r} -> {b!r})"]


def write(out_dir: Path, comm, cfg: dict, solver, st: LoadState) -> Path:
    """Checkpoint after the converged step st.step (collective); returns the folder."""
    folder = out_dir / DIRNAME / f"step-{st.step:06d}"
    if comm.rank == 0:
        folder.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    s = solver
    with atomic_h5(folder / f"rank-{comm.rank}.h5", FORMAT_VERSION, rank=comm.rank) as f:
        for name, arr in (("w", s.w.x.array), ("hist", s.hist_old), ("status", s.status),
                          ("stress", s.stress()), ("strain", s.strain()),
                          ("tangent", s.q_C.x.array), ("qpoints", s.qpoints)):
            f[name] = arr
        if s.w_rate is not None:    # the next step's predictor: a resumed run repeats it
            f["w_rate"] = s.w_rate
    comm.barrier()
    if comm.rank == 0:
        attrs = {"t": st.t, "step": st.step, "dt": st.dt, "mpi_ranks": comm.size,
                 "config_hash": solution_hash(cfg), "newton_time_s": st.newton_time_s,
                 "newton_total_iterations": st.newton_total_iterations,
                 "curve_keys": json.dumps(list(st.curve))}
        with atomic_h5(folder / "state.h5", FORMAT_VERSION, config=cfg, **attrs) as f:
            g = f.create_group("curve")
            for k, v in st.curve.items():
                g[k] = np.asarray(v)
            snaps = f.create_group("snapshots")
            for i, (meta, fields) in enumerate(st.snapshots):
                sg = snaps.create_group(f"{i:06d}")
                sg.attrs["meta"] = json.dumps(meta)
                for k, v in fields.items():
                    sg[k] = v
        for old in (out_dir / DIRNAME).glob("step-*"):
            if old != folder:
                shutil.rmtree(old, ignore_errors=True)
    comm.barrier()
    return folder


def restore(folder: Path, comm, solver) -> LoadState:
    """Put the solver into the checkpointed converged state; returns the load-path state."""
    s = solver
    with h5py.File(folder / f"rank-{comm.rank}.h5", "r") as f:
        ok = (f["w"].shape == s.w.x.array.shape and f["qpoints"].shape == s.qpoints.shape
              and np.array_equal(f["qpoints"][:], s.qpoints))
        if comm.allreduce(not ok):  # collective, so that no rank waits on a refused one
            raise ConfigError("checkpoint", str(folder), "a checkpoint of the same mesh and "
                              "partition (its dof or quadrature-point layout differs)")
        s.w.x.array[:] = f["w"][:]
        s.w_old.x.array[:] = s.w.x.array
        s.hist_old[:] = f["hist"][:]
        s.hist_new[:] = s.hist_old
        s.status[:] = f["status"][:]
        s.stress()[:] = f["stress"][:]
        s.strain()[:] = f["strain"][:]
        s.q_C.x.array[:] = f["tangent"][:]
        w_rate = f["w_rate"][:] if "w_rate" in f else None   # the next step's predictor
    # the restored state is the converged reference: a failed first step must fall back to
    # these copies, not to a new material call (with viscosity that relaxes the overstress)
    s.commit()
    s.w_rate = w_rate
    with h5py.File(folder / "state.h5", "r") as f:
        a = f.attrs
        st = LoadState(float(a["t"]), int(a["step"]), float(a["dt"]),
                       newton_time_s=float(a["newton_time_s"]),
                       newton_total_iterations=int(a["newton_total_iterations"]))
        st.curve = {k: f["curve"][k][:].tolist() for k in json.loads(a["curve_keys"])}
        if comm.rank == 0:
            for name in sorted(f["snapshots"]):
                sg = f["snapshots"][name]
                st.snapshots.append((json.loads(sg.attrs["meta"]),
                                     {k: sg[k][:] for k in sg}))
    return st


def remove(out_dir: Path, comm, patterns: tuple[str, ...] = (DIRNAME,)) -> None:
    """Delete the checkpoint (and whatever else matches `patterns`) in out_dir: a completed
    run leaves nothing to resume from, a fresh one nothing of an older run."""
    if comm.rank == 0:
        for pattern in patterns:
            for path in out_dir.glob(pattern):
                if path.is_dir():
                    shutil.rmtree(path, ignore_errors=True)
                else:
                    path.unlink(missing_ok=True)
    comm.barrier()
