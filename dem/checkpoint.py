"""Checkpoints of a run (biaxial test or file scene) and its resume (bitwise identical to an
uninterrupted run).

A checkpoint is one .npz (written to a temporary name, then renamed): the engine's
`state_dict()` under `sim/`, the history so far under `hist/`, for a biaxial test the
membrane topology under `mem/`, and a JSON `meta` with the config, the kind of run
(`scene`), the stage, the reference measures and the number of frames already in
`dem.h5.partial` (later frames are dropped on resume and written again). Checkpoints are
taken only at history-sampling boundaries, so where and when they are taken cannot change
the run.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from common.h5meta import atomic_path


def _scalar(v):
    return v.item() if isinstance(v, np.ndarray) and v.ndim == 0 else v


class CheckpointClock:
    """When a checkpoint is due: every `output.checkpoint_every` steps and after
    `output.checkpoint_every_s` wall seconds (either 0 = off)."""

    def __init__(self, out_cfg: dict):
        self.every, self.every_s = out_cfg["checkpoint_every"], out_cfg["checkpoint_every_s"]
        self.last = time.perf_counter()

    def due(self, step: int, force: bool = False) -> bool:
        if not (self.every or self.every_s):
            return False
        now = time.perf_counter()
        if (force or (self.every and step % self.every == 0)
                or (self.every_s and now - self.last >= self.every_s)):
            self.last = now
            return True
        return False


def write_checkpoint(path: str | Path, meta: dict, arrays: dict) -> Path:
    arrays = dict(arrays)
    arrays["meta"] = np.array(json.dumps(meta, default=float))
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return path


def save_checkpoint(path: str | Path, test) -> Path:
    sim, spec = test.sim, test.spec
    arrays = {f"sim/{k}": np.asarray(v) for k, v in sim.state_dict().items()}
    mem_meta, mem_arrays = spec.membrane.checkpoint()
    arrays.update({f"mem/{k}": np.asarray(v) for k, v in mem_arrays.items()})
    arrays.update({f"hist/{k}": np.asarray(v) for k, v in test.history.items()})
    for key in ("d_drawn", "d_placed", "d_final"):
        if key in test.pack_info:
            arrays[f"pack/{key}"] = np.asarray(test.pack_info[key])
    meta = {
        "scene": "biaxial", "config": test.cfg, "stage": test.stage, "ref": spec.ref, "frame_steps": test.frame_steps,
        "n_frames": test.writer.n_frames, "density": test.density, "est": test.est,
        "walls_meta": test.walls_meta, "servo_active": test.servo.active,
        "servo": [test.servo.v_max, test.servo.gain], "timings": test.timings,
        "consolidation": getattr(test, "consolidation", None),
        "membrane": mem_meta,
        "pack_info": {k: v for k, v in test.pack_info.items() if not isinstance(v, np.ndarray)},
        "spec": {"dim": spec.dim, "p": spec.p, "h": spec.h},
    }
    return write_checkpoint(path, meta, arrays)


def load_checkpoint(path: str | Path) -> tuple[dict, dict]:
    """(meta, arrays grouped by prefix) of a checkpoint file."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        groups: dict[str, dict] = {"sim": {}, "mem": {}, "hist": {}, "pack": {}}
        for key in z.files:
            if "/" in key:
                g, k = key.split("/", 1)
                groups[g][k] = _scalar(z[key])
    return meta, groups


def resume_test(out_dir: str | Path, progress: bool | None = None):
    """Rebuild the run of DIR/checkpoint.npz (a BiaxialTest or a file scene's SceneRun),
    ready for `.run()`."""
    from dem import membrane as mb
    from dem.biaxial import BiaxialTest, PlatenServo, Specimen, contact_params
    from dem.engine import Simulation

    out_dir = Path(out_dir)
    meta, g = load_checkpoint(out_dir / "checkpoint.npz")
    cfg = meta["config"]
    if meta.get("engine") == "lammps":
        from dem.lammps_run import resume_lammps
        return resume_lammps(meta, g, out_dir, progress)
    if meta.get("scene") == "file":
        from dem.scene_file import SceneRun
        return SceneRun.from_checkpoint(meta, g, out_dir, progress)
    test = BiaxialTest(cfg, out_dir, progress)
    memb = mb.Membrane.restore(meta["membrane"], g["mem"])
    s = meta["spec"]
    test.spec = Specimen(s["dim"], s["p"], s["h"], memb, ref=meta["ref"])
    test.servo = PlatenServo(test.spec, *meta["servo"])
    test.servo.active = meta["servo_active"]
    test.sim = Simulation.from_state_dict(g["sim"], contact_params(cfg),
                                          hooks=(memb, test.servo))
    test.stage = meta["stage"]
    test.frame_steps = list(meta["frame_steps"])
    test.density, test.est = meta["density"], meta["est"]
    test.walls_meta, test.timings = meta["walls_meta"], meta["timings"]
    if meta["consolidation"] is not None:
        test.consolidation = meta["consolidation"]
    test.pack_info = dict(meta["pack_info"])
    test.pack_info.update(g["pack"])
    test.history = {k: list(np.atleast_1d(v)) for k, v in g["hist"].items()}
    test.open_writer(resume=(meta["n_frames"], 0))
    return test
