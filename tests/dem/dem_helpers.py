"""Shared helpers of the dem tests (small specimens that run in seconds)."""

import h5py
import numpy as np

from dem.config import from_dict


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
    the creation time."""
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
        skip = {"created"}
        assert {k: str(v) for k, v in fa.attrs.items() if k not in skip} == \
            {k: str(v) for k, v in fb.attrs.items() if k not in skip}
