"""The generic scene from files: a two-grain collision read from CSV (and HDF5)."""

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from dem.cli import main
from dem.config import load_config
from dem.scene_file import read_particles, run_scene

ROOT = Path(__file__).resolve().parents[2]


def _write_scene(tmp_path, csv_text, duration=6e-4, dim=2, extra="", output="history_every = 2"):
    (tmp_path / "grains.csv").write_text(csv_text)
    toml = tmp_path / "scene.toml"
    toml.write_text(f"""scene = "file"
dim = {dim}
[material]
density = 2.6e-9
mu0 = 0.8
mu = 0.6
D_n = 0.0
[file]
particles = "grains.csv"
duration = {duration}
n_frames = 10
{extra}
[output]
{output}
progress = false
""")
    return toml


def test_two_particle_collision_conserves_momentum(tmp_path):
    # unequal grains, oblique impact with spin: friction acts and rotations change
    csv_text = ("x,y,radius,vx,vy,omega,density\n"
                "0.0,0.0,0.5,1000.0,50.0,300.0,2.6e-9\n"
                "1.2,0.3,0.3,-800.0,0.0,0.0,5.0e-9\n")
    cfg = load_config(_write_scene(tmp_path, csv_text))
    path = run_scene(cfg, tmp_path / "out", progress=False)
    with h5py.File(path) as f:
        p = f["history/momentum"][()]
        L = f["history/angular_momentum"][()][:, 0]
        ke = f["history/kinetic_energy"][()]
        nc = f["history/n_contacts"][()]
        frames = sorted(f["frames"], key=int)
        v0 = f["frames"][frames[0]]["v"][()]
        v1 = f["frames"][frames[-1]]["v"][()]
    assert nc.max() == 1 and nc[-1] == 0           # they collided and separated
    assert np.allclose(p, p[0], rtol=0, atol=1e-12 * np.abs(p[0]).max())
    assert np.allclose(L, L[0], rtol=0, atol=1e-12 * np.abs(L[0]))
    assert ke[-1] < ke[0]                          # friction dissipates (no dashpot here)
    assert v1[0, 0] < v0[0, 0] and v1[1, 0] > v0[1, 0]


def test_head_on_elastic_collision_swaps_velocities_via_cli(tmp_path):
    csv_text = "x,y,radius,vx\n0.0,0.0,0.5,500.0\n1.5,0.0,0.5,-500.0\n"
    toml = _write_scene(tmp_path, csv_text, duration=1.2e-3)
    # the CLI entry point in-process (a subprocess would recompile Numba kernels whenever
    # the engine's sources changed, minutes on a loaded machine)
    assert main(["run", str(toml), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    with h5py.File(tmp_path / "o" / "dem.h5") as f:
        v = f["frames"][sorted(f["frames"], key=int)[-1]]["v"][()]
        dt = f.attrs["dt"]
        m = f["particles/mass"][0]
    # equal masses, no damping, central impact: the velocities exchange (Hertz is elastic);
    # velocity Verlet's energy error over the impact is O((dt/t_c)^2), t_c the Hertz
    # contact duration 2.868 (m*^2 / (r* E_n^2 v))^(1/5)
    t_c = 2.868 * ((0.5 * m) ** 2 / (0.25 * 1e4**2 * 1000.0)) ** 0.2
    tol = (dt / t_c) ** 2
    assert 1e-4 < tol < 0.01
    assert v[0, 0] == pytest.approx(-500.0, rel=tol)
    assert v[1, 0] == pytest.approx(500.0, rel=tol)
    assert v[0, 0] + v[1, 0] == pytest.approx(0.0, abs=1e-9)


def test_hdf5_input_matches_csv(tmp_path):
    x = np.array([[0.0, 0.0], [1.2, 0.3]])
    with h5py.File(tmp_path / "g.h5", "w") as f:
        f["x"] = x
        f["radius"] = [0.5, 0.3]
        f["v"] = [[1.0, 0.0], [0.0, 0.0]]
    p = read_particles(tmp_path / "g.h5", 2, 2.6e-9)
    assert np.array_equal(p["x"], x) and p["omega"].shape == (2, 1)
    assert np.all(p["density"] == 2.6e-9)


def test_bad_particle_file_is_a_config_error(tmp_path):
    toml = _write_scene(tmp_path, "x,y,radius\n0.0,0.0,-0.5\n")
    res = subprocess.run([sys.executable, "-m", "dem", "run", str(toml), "--out",
                          str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 2 and "radius" in res.stderr
    assert not (tmp_path / "o").exists()


def test_divergence_stops_with_diagnosis_and_keeps_frames(tmp_path, capsys):
    # a grain fired at 1e8 mm/s travels many radii per step: the engine's blow-up check
    csv_text = "x,y,radius,vx\n0.0,0.0,0.5,1.0e8\n1.5,0.0,0.5,0.0\n"
    toml = _write_scene(tmp_path, csv_text, duration=1e-3)
    assert main(["run", str(toml), "--out", str(tmp_path / "o"), "--no-progress"]) == 3
    err = capsys.readouterr().err
    assert "diverged" in err and "particle" in err
    with h5py.File(tmp_path / "o" / "dem.h5") as f:
        assert f.attrs["status"].startswith("diverged")
        assert len(f["frames"]) >= 1
        assert np.all(np.isfinite(f["frames/000000/x"][()]))


class _Kill(Exception):
    pass


def _box_scene(tmp_path, checkpoint_every):
    """36 grains with random velocities under gravity in a 2-d box of four walls: contacts
    between grains and with the walls open and close all through the run."""
    rng = np.random.default_rng(7)
    g = np.stack(np.meshgrid(np.arange(6), np.arange(6)), -1).reshape(-1, 2) * 1.1 + 0.6
    r = rng.uniform(0.4, 0.5, len(g))
    v = rng.uniform(-2000.0, 2000.0, g.shape)
    rows = "\n".join(f"{a},{b},{c},{d},{e}" for (a, b), c, (d, e) in zip(g, r, v, strict=True))
    (tmp_path / "walls.csv").write_text("px,py,nx,ny\n0,0,0,1\n0,7.2,0,-1\n0,0,1,0\n7.2,0,-1,0\n")
    return _write_scene(tmp_path, "x,y,radius,vx,vy\n" + rows + "\n", duration=1e-3,
                        extra='walls = "walls.csv"\ngravity = [0.0, -9.81e5, 0.0]',
                        output=f"history_every = 20\ncheckpoint_every = {checkpoint_every}\n"
                        "checkpoint_every_s = 0.0")


def test_file_scene_resumes_after_a_kill_to_the_same_bits(tmp_path):
    """Killed mid-run and resumed with `dem resume`, a file scene ends bitwise equal to the
    uninterrupted run: last frame (x, v, phi, omega, contact forces), the whole history
    (momenta included) and the frame count."""
    from dem.checkpoint import load_checkpoint
    from dem.scene_file import SceneRun

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    ref = run_scene(load_config(_box_scene(tmp_path / "a", 0)), tmp_path / "a" / "out",
                    progress=False)
    run = SceneRun(load_config(_box_scene(tmp_path / "b", 100)), tmp_path / "b" / "out",
                   progress=False).start()
    n_steps = run.n_steps
    assert n_steps > 400

    def kill(sim):
        if sim.step_count >= n_steps // 2 + 37:
            raise _Kill()

    run.sim.hooks.append(kill)
    with pytest.raises(_Kill):
        run.run()
    out = tmp_path / "b" / "out"
    assert not (out / "dem.h5").exists() and (out / "checkpoint.npz").is_file()
    assert load_checkpoint(out)[1]["sim"]["step_count"] < n_steps // 2 + 37
    assert main(["resume", str(out), "--no-progress"]) == 0
    with h5py.File(ref) as f, h5py.File(out / "dem.h5") as g:
        assert g.attrs["status"] == "complete"
        assert sorted(f["frames"]) == sorted(g["frames"])
        last = sorted(f["frames"], key=int)[-1]
        for key in ("x", "v", "phi", "omega", "force", "pair"):
            assert np.array_equal(f["frames"][last][key][()], g["frames"][last][key][()]), key
        assert sorted(f["history"]) == sorted(g["history"])
        for key in f["history"]:
            assert np.array_equal(f["history"][key][()], g["history"][key][()],
                                  equal_nan=True), key
        assert np.sum(f["history/n_contacts"][()] > 0) >= 5   # collisions all through


def test_scene_toml_selects_the_restitution_law(tmp_path):
    """material.damping = "restitution" reaches the engine: a central impact of equal grains
    rebounds with e (the Tsuji/LIGGGHTS dashpot gives e = 0.501 for e = 0.5 at this
    resolution, docs/performance.md), the paper's law with D_n = 0 with 1; a bad choice is a
    ConfigError naming the field."""
    from common.config import ConfigError

    csv_text = "x,y,radius,vx\n0.0,0.0,0.5,500.0\n1.5,0.0,0.5,-500.0\n"
    toml = _write_scene(tmp_path, csv_text, duration=1.2e-3)
    toml.write_text(toml.read_text().replace('D_n = 0.0', 'D_n = 0.0\ndamping = "restitution"'
                                             '\nrestitution = 0.5'))
    path = run_scene(load_config(toml), tmp_path / "out", progress=False)
    with h5py.File(path) as f:
        v = f["frames"][sorted(f["frames"], key=int)[-1]]["v"][()]
    e = (v[1, 0] - v[0, 0]) / 1000.0
    assert e == pytest.approx(0.5, abs=0.01)
    toml.write_text(toml.read_text().replace('"restitution"\n', '"tsuji"\n'))
    with pytest.raises(ConfigError, match="material.damping"):
        load_config(toml)
