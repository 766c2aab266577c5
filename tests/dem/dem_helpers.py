"""Shared helpers of the dem tests (small specimens that run in seconds)."""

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
