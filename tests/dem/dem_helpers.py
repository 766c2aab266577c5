"""Shared helpers of the dem tests (small specimens that run in seconds)."""

import h5py
import numpy as np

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


def same_bits(a, b) -> None:
    """Every dataset of two dem.h5 files equal bit for bit, and the root attributes but
    the creation time and the code version (`git describe`, which a commit between two
    runs changes)."""
    with h5py.File(a) as fa, h5py.File(b) as fb:
        names = []
        fa.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        other = []
        fb.visititems(lambda n, o: other.append(n) if isinstance(o, h5py.Dataset) else None)
        assert sorted(names) == sorted(other)
        for n in names:
            x, y = fa[n][()], fb[n][()]
            if x.dtype.kind == "f":
                assert np.array_equal(x, y, equal_nan=True), n
            else:
                assert np.array_equal(x, y), n
        skip = {"created", "code_version"}
        at_a = {k: str(v) for k, v in fa.attrs.items() if k not in skip}
        at_b = {k: str(v) for k, v in fb.attrs.items() if k not in skip}
        assert at_a == at_b, {k for k in at_a.keys() | at_b.keys()
                              if at_a.get(k) != at_b.get(k)}
