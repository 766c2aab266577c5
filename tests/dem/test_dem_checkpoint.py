"""Checkpoint + resume continues to the bitwise-same final state as an uninterrupted run."""

import numpy as np
import pytest
from dem_helpers import Kill, small_biaxial_cfg
from dem_helpers import final_frame as _final
from dem_helpers import killer as _killer

from dem.biaxial import run_biaxial
from dem.checkpoint import load_checkpoint
from dem.cli import main, resume_run


@pytest.mark.parametrize("kill_stage", ["consolidation", "shearing"])
def test_resume_after_kill_is_bitwise_identical(tmp_path, kill_stage):
    # consolidation case: checkpoints every 400 steps; shearing case: by wall time (here
    # at every history chunk), which must not change the trajectory either
    ck = ({"checkpoint_every": 400} if kill_stage == "consolidation"
          else {"checkpoint_every": 0, "checkpoint_every_s": 1e-9})
    cfg = small_biaxial_cfg(output={"history_every": 100, **ck},
                            loading={"final_strain": 0.01})
    ref = _final(run_biaxial(cfg, tmp_path / "ref", progress=False))
    cons_steps = (int(ref["history"]["stage"].tolist().index(1)) - 1) * 100
    kill_at = 1250 if kill_stage == "consolidation" else cons_steps + 650
    assert kill_at < len(ref["history"]["t"]) * 100

    from dem.biaxial import BiaxialTest
    test = BiaxialTest(cfg, tmp_path / "cut", progress=False).start()
    test.sim.hooks.append(_killer(kill_at))
    with pytest.raises(Kill):
        test.run()                   # interrupted: the checkpoint remains, no partial file
    assert not (tmp_path / "cut" / "dem.h5").exists()
    assert not list((tmp_path / "cut").glob("*.partial"))
    assert load_checkpoint(tmp_path / "cut")[1]["sim"]["step_count"] < kill_at
    if kill_stage == "consolidation":   # the Python API
        path = resume_run(tmp_path / "cut", progress=False)
    else:                               # the command line
        assert main(["resume", str(tmp_path / "cut"), "--no-progress"]) == 0
        path = tmp_path / "cut" / "dem.h5"
    got = _final(path)
    assert got["n_frames"] == ref["n_frames"] and got["t"] == ref["t"]
    for key in ("x", "v", "phi", "omega", "force", "pair"):
        assert np.array_equal(got[key], ref[key]), key
    for key, val in ref["history"].items():
        assert np.array_equal(got["history"][key], val), key
    assert not (tmp_path / "cut" / "checkpoint.npz").exists()   # a finished run has none


@pytest.mark.parametrize("dim", [2, 3])
def test_membrane_checkpoint_round_trip_keeps_every_attribute(tmp_path, dim):
    """A restored membrane equals the saved one attribute by attribute (incl. the 3-d wall
    bounds a later re-identification needs), through the JSON + npz of a real checkpoint."""
    from dem.biaxial import BiaxialTest
    from dem.membrane import Membrane

    over = {} if dim == 2 else {"dim": 3, "packing": {"kind": "fcc", "nx": 6, "ny": 10,
                                                        "nz": 3}}
    test = BiaxialTest(small_biaxial_cfg(**over), tmp_path, progress=False)
    test.setup()
    test.open_writer()
    mem = test.spec.membrane
    meta, groups = load_checkpoint(test.checkpoint())
    back = Membrane.restore(meta["membrane"], groups["mem"])
    assert sorted(vars(back)) == sorted(vars(mem))
    for key, val in vars(mem).items():
        got = getattr(back, key)
        if key == "energy":
            continue   # recomputed by the next force evaluation
        if isinstance(val, list | tuple) and val and isinstance(val[0], np.ndarray):
            assert all(np.array_equal(a, b) for a, b in zip(got, val, strict=True))
        elif isinstance(val, np.ndarray):
            assert np.array_equal(got, val), key
        elif key == "bounds" and val is not None:
            assert all(np.array_equal(a, b) for a, b in zip(got, val, strict=True))
        else:
            assert got == val, key
    if dim == 3:
        assert back.bounds is not None   # the old hand-kept restore dropped them
