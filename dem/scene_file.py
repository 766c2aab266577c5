"""A generic scene read from files: any experiment (a two-grain collision, a silo, a box).

Particles, CSV with a header (one row per grain) or HDF5 datasets of the same names:
    x, y, [z], radius, [vx, vy, [vz]], [omega] (2-d) or [omega_x, omega_y, omega_z] (3-d),
    [density]   (t/mm³, per grain; default material.density)
    HDF5 may instead hold 2-d arrays `x` (N x D), `v`, `omega`.
Walls (optional), CSV: px, py, [pz], nx, ny, [nz], [vx, vy, [vz]], [kind] (0 fixed, 1 platen),
    the normal pointing into the domain; or an HDF5 group `walls` with point, normal,
    velocity, kind in the particles file.
Periodic box (optional): file.periodic (one boolean per axis), file.box_lo, file.box_hi
(mm): pairs interact through their nearest images along the periodic axes (longer than
2 (2 r_max + skin)); positions are not wrapped; dem.h5 carries the box as the root
attributes box_lo, box_hi, periodic.
The contact law is the scene's [material] (one law per scene). The run lasts
file.duration seconds at file.dt (0: the engine's stable step; above the stability limit
refused) with file.gravity, writes file.n_frames frames to dem.h5 and a history of energies
and total momenta. Overlapping grains are refused, naming the pair, unless their overlap is
at most file.allow_overlap times the smaller radius (default 0: touching only).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from common.config import ConfigError
from common.h5meta import input_h5
from dem import checkpoint as ck
from dem.config import contact_params, public

TOUCH_TOL = 1e-9     # relative overlap below which two grains only touch (round-off)


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="") as f:
        rows = list(csv.reader(row for row in f if row.strip() and not row.startswith("#")))
    if len(rows) < 2:
        raise ConfigError("file.particles", str(path), "a CSV with a header and >= 1 row")
    head = [h.strip() for h in rows[0]]
    try:
        data = np.array([[float(c) for c in r] for r in rows[1:]], dtype=float)
    except ValueError as err:
        raise ConfigError(str(path), "non-numeric cell", f"numbers only ({err})") from err
    if data.shape[1] != len(head):
        raise ConfigError(str(path), f"{data.shape[1]} columns", f"{len(head)} (the header)")
    return {h: data[:, k] for k, h in enumerate(head)}


def read_particles(path: str | Path, dim: int, default_density: float) -> dict:
    """x (N, D), radius, v, omega (N, R), density as numpy arrays, validated."""
    path = Path(path)
    field = "file.particles"
    axes = "xyz"[:dim]
    rdim = 1 if dim == 2 else 3
    if path.suffix.lower() == ".csv":
        cols = _read_csv(path)
    else:
        import h5py

        with input_h5(path, field, "particles HDF5 file") as f:
            cols = {k: f[k][()] for k in f if isinstance(f[k], h5py.Dataset)}
    n = None
    if "x" in cols and np.ndim(cols["x"]) == 2:
        x = np.asarray(cols["x"], float)
    else:
        missing = [a for a in axes if a not in cols]
        if missing:
            raise ConfigError(field, str(path), f"columns {', '.join(axes)} and radius "
                              f"(missing {', '.join(missing)})")
        x = np.column_stack([cols[a] for a in axes])
    n = x.shape[0]
    if x.shape[1] != dim:
        raise ConfigError(field, str(path), f"positions with {dim} components (dim = {dim})")
    if n == 0:
        raise ConfigError(field, str(path), "at least one particle")
    if "radius" not in cols:
        raise ConfigError(field, str(path), "a radius column")
    radius = np.asarray(cols["radius"], float).reshape(n)
    if np.any(~np.isfinite(radius)) or np.any(radius <= 0):
        raise ConfigError(f"{field}:radius", float(radius.min()), "radii in (0, inf)")
    if "v" in cols and np.ndim(cols["v"]) == 2:
        v = np.asarray(cols["v"], float).reshape(n, dim)
    else:
        v = np.column_stack([cols.get("v" + a, np.zeros(n)) for a in axes])
    if "omega" in cols and np.ndim(cols["omega"]) == 2:
        om = np.asarray(cols["omega"], float).reshape(n, rdim)
    elif dim == 2:
        om = np.asarray(cols.get("omega", np.zeros(n)), float).reshape(n, 1)
    else:
        om = np.column_stack([cols.get("omega_" + a, np.zeros(n)) for a in "xyz"])
    rho = np.asarray(cols.get("density", np.full(n, default_density)), float).reshape(n)
    bad = np.flatnonzero(~(np.isfinite(rho) & (rho > 0)))
    if bad.size:
        raise ConfigError(f"{path}:density", float(rho[bad[0]]),
                          f"densities in (0, inf) (particle {bad[0]})")
    for name, arr in (("x", x), ("v", v), ("omega", om)):
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"{field}:{name}", "non-finite", "finite numbers")
    return {"x": x, "radius": radius, "v": v, "omega": om, "density": rho}


def read_walls(path: str | Path | None, dim: int, particles_path: str | Path) -> dict:
    """point, normal, velocity (W, D), kind (W,) from a CSV, or the particles HDF5's walls."""
    axes = "xyz"[:dim]
    if path:
        cols = _read_csv(Path(path))
        try:
            point = np.column_stack([cols["p" + a] for a in axes])
            normal = np.column_stack([cols["n" + a] for a in axes])
        except KeyError as err:
            raise ConfigError("file.walls", str(path), f"columns p{'/p'.join(axes)} and "
                              f"n{'/n'.join(axes)}") from err
        w = point.shape[0]
        vel = np.column_stack([cols.get("v" + a, np.zeros(w)) for a in axes])
        kind = np.asarray(cols.get("kind", np.zeros(w)), dtype=np.uint8)
    else:
        pp = Path(particles_path)
        point = np.zeros((0, dim))
        normal, vel, kind = point.copy(), point.copy(), np.zeros(0, np.uint8)
        if pp.suffix.lower() != ".csv":
            with input_h5(pp, "file.particles", "particles HDF5 file") as f:
                if "walls" in f:
                    g = f["walls"]
                    point = np.asarray(g["point"][()], float).reshape(-1, dim)
                    normal = np.asarray(g["normal"][()], float).reshape(-1, dim)
                    w = point.shape[0]
                    vel = (np.asarray(g["velocity"][()], float).reshape(w, dim)
                           if "velocity" in g else np.zeros((w, dim)))
                    kind = (np.asarray(g["kind"][()], np.uint8) if "kind" in g
                            else np.zeros(w, np.uint8))
    if len(normal) and np.any(np.linalg.norm(normal, axis=1) == 0):
        raise ConfigError("file.walls", "zero normal", "non-zero wall normals")
    return {"point": point, "normal": normal, "velocity": vel, "kind": kind}


def check_overlaps(x: np.ndarray, radius: np.ndarray, allow: float, path, box=None) -> None:
    """Refuse two grains that overlap by more than `allow` x the smaller radius (a
    duplicated row overlaps by twice its radius), naming the first such pair; in a
    periodic box (walls.PeriodicBox) through their nearest images."""
    from scipy.spatial import cKDTree

    from common.periodic import minimum_image, wrap_into_box

    if len(radius) < 2:
        return
    period = np.zeros(x.shape[1]) if box is None else box.period
    xs = x
    if np.any(period > 0):   # cKDTree's periodic box [0, L); the open axes in a wider one
        xs = wrap_into_box(x, box.lo, period) - np.where(period > 0, box.lo, x.min(0))
    size = np.where(period > 0, period, 2.0 * (np.ptp(x, axis=0) + 1.0))
    tree = cKDTree(xs, boxsize=size if np.any(period > 0) else None)
    pairs = tree.query_pairs(2.0 * float(radius.max()), output_type="ndarray")
    if not len(pairs):
        return
    i, j = pairs[:, 0], pairs[:, 1]
    delta = radius[i] + radius[j] - np.linalg.norm(minimum_image(x[i] - x[j], period),
                                                   axis=1)
    rel = delta / np.minimum(radius[i], radius[j])
    worst = np.flatnonzero(rel > max(allow, TOUCH_TOL))
    if worst.size:
        k = worst[np.argmax(rel[worst])]
        raise ConfigError("file.particles", str(path),
                          f"grains that do not overlap: particles {i[k]} and {j[k]} overlap by "
                          f"{delta[k]:.4g} mm ({rel[k]:.3g} x the smaller radius; "
                          f"{worst.size} pairs beyond file.allow_overlap = {allow})")


def scene_inputs(cfg: dict) -> dict:
    """Every input of a file scene, validated (ConfigError): particles, walls, params, dt
    (0: loading.dt_safety x the stability limit), gravity, thickness h, box (or None)."""
    from dem.engine import stable_time_step
    from dem.particles import Particles
    from dem.walls import PeriodicBox, Walls

    dim = cfg["dim"]
    fc = cfg["file"]
    p = read_particles(fc["particles"], dim, cfg["material"]["density"])
    per = np.asarray(fc["periodic"][:dim], dtype=bool)
    box = PeriodicBox(fc["box_lo"], fc["box_hi"], per) if per.any() else None
    if box is not None:
        skin = 0.1 * float(p["radius"].mean())   # the engine's default skin
        need = 2.0 * (2.0 * float(p["radius"].max()) + skin)
        for k in np.nonzero(per)[0]:
            if not box.hi[k] - box.lo[k] > need:
                raise ConfigError(f"file.box_hi[{k}]", fc["box_hi"][k], f"a periodic box "
                                  f"longer than 2 (2 r_max + skin) = {need:.4g} mm along axis "
                                  f"{k} (file.box_lo[{k}] = {fc['box_lo'][k]})")
    check_overlaps(p["x"], p["radius"], fc["allow_overlap"], fc["particles"], box)
    w = read_walls(fc["walls"], dim, fc["particles"])
    parts = Particles.spheres(p["x"], p["radius"], p["density"], v=p["v"], omega=p["omega"])
    params = contact_params(cfg)
    if fc["dt"]:
        crit = stable_time_step(parts, params, safety=1.0)
        if fc["dt"] > crit:
            raise ConfigError("file.dt", fc["dt"], f"a step in (0, {crit:.4g}] s (the "
                              "stability limit of these grains and [material]; 0 = "
                              "loading.dt_safety x the limit)")
    walls = Walls.planes(w["point"], w["normal"], w["kind"]) if len(w["point"]) \
        else Walls.empty(dim)
    if len(w["point"]):
        walls.velocity[:] = w["velocity"]
    return {"particles": parts, "walls": walls, "params": params, "dt": fc["dt"],
            "gravity": np.asarray(fc["gravity"], float)[:dim],
            "h": fc["thickness"] or float(2 * p["radius"].mean()), "box": box}


def load_scene(cfg: dict):
    """(Simulation, thickness) of a file scene; every input is validated first."""
    from dem.engine import Simulation

    inp = scene_inputs(cfg)
    g, h = inp["gravity"], inp["h"]
    sim = Simulation(inp["particles"], inp["walls"], inp["params"], dt=inp["dt"] or None,
                     dt_safety=cfg["loading"]["dt_safety"],
                     gravity=g if np.any(g != 0) else None,
                     thickness=h if cfg["dim"] == 2 else None, box=inp["box"])
    return sim, h


def scene_steps(cfg: dict, dt: float) -> int:
    """Steps of file.duration at dt, refused beyond loading.max_steps."""
    fc = cfg["file"]
    n_steps = max(1, int(math.ceil(fc["duration"] / dt)))
    if n_steps > cfg["loading"]["max_steps"]:
        raise ConfigError("file.duration", fc["duration"],
                          f"<= loading.max_steps x dt = "
                          f"{cfg['loading']['max_steps'] * dt:.3g} s (dt = {dt:.3g} s)")
    return n_steps


def box_attrs(sim) -> dict:
    """The dem.h5 root attributes of a periodic box (box_lo, box_hi, periodic), or none."""
    if sim.box is None:
        return {}
    return {"box_lo": sim.box.lo, "box_hi": sim.box.hi,
            "periodic": sim.box.periodic.astype(np.uint8)}


def momenta(sim) -> tuple[np.ndarray, np.ndarray]:
    """Total linear momentum and angular momentum about the origin (2-d: the e3 part)."""
    p = sim.particles
    lin = (p.mass[:, None] * p.v).sum(axis=0)
    if p.dim == 2:
        orb = p.mass * (p.x[:, 0] * p.v[:, 1] - p.x[:, 1] * p.v[:, 0])
        ang = np.array([float(np.sum(orb + p.inertia * p.omega[:, 0]))])
    else:
        ang = (p.mass[:, None] * np.cross(p.x, p.v) + p.inertia[:, None] * p.omega).sum(axis=0)
    return lin, ang


SCENE_HISTORY = ("momentum", "angular_momentum", "work_external")


def scene_writer(path, cfg: dict, p, wall_kinds, h: float, dt: float,
                 attrs: dict | None = None, resume=None):
    """The DemWriter of a file scene (particles p at their initial state)."""
    from dem.output import DemWriter

    nw = len(wall_kinds)
    return DemWriter(path, config=public(cfg), dim=p.dim, thickness=h,
                     particles={"radius": p.radius, "mass": p.mass, "inertia": p.inertia,
                                "group": p.group, "x0": p.x0},
                     walls={"id": [-(k + 1) for k in range(nw)],
                            "kind": ["platen" if k == 1 else "wall" for k in wall_kinds]},
                     attrs={"scene": "file", "dt": dt, **(attrs or {})}, resume=resume)


def append_record(hist: dict, t: float, e: dict, coordination: float, n_contacts: float,
                  lin, ang) -> None:
    """One history row of a file scene (no specimen: the biaxial columns are NaN)."""
    for key, val in (("t", t), ("kinetic_energy", e["kinetic"]),
                     ("elastic_energy", e["elastic"]),
                     ("dissipated_friction", e["dissipated_friction"]),
                     ("dissipated_damping", e["dissipated_damping"]),
                     ("coordination", coordination),
                     ("work_external", e.get("work_external", np.nan)),
                     ("n_contacts", n_contacts)):
        hist[key].append(float(val))
    for key in ("axial_strain", "axial_stress", "lateral_stress", "volumetric_strain",
                "inertia_number"):
        hist[key].append(np.nan)
    hist["momentum"].append(lin)
    hist["angular_momentum"].append(ang)


class SceneRun:
    """A file scene's run: frames and history to dem.h5, checkpoints to DIR/checkpoint.npz
    (every output.checkpoint_every steps and output.checkpoint_every_s wall seconds, at
    history boundaries), and `dem resume DIR` continues it to the same bits."""

    def __init__(self, cfg: dict, out_dir: str | Path, progress: bool | None = None):
        self.cfg, self.out = cfg, Path(out_dir)
        self.show = cfg["output"]["progress"] if progress is None else progress
        self.hash = ck.run_hash(cfg)

    def prepare(self) -> SceneRun:
        """Read and check every input (ConfigError) before anything is written."""
        self.sim, self.h = load_scene(self.cfg)
        self.n_steps = scene_steps(self.cfg, self.sim.dt)
        return self

    def start(self) -> SceneRun:
        from dem.output import HISTORY_FIELDS

        if not hasattr(self, "sim"):
            self.prepare()
        self.hist = {k: [] for k in HISTORY_FIELDS + SCENE_HISTORY}
        self.clock = ck.CheckpointClock(self.cfg["output"])
        self.open_writer()
        self.record()
        self.frame()
        self.checkpoint()
        return self

    def open_writer(self, resume=None) -> None:
        self.writer = scene_writer(self.out / "dem.h5", self.cfg, self.sim.particles,
                                   self.sim.walls.kind, self.h, self.sim.dt,
                                   attrs={"config_hash": self.hash, **box_attrs(self.sim)},
                                   resume=resume)

    @classmethod
    def from_checkpoint(cls, meta: dict, groups: dict, out_dir, progress=None,
                        sim=None) -> SceneRun:
        """The run of a checkpoint, ready for `run()`; sim: the engine already restored
        (LAMMPS), else the Numba engine of groups["sim"]."""
        from dem.engine import Simulation

        run = cls(meta["config"], out_dir, progress)
        run.sim = sim or Simulation.from_state_dict(groups["sim"], contact_params(run.cfg))
        run.h, run.n_steps = meta["thickness"], meta["n_steps"]
        run.hist = {}
        for k, v in groups["hist"].items():   # rows of (momenta) vectors or scalars
            arr = np.asarray(v, dtype=float)
            run.hist[k] = list(arr) if arr.ndim == 2 else [float(a) for a in np.atleast_1d(arr)]
        run.clock = ck.CheckpointClock(run.cfg["output"], run.sim.step_count)
        run.open_writer(resume=(Path(out_dir) / ck.SNAPSHOT, meta["n_frames"]))
        return run

    def checkpoint(self) -> None:
        arrays = {f"sim/{k}": np.asarray(v) for k, v in self.sim.state_dict().items()}
        arrays.update({f"hist/{k}": np.asarray(v, dtype=float) for k, v in self.hist.items()})
        meta = {"scene": "file", "config": self.cfg, "config_hash": self.hash,
                "thickness": self.h, "n_steps": self.n_steps}
        ck.write_checkpoint(self.out, meta, arrays, self.writer)

    def maybe_checkpoint(self) -> None:
        ck.checkpoint_when_due(self.clock, self.sim.step_count, self.checkpoint, self.out)

    def record(self) -> None:
        sim = self.sim
        con = sim.contacts()
        append_record(self.hist, sim.t, sim.energies(), sim.coordination(),
                      float(np.sum(np.asarray(con["kind"]) == 0)), *momenta(sim))

    def frame(self) -> None:
        sim, p = self.sim, self.sim.particles
        con = sim.contacts()
        self.writer.write_frame(t=sim.t, step=sim.step_count, axial_strain=0.0, stage="run",
                                x=p.x, x0=p.x0, phi=p.phi, v=p.v, omega=p.omega,
                                contacts={k: np.asarray(con[k]) for k in con},
                                wall_point=sim.walls.point, wall_normal=sim.walls.normal,
                                wall_force=sim.walls.force)

    def run(self) -> Path:
        from common.progress import Progress
        from dem.engine import DivergenceError

        sim, n_steps = self.sim, self.n_steps
        every = self.cfg["output"]["history_every"]
        frame_every = max(1, n_steps // self.cfg["file"]["n_frames"])
        prog = Progress("scene", n_steps, enabled=self.show)
        try:
            while sim.step_count < n_steps:
                n = min(every, n_steps - sim.step_count,
                        frame_every - sim.step_count % frame_every)
                sim.step(n)
                sim.check_state()
                recorded = sim.step_count % every == 0 or sim.step_count == n_steps
                if recorded:
                    self.record()
                if sim.step_count % frame_every == 0 or sim.step_count == n_steps:
                    self.frame()
                if recorded and sim.step_count < n_steps:
                    self.maybe_checkpoint()
                prog.update(sim.step_count)
        except DivergenceError as err:
            self.writer.close(self.hist, status=f"diverged: {err}")
            ck.remove_checkpoint(self.out)
            raise
        except BaseException:   # interrupted: continued from the last checkpoint
            self.writer.abandon()
            raise
        path = self.writer.close(self.hist, status="complete")
        ck.remove_checkpoint(self.out)     # a finished run is not resumed
        return path


def run_scene(cfg: dict, out_dir: str | Path, progress: bool | None = None,
              run: SceneRun | None = None) -> Path:
    """The scene in out_dir (locked for the run; an old checkpoint there is deleted);
    `run`: an already prepared SceneRun of cfg."""
    run = run or SceneRun(cfg, out_dir, progress).prepare()
    with ck.run_folder(out_dir, fresh=True):
        return run.start().run()
