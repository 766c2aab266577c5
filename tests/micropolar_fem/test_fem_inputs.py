"""Inputs refused before any work and runs that fail: the element-count guard, meshes of an
unsupported order, `plot` on a bad file, and the field files of a run that fails."""

import os
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from common.config import ConfigError
from micropolar_fem.config import build_config, estimated_triangles

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_fem_probes import block_msh  # noqa: E402


def cli(*args):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "micropolar_fem", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, env=env, timeout=600)


@pytest.mark.parametrize("h,structured", [(4.0, False), (2.0, False), (4.0, True),
                                          (2.0, True)])
def test_element_estimate_matches_gmsh(h, structured):
    from mpi4py import MPI

    from micropolar_fem.mesh import rectangle_mesh

    W, H = 40.5, 79.7
    n = rectangle_mesh(W, H, h, MPI.COMM_SELF, structured).mesh.topology.index_map(2).size_global
    assert estimated_triangles(W, H, h, structured) == pytest.approx(n, rel=0.05)


def test_tiny_element_size_refused_before_meshing(tmp_path):
    """geometry.h = 1e-4 would be ~7e11 triangles: exit 2 at once, naming geometry.h, the
    estimate and the limit, nothing written."""
    cfg = tmp_path / "c.toml"
    cfg.write_text("[geometry]\nh = 1e-4\n")
    out = tmp_path / "o"
    t = time.perf_counter()
    r = cli("run", cfg, "--out", out)
    assert time.perf_counter() - t < 120  # no mesh attempt (gmsh ran for minutes)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    msg = r.stderr.strip().splitlines()[-1]
    assert "geometry.h" in msg and "geometry.max_elements = 500000" in msg
    est = estimated_triangles(40.5, 79.7, 1e-4, False)
    assert f"{est:.3g}" in msg
    assert not out.exists()


def test_max_elements_forces_a_fine_mesh():
    with pytest.raises(ConfigError) as err:
        build_config({"geometry": {"h": 0.05}})
    assert err.value.field == "geometry.h"
    cfg = build_config({"geometry": {"h": 0.05, "max_elements": 4_000_000}})
    assert estimated_triangles(40.5, 79.7, 0.05, False) < cfg["geometry"]["max_elements"]
    with pytest.raises(ConfigError) as err:
        build_config({"geometry": {"max_elements": 0}})
    assert err.value.field == "geometry.max_elements"


def test_sampling_grid_guard_on_the_biaxial_specimen():
    with pytest.raises(ConfigError) as err:
        build_config({"output": {"grid_spacing": 0.01}})
    assert err.value.field == "output.grid_spacing"


def test_third_order_mesh_refused(tmp_path):
    msh = block_msh(tmp_path / "b3.msh", size=5.0, order=3)
    out = tmp_path / "o"
    r = cli("run", "--mesh", msh, "--out", out)
    assert r.returncode == 2 and "order 1 or 2" in r.stderr and "order 3" in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("content", [b"", os.urandom(4096), b"\x89HDF\r\n\x1a\n" + bytes(600)])
def test_plot_of_a_bad_file_writes_nothing(tmp_path, content):
    src = tmp_path / "fem.h5"
    src.write_bytes(content)
    out = tmp_path / "pngs"
    r = cli("plot", src, "--out", out)
    assert r.returncode == 2 and "fem.h5" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_plot_of_an_hdf5_file_that_is_not_fem_h5(tmp_path):
    src = tmp_path / "other.h5"
    with h5py.File(src, "w") as f:
        f["x"] = np.arange(3)
    out = tmp_path / "pngs"
    r = cli("plot", src, "--out", out)
    assert r.returncode == 2 and "readable fem.h5" in r.stderr
    assert not out.exists()


ELASTIC = {"material": {"model": "elastic"}, "geometry": {"h": 8.0},
           "loading": {"axial_strain": 0.004, "n_steps": 4},
           "output": {"grid_spacing": 4.0, "checkpoint_every": 0}}


def _failing_writes(monkeypatch, fail_at: int):
    """FieldOutput.write raises on its fail_at-th call (a full disk, say)."""
    from micropolar_fem import output

    calls = {"n": 0}
    orig = output.FieldOutput.write

    def write(self, t):
        calls["n"] += 1
        if calls["n"] == fail_at:
            raise OSError("no space left on device")
        orig(self, t)

    monkeypatch.setattr(output.FieldOutput, "write", write)


def test_failed_run_leaves_no_partial_result(tmp_path, monkeypatch):
    """A completed run, then a new one in the same folder that fails at its second field
    write: the folder holds neither the old run's results nor the new run's partial field
    files, nothing that reads as a result of the new config."""
    from micropolar_fem.run import run

    out = tmp_path / "o"
    assert run(build_config(ELASTIC), out, verbose=False).completed
    assert (out / "fem.h5").is_file() and (out / "fields.xdmf").is_file()
    _failing_writes(monkeypatch, 2)
    second = dict(ELASTIC, loading={"axial_strain": 0.006, "n_steps": 4})
    with pytest.raises(OSError):
        run(build_config(second), out, verbose=False)
    assert sorted(p.name for p in out.iterdir()) == []


def test_failure_after_a_checkpoint_keeps_what_resumes(tmp_path, monkeypatch):
    """With a checkpoint the field files and fem.h5 (complete = false) stay, and a resume
    finishes the run with the same load curve and probe history as an uninterrupted one."""
    from micropolar_fem.run import run

    user = dict(ELASTIC, output={"grid_spacing": 4.0, "checkpoint_every": 2},
                probes={"mid": {"line": [[0.0, 40.0], [40.5, 40.0]], "n": 7}})
    full = run(build_config(user), tmp_path / "ref", verbose=False)
    _failing_writes(monkeypatch, 4)  # step 3, after the checkpoint of step 2
    out = tmp_path / "o"
    with pytest.raises(OSError):
        run(build_config(user), out, verbose=False)
    with h5py.File(out / "fem.h5") as f:
        assert not f.attrs["complete"] and len(f["steps"]) == 3
    assert (out / "fields.xdmf").is_file()
    monkeypatch.undo()
    res = run(build_config(user), out, verbose=False, resume=True)
    assert res.completed
    assert np.array_equal(res.curve["axial_stress"], full.curve["axial_stress"])
    with h5py.File(out / "fem.h5") as f, h5py.File(tmp_path / "ref/fem.h5") as g:
        assert f["probes/mid/T"].shape == (5, 7, 2, 2)
        for k in ("T", "u", "step"):
            assert np.array_equal(f["probes/mid"][k][:], g["probes/mid"][k][:]), k
