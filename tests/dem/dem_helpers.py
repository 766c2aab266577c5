"""Shared helpers of the dem tests (small specimens that run in seconds)."""

import h5py

from dem.config import from_dict


class Kill(Exception):
    """Raised by `killer`'s hook: an interrupted run."""


def killer(at_step):
    """An engine hook that kills the run at step `at_step`."""
    def hook(sim):
        if sim.step_count >= at_step:
            raise Kill()
    return hook


def final_frame(path) -> dict:
    """The last frame's arrays, the history, the number of frames and the last time."""
    with h5py.File(path) as f:
        frames = sorted(f["frames"], key=int)
        g = f["frames"][frames[-1]]
        out = {k: g[k][()] for k in ("x", "v", "phi", "omega", "force", "pair")}
        out["history"] = {k: f["history"][k][()] for k in f["history"]}
        out["n_frames"] = len(frames)
        out["t"] = g.attrs["t"]
    return out


def small_biaxial_cfg(**over) -> dict:
    """A 10 x 16 hexagonal specimen at p = 20 N/mm² with Table 1 contacts."""
    user = {
        "seed": 3,
        "packing": {"kind": "hexagonal", "nx": 10, "ny": 16, "diameter": 1.0},
        "loading": {"pressure": 20.0, "final_strain": 0.004, "consolidation_tol": 0.005},
        "output": {"n_frames": 4, "history_every": 100, "checkpoint_every": 0,
                   "checkpoint_every_s": 0.0,
                   "progress": False},
    }
    for key, val in over.items():
        user.setdefault(key, {}).update(val) if isinstance(val, dict) else user.update(
            {key: val})
    return from_dict(user)
