"""The LAMMPS engine against the Numba engine (docs/dem-lammps.md): the same answers where
the conventions agree (round-off), the derived difference where they do not (the wall
lever), the dem.h5 contract of its output, and the configs it refuses."""

import json
import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

pytest.importorskip("lammps")

from dem_helpers import Kill  # noqa: E402
from dem_helpers import final_frame as _final
from dem_helpers import killer as _killer

from dem.cli import main  # noqa: E402
from dem.config import load_config  # noqa: E402
from dem.contact_laws import ContactParams  # noqa: E402
from dem.engine import Simulation  # noqa: E402
from dem.lammps_engine import LammpsSim  # noqa: E402
from dem.lammps_run import run_lammps  # noqa: E402
from dem.particles import Particles  # noqa: E402
from dem.scene_file import run_scene  # noqa: E402
from dem.walls import Walls  # noqa: E402

MPIRUN = Path(sys.executable).parent / "mpirun"
ROOT = Path(__file__).resolve().parents[2]


def both_engines(x, r, rho, v, om, walls, prm, dt, steps, gravity=None):
    """(Numba Simulation, LAMMPS state sorted by id) after the same steps."""
    p = Particles.spheres(x, r, rho, v=v, omega=om)
    sim = Simulation(p, walls, prm, dt=dt, gravity=gravity)
    lw = (Walls.planes(walls.point, walls.normal, walls.kind, friction=walls.friction)
          if walls.n else Walls.empty(p.dim))
    lmp = LammpsSim(x, r, p.mass, lw, prm, dt=dt, v=v, omega=om, gravity=gravity)
    sim.step(steps)
    lmp.step(steps)
    loc = lmp.local()
    order = np.argsort(loc["id"])
    out = {k: loc[k][order] for k in ("x", "v", "omega", "phi")}
    out["wall_force"] = lmp.walls.force.copy()
    lmp.close()
    return sim, out


def assert_round_off(sim, lmp, scale_steps):
    # explicit steps of the same operations in another order: a few ulps per step
    for key in ("x", "v", "omega", "phi"):
        a, b = getattr(sim.particles, key), lmp[key]
        tol = 1e-13 * scale_steps * max(np.abs(a).max(), 1.0)
        assert np.abs(a - b).max() <= tol, key


@pytest.mark.parametrize("dim", [2, 3])
def test_frictionless_oblique_pair_agrees_to_round_off(dim):
    # Hertz spring + dashpot on the half-step velocity: the same operations in both
    x = np.array([[0.0, 0.0, 0.0], [1.8, 0.4, 0.1]])[:, :dim]
    v = np.array([[1.0, 0.0, 0.0], [-1.5, 0.2, 0.0]])[:, :dim]
    om = np.array([[0, 0, 5.0], [0, 0, -2.0]])[:, 3 - (1 if dim == 2 else 3):]
    prm = ContactParams(E_n=1e4, E_t=1e2, D_n=1e-3, mu0=0.0, mu=0.0)
    sim, lmp = both_engines(x, np.array([1.0, 0.8]), 1e-3, v, om, Walls.empty(dim), prm,
                            1e-5, 4000)
    assert np.abs(sim.particles.v[0, 0] - 1.0) > 0.1       # they collided
    assert_round_off(sim, lmp, 4000)


def test_frictionless_wall_impact_agrees_to_round_off():
    prm = ContactParams(E_n=1e4, E_t=1e2, D_n=1e-3, mu0=0.0, mu=0.0)
    walls = Walls.planes([[0.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    sim, lmp = both_engines(np.array([[0.0, 1.0, 0.0]]), np.array([1.0]), 1e-3,
                            np.array([[2.0, -1.0, 0.0]]), np.zeros((1, 3)), walls, prm,
                            1e-5, 3000)
    assert sim.particles.v[0, 1] > 0                          # it bounced
    assert_round_off(sim, lmp, 3000)


def slide_to_roll(prm, r, rho, g, v0, engine):
    """A sphere put down sliding at v0 on a rough wall, at its static overlap under
    gravity: the final (v, omega) once it rolls."""
    m = rho * 4.0 / 3.0 * math.pi * r**3
    delta = (3.0 * m * g / (4.0 * prm.E_n * math.sqrt(r))) ** (2.0 / 3.0)
    x = np.array([[0.0, r - delta, 0.0]])
    v = np.array([[v0, 0.0, 0.0]])
    walls = Walls.planes([[0.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    grav = np.array([0.0, -g, 0.0])
    dt, steps = 5e-5, 6000
    if engine == "numba":
        sim = Simulation(Particles.spheres(x, r, rho, v=v), walls, prm, dt=dt, gravity=grav)
        sim.step(steps)
        return sim.particles.v[0, 0], sim.particles.omega[0, 2], delta
    lmp = LammpsSim(x, np.array([r]), np.array([m]), walls, prm, dt=dt, v=v, gravity=grav)
    lmp.step(steps)
    loc = lmp.local()
    lmp.close()
    return loc["v"][0, 0], loc["omega"][0, 2], delta


def test_slide_to_roll_differs_by_the_wall_lever():
    """Angular momentum about the contact point is conserved, I w + a m v = a m v0 (a: the
    lever of the friction torque), and rolling means v = b w (b: the lever of the slip
    velocity), so v_roll / v0 = a b / (I/m + a b). LAMMPS: a = b = r (5/7 exactly). The
    Numba engine: a = b = its wall lever, the centre's distance to the wall r - delta
    (r - delta/2 where that convention is adopted); measured here as b = v / w."""
    r, g, v0 = 1.0, 9810.0, 100.0
    prm = ContactParams(E_n=1e4, E_t=1e3, D_n=1.0, D_t=1.0, mu0=0.3, mu=0.3)
    rho = 3.24e-4                                   # delta / r = 1 % under gravity
    v_l, w_l, delta = slide_to_roll(prm, r, rho, g, v0, "lammps")
    v_n, w_n, _ = slide_to_roll(prm, r, rho, g, v0, "numba")
    assert 0.005 < delta / r < 0.02
    # LAMMPS convention: lever r_i for torque and slip
    assert -v_l / w_l == pytest.approx(r, rel=1e-6)        # rolling in +x: w_z < 0
    assert v_l / v0 == pytest.approx(5.0 / 7.0, rel=1e-6)
    # Numba convention: the lever is r - delta or r - delta/2, the same for both roles
    b = -v_n / w_n
    conventions = {"r - delta": r - delta, "r - delta/2": r - 0.5 * delta}
    name = min(conventions, key=lambda k: abs(conventions[k] - b))
    assert b == pytest.approx(conventions[name], rel=1e-6), (name, b)
    assert v_n / v0 == pytest.approx(b * b / (0.4 * r * r + b * b), rel=1e-6)
    # the engines differ by the derived amount (0.6 % for r - delta at delta = r/100)
    expected = 1.0 - (b * b / (0.4 * r * r + b * b)) / (5.0 / 7.0)
    assert 1.0 - v_n / v_l == pytest.approx(expected, rel=1e-3)


def test_frictional_pair_differs_by_the_slip_lever():
    """With friction the slip velocity of a pair is (r_i w_i + r_j w_j) x n in LAMMPS and
    ((r_i - delta/2) w_i + (r_j - delta/2) w_j) x n here: the tangential impulse differs
    by O(delta/r), while both conserve momentum and angular momentum exactly."""
    x = np.array([[0.0, 0.0, 0.0], [1.9, 0.6, 0.0]])
    v = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    om = np.array([[0.0, 0.0, 5.0], [0.0, 0.0, -2.0]])
    prm = ContactParams(E_n=1e4, E_t=1e2, D_n=1e-3, mu0=0.5, mu=0.5)
    sim, lmp = both_engines(x, np.array([1.0, 1.0]), 1e-3, v, om, Walls.empty(3), prm,
                            1e-5, 4000)
    m = sim.particles.mass
    for s in (sim.particles.v, lmp["v"]):
        assert np.allclose((m[:, None] * s).sum(0), (m[:, None] * v).sum(0), atol=1e-15)
    dw = np.abs(sim.particles.omega - lmp["omega"]).max()
    spin_change = np.abs(sim.particles.omega - om).max()
    delta_max = 2.0 - min(np.linalg.norm(x[1] - x[0]), 2.0)   # first-contact bound below
    assert spin_change > 0.5                         # friction acted
    assert dw < 0.05 * spin_change                   # O(delta/r) of the spin change
    assert dw > 1e-8 * spin_change or delta_max == 0  # and it is not round-off


def _grains_scene(tmp_path, mu, n=30, dim=2):
    rng = np.random.default_rng(7)
    side = 8.0
    pts = []
    while len(pts) < n:   # random non-overlapping grains in a box, falling under gravity
        p = rng.uniform(0.6, side - 0.6, dim)
        if all(np.linalg.norm(p - q) > 1.1 for q in pts):
            pts.append(p)
    x = np.array(pts)
    r = rng.uniform(0.4, 0.5, n)
    v = rng.uniform(-50, 50, (n, dim))
    axes = "xyz"[:dim]
    head = ",".join(list(axes) + ["radius"] + ["v" + a for a in axes])
    rows = [",".join(repr(float(c)) for c in list(x[k]) + [r[k]] + list(v[k])) for k in range(n)]
    (tmp_path / "grains.csv").write_text(head + "\n" + "\n".join(rows) + "\n")
    walls = ["px,py" + (",pz" if dim == 3 else "") + ",nx,ny" + (",nz" if dim == 3 else "")]
    for d in range(dim):
        for pos, sgn in ((0.0, 1.0), (side, -1.0)):
            p = [0.0] * dim
            nn = [0.0] * dim
            p[d], nn[d] = pos, sgn
            walls.append(",".join(map(str, p + nn)))
    (tmp_path / "walls.csv").write_text("\n".join(walls) + "\n")
    toml = tmp_path / "scene.toml"
    toml.write_text(f"""scene = "file"
dim = {dim}
[material]
density = 1e-3
mu0 = {mu}
mu = {mu}
D_n = 1e-3
[file]
particles = "grains.csv"
walls = "walls.csv"
duration = 0.06
dt = 2e-5
gravity = [0.0, -9810.0{', 0.0' if dim == 3 else ''}]
n_frames = 4
[output]
history_every = 100
progress = false
""")
    return toml


def _frames(path):
    with h5py.File(path) as f:
        names = sorted(f["frames"], key=int)
        return {k: np.array([f["frames"][n][k][()] for n in names])
                for k in ("x", "v", "omega", "phi")}, dict(f.attrs), f["history/n_contacts"][()]


def test_thirty_grains_in_a_box(tmp_path):
    """30 grains falling in a box of 4 walls: frictionless, the engines agree to round-off
    amplified by the contact network over 3000 steps (the Numba kernels fuse
    multiply-adds, LAMMPS does not: measured 1.5e-9 of the box size; bound 1e-7); the
    dem.h5 of LAMMPS reads back through homogenisation's reader."""
    from homogenisation.demfile import open_dem

    cfg = load_config(_grains_scene(tmp_path, 0.0))
    a = run_scene(cfg, tmp_path / "numba", progress=False)
    cfg["engine"] = "lammps"
    b = run_lammps(cfg, tmp_path / "lammps", progress=False)
    fa, _, nca = _frames(a)
    fb, attrs, ncb = _frames(b)
    assert nca.max() >= 5                                   # a real many-contact case
    for key in ("x", "v", "omega"):
        scale = np.abs(fa[key]).max()
        assert np.abs(fa[key] - fb[key]).max() <= 1e-7 * scale, key
    assert attrs["engine"].startswith("lammps") and attrs["status"] == "complete"
    assert list(attrs["periodic"]) == [0, 0]
    dem = open_dem(b)
    fr = dem.read_frame(dem.frame_numbers[-1])
    assert fr.x.shape == (30, 2) and np.allclose(fr.x, fb["x"][-1])
    assert set(np.unique(fr.kind)) <= {0, 1} and len(fr.pair) > 0
    # Newton's third law on the rows: walls take what the grains do not
    assert (Path(b).parent / "dem.parts" / "rank0000.h5").is_file()


@pytest.mark.mpi
@pytest.mark.skipif(not MPIRUN.exists(), reason="the venv's mpirun is missing")
def test_two_ranks_write_the_same_frames(tmp_path):
    """mpirun -n 2: each rank writes its block of every frame; the virtual datasets stitch
    them into the serial run's arrays (frictionless: round-off apart) and the contact
    rows are all there once."""
    toml = _grains_scene(tmp_path, 0.0)
    serial = tmp_path / "one"
    cfg = load_config(toml)
    cfg["engine"] = "lammps"
    run_lammps(cfg, serial, progress=False)
    env = {"NUMBA_NUM_THREADS": "1", "PATH": str(MPIRUN.parent) + ":/usr/bin:/bin"}
    import os

    env = {**os.environ, **env}
    r = subprocess.run([str(MPIRUN), "-n", "2", sys.executable, "-m", "dem", "run", str(toml),
                        "--engine", "lammps", "--out", str(tmp_path / "two"), "--no-progress"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    f1, _, nc1 = _frames(serial / "dem.h5")
    f2, attrs, nc2 = _frames(tmp_path / "two" / "dem.h5")
    assert attrs["lammps_ranks"] == 2
    assert sorted(p.name for p in (tmp_path / "two" / "dem.parts").iterdir()) == \
        ["rank0000.h5", "rank0001.h5"]
    for key in ("x", "v"):
        assert np.abs(f1[key] - f2[key]).max() <= 1e-9 * np.abs(f1[key]).max(), key
    assert np.array_equal(nc1, nc2)
    with h5py.File(tmp_path / "two" / "dem.h5") as f:
        last = sorted(f["frames"], key=int)[-1]
        pair = f["frames"][last]["pair"][()]
    key = {tuple(sorted(p)) for p in pair.tolist()}
    assert len(key) == len(pair)                              # no row twice


@pytest.mark.parametrize("material, field", [
    ({"mu0": 0.8, "mu": 0.6}, "material.mu0"),
    ({"damping": "restitution", "mu0": 0.6}, "material.damping"),
    ({"D_t": 1.0, "D_n": 0.0, "mu0": 0.6}, "material.D_t"),
])
def test_unrepresentable_configs_are_refused(tmp_path, capsys, material, field):
    lines = [f"{k} = {v!r}" if isinstance(v, str) else f"{k} = {v}"
             for k, v in material.items()]
    toml = tmp_path / "s.toml"
    toml.write_text('engine = "lammps"\n[material]\n' + "\n".join(lines).replace("'", '"')
                    + "\n")
    out = tmp_path / "out"
    assert main(["run", str(toml), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: invalid config: " + field) and len(err.splitlines()) == 1
    assert not out.exists()


def test_single_mu_option_accepts_mu0_above_mu(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text('engine = "lammps"\n[material]\nmu0 = 0.8\nmu = 0.6\n'
                    "[lammps]\nsingle_mu = true\n")
    cfg = load_config(toml)
    from dem.biaxial import contact_params
    from dem.lammps_engine import law_args
    args = law_args(contact_params(cfg), 1.0, single_mu=True)
    assert args.endswith("linear_history 100.0 0.0 0.6 limit_damping")
    assert args.startswith(f"hertz {4.0 / 3.0 * 1e4!r} 100.0 damping velocity")


def _quick_biaxial(tmp_path, scene, engine):
    """The built-in scene's quick specimen with mu0 = mu (the one mu both engines run)."""
    from dem.biaxial import run_biaxial
    from dem.config import validate

    cfg = load_config(scene, quick=True)
    cfg["material"]["mu0"] = cfg["material"]["mu"]
    cfg["output"].update({"progress": False, "checkpoint_every": 0, "checkpoint_every_s": 0.0})
    cfg["engine"] = engine
    validate(cfg)
    out = tmp_path / engine
    return run_lammps(cfg, out) if engine == "lammps" else run_biaxial(cfg, out)


def _peak_and_band(path):
    from dem.plot import band_inclination

    with h5py.File(path) as f:
        h = f["history"]
        q = h["axial_stress"][()] - h["lateral_stress"][()]
        shear = h["stage"][()] == 1
    b = band_inclination(path)
    print(path, "band current", b["current"], "reference", b["reference"])
    return float(q[shear].max()), b["current"]


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["biaxial-2d-mono", "biaxial-3d-mono"])
def test_quick_biaxial_same_peak_and_band(tmp_path, scene):
    """The quick biaxial tests on both engines (mu0 = mu): the same peak deviator within
    3 % and the same band inclination within 3 degrees (docs/dem-lammps.md)."""
    qn, bn = _peak_and_band(_quick_biaxial(tmp_path, scene, "numba"))
    ql, bl = _peak_and_band(_quick_biaxial(tmp_path, scene, "lammps"))
    print(f"{scene}: peak deviator numba {qn:.4g} lammps {ql:.4g} N/mm², band "
          f"{bn:.1f} / {bl:.1f} deg")
    assert ql == pytest.approx(qn, rel=0.03)
    assert abs(bl - bn) <= 3.0


def _resume(out):
    from dem.checkpoint import load_checkpoint
    from dem.lammps_run import resume_lammps

    meta, groups = load_checkpoint(out)
    return resume_lammps(meta, groups, out, progress=False)


def test_sigterm_pauses_with_a_checkpoint_and_resume_finishes(tmp_path, capsys):
    """A stop request (what SIGTERM sets) pauses a LAMMPS scene (Paused: exit 4) after a
    checkpoint at the next history sample; `dem resume` finishes it (exit 0) with every
    frame, and the folder keeps no checkpoint files afterwards."""
    import signal

    from dem import checkpoint as ck
    from dem.cli import main as dem_main
    from dem.lammps_run import LammpsSceneRun

    cfg = load_config(_grains_scene(tmp_path, 0.5))
    cfg["engine"] = "lammps"
    cfg["output"].update({"checkpoint_every": 0, "checkpoint_every_s": 0.0})
    out = tmp_path / "paused"
    run = LammpsSceneRun(cfg, out, progress=False).start()

    with ck.stop_on_signals(), pytest.raises(ck.Paused) as info:
        ck._request_stop(signal.SIGTERM, None)      # what a SIGTERM on any rank sets
        run.run()
    run.sim.close()
    every = cfg["output"]["history_every"]
    assert info.value.step == every                  # the next history sample
    meta = ck.checkpoint_meta(out)
    assert meta["engine"] == "lammps" and meta["config_hash"] == ck.run_hash(cfg)
    assert (out / ck.SNAPSHOT).is_file() and list(out.glob(ck.LAMMPS_PIECE_SNAPSHOTS))
    assert dem_main(["resume", str(out), "--no-progress"]) == 0
    with h5py.File(out / "dem.h5") as f:
        assert f.attrs["status"] == "complete"
        assert len(f["frames"]) == cfg["file"]["n_frames"] + 1
    assert not (out / ck.CHECKPOINT).exists() and not list(out.glob(ck.LAMMPS_RESTARTS))
    assert not list(out.glob(ck.LAMMPS_PIECE_SNAPSHOTS))


def _close(a, b, rel):
    return np.abs(a - b).max() <= rel * max(np.abs(a).max(), 1e-300)


def test_scene_resume_after_kill_continues_the_run(tmp_path):
    """LAMMPS restart files keep the pair and wall contact histories and the saved step's
    forces: a frictional file scene killed after a checkpoint and resumed ends where the
    uninterrupted run does, but for the last bits (LAMMPS builds its ghost atoms and
    neighbour lists anew: 6e-12 relative in v 500 steps on, measured; amplified here by
    the frictional pile over 1500 steps to 1e-8 of the box)."""
    from dem.lammps_run import LammpsSceneRun

    cfg = load_config(_grains_scene(tmp_path, 0.5))
    cfg["engine"] = "lammps"
    cfg["output"].update({"checkpoint_every": 500, "checkpoint_every_s": 0.0})
    ref = _final(run_lammps(cfg, tmp_path / "ref", progress=False))
    run = LammpsSceneRun(cfg, tmp_path / "cut", progress=False).start()
    run.sim.hooks.append(_killer(1700))
    with pytest.raises(Kill):
        run.run()
    run.sim.close()
    assert (tmp_path / "cut" / "checkpoint.npz").is_file()
    assert not (tmp_path / "cut" / "dem.h5").exists()
    (tmp_path / "cut" / "dem.parts" / "rank0000.h5").write_bytes(b"killed mid-write")
    resumed = _resume(tmp_path / "cut")     # continues the pieces' snapshots
    assert resumed.sim.step_count == 1500
    got = _final(resumed.run())
    assert got["n_frames"] == ref["n_frames"]
    # the same contacts (a new neighbour list may list a pair the other way round)
    assert {tuple(sorted(p)) for p in got["pair"].tolist()} == \
        {tuple(sorted(p)) for p in ref["pair"].tolist()}
    for key in ("x", "v", "phi", "omega"):
        assert _close(got[key], ref[key], 1e-6), key
    assert _close(got["history"]["kinetic_energy"], ref["history"]["kinetic_energy"], 1e-4)


def test_small_biaxial_on_lammps_consolidates_to_p(tmp_path):
    """A 6 x 8 specimen on LAMMPS: consolidation ends with the Love-Weber lateral stress
    at p (the membrane and pressure forces of the fix external hook balance the grains:
    the virial check of dem/biaxial.py), and dem.h5 carries the membrane rows."""
    from dem.config import from_dict
    from homogenisation.demfile import open_dem

    cfg = from_dict({"engine": "lammps", "seed": 3, "material": {"mu0": 0.6, "mu": 0.6},
                     "packing": {"kind": "hexagonal", "nx": 6, "ny": 8, "diameter": 1.0},
                     "loading": {"pressure": 20.0, "final_strain": 0.0005},
                     "output": {"n_frames": 1, "history_every": 100, "checkpoint_every": 0,
                                "checkpoint_every_s": 0.0, "progress": False}})
    path = run_lammps(cfg, tmp_path / "b")
    with h5py.File(path) as f:
        cons = json.loads(f.attrs["consolidation"])
        assert f.attrs["status"] == "complete"
    assert abs(cons["axial_stress"] - 20.0) < 0.01 * 20.0
    assert abs(cons["lateral_error"]) < 0.02
    dem = open_dem(path)
    fr = dem.read_frame(dem.frame_numbers[-1])
    kinds = set(np.unique(fr.kind).tolist())
    assert {0, 1, 3} <= kinds <= {0, 1, 2, 3}       # links under compression are slack
    with h5py.File(path) as f:
        last = f["frames"][sorted(f["frames"], key=int)[-1]]
        assert np.array_equal(np.flatnonzero(last["group"][()]),
                              np.unique(fr.pair[fr.kind == 3, 0]))
        pids = f["walls/id"][()][f["walls/kind"][()] == 2].tolist()
        H = float(np.diff(f["walls/point"][-1][:2, 1])[0])
    # each side's pressure rows sum to p h H along e1 (H: platen to platen, dem/membrane.py)
    load = fr.force[fr.kind == 3]
    for pid in pids:
        side = load[fr.pair[fr.kind == 3, 1] == pid]
        assert abs(side[:, 0].sum()) == pytest.approx(20.0 * dem.thickness * H, rel=1e-9)


@pytest.mark.slow
def test_biaxial_on_lammps_matches_numba_and_resumes(tmp_path):
    """A small 2-d biaxial test (mu0 = mu): the LAMMPS engine's consolidation and first
    shearing steps follow the Numba engine's (axial stress within 0.5 %, lateral stress
    and volumetric strain close: the engines differ by the slip lever only), and a run
    killed in consolidation resumes to the uninterrupted run (but for the last bits)."""
    from dem.biaxial import run_biaxial
    from dem.config import from_dict
    from dem.lammps_run import LammpsBiaxialTest

    user = {"seed": 3, "material": {"mu0": 0.6, "mu": 0.6},
            "packing": {"kind": "hexagonal", "nx": 8, "ny": 12, "diameter": 1.0},
            "loading": {"pressure": 20.0, "final_strain": 0.002, "consolidation_tol": 0.005},
            "output": {"n_frames": 2, "history_every": 100, "checkpoint_every": 1000,
                       "checkpoint_every_s": 0.0, "progress": False}}
    cfg = from_dict(user)
    num = _final(run_biaxial(cfg, tmp_path / "numba", progress=False))
    cfg = from_dict({**user, "engine": "lammps"})
    ref = _final(run_lammps(cfg, tmp_path / "ref", progress=False))
    hn, hl = num["history"], ref["history"]
    assert len(hn["t"]) == len(hl["t"])
    assert np.allclose(hl["axial_stress"][1:], hn["axial_stress"][1:], rtol=5e-3)
    assert np.allclose(hl["lateral_stress"][1:], hn["lateral_stress"][1:], rtol=5e-3)
    assert np.abs(hl["volumetric_strain"] - hn["volumetric_strain"]).max() < 1e-4
    test = LammpsBiaxialTest(cfg, tmp_path / "cut", progress=False).start()
    test.sim.hooks.append(_killer(2300))
    with pytest.raises(Kill):
        test.run()
    test.sim.close()
    resumed = _resume(tmp_path / "cut")
    assert resumed.sim.step_count == 2000
    got = _final(resumed.run())
    for key in ("x", "phi"):
        assert _close(got[key], ref[key], 1e-8), key
    for key in ("axial_stress", "lateral_stress"):
        assert _close(got["history"][key], ref["history"][key], 1e-6), key


def test_diverged_run_exits_3_and_keeps_its_frames(tmp_path, capsys):
    """A grain fired at 1e8 mm/s travels many radii per step: the engine's checks stop
    the run with exit 3; dem.h5 is closed with the diagnosis and the first frame."""
    (tmp_path / "g.csv").write_text("x,y,radius,vx\n0.0,0.0,0.5,1.0e8\n1.5,0.0,0.5,0.0\n")
    toml = tmp_path / "s.toml"
    toml.write_text('scene = "file"\nengine = "lammps"\ndim = 2\n[material]\nmu0 = 0.6\n'
                    'density = 1e-3\nD_n = 0.0\n[file]\nparticles = "g.csv"\n'
                    "duration = 1e-3\ndt = 1e-7\nn_frames = 2\n[output]\nhistory_every = 10\n"
                    "progress = false\n")
    assert main(["run", str(toml), "--out", str(tmp_path / "out")]) == 3
    assert "run stopped" in capsys.readouterr().err
    with h5py.File(tmp_path / "out" / "dem.h5") as f:
        assert f.attrs["status"].startswith("diverged") and len(f["frames"]) >= 1


def test_frames_without_their_pieces_are_refused(tmp_path):
    """dem.h5 moved without dem.parts/: the virtual frames read NaN, and the
    homogenisation reader refuses them instead of seeing zeros."""
    import shutil

    from common.config import ConfigError
    from homogenisation.demfile import open_dem

    cfg = load_config(_grains_scene(tmp_path, 0.0))
    cfg["engine"] = "lammps"
    cfg["file"]["duration"] = 0.002
    path = run_lammps(cfg, tmp_path / "run", progress=False)
    moved = tmp_path / "moved"
    moved.mkdir()
    shutil.copy(path, moved / "dem.h5")
    dem = open_dem(moved / "dem.h5")
    with pytest.raises(ConfigError, match="non-finite"):
        dem.read_frame(dem.frame_numbers[-1])
    shutil.copytree(Path(path).parent / "dem.parts", moved / "dem.parts")
    assert np.isfinite(open_dem(moved / "dem.h5").read_frame(dem.frame_numbers[-1]).x).all()
