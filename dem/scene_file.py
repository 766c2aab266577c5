"""A generic scene read from files: any experiment (a two-grain collision, a silo, a box).

Particles, CSV with a header (one row per grain) or HDF5 datasets of the same names:
    x, y, [z], radius, [vx, vy, [vz]], [omega] (2-d) or [omega_x, omega_y, omega_z] (3-d),
    [density]   (t/mm³, per grain; default material.density)
    HDF5 may instead hold 2-d arrays `x` (N x D), `v`, `omega`.
Walls (optional), CSV: px, py, [pz], nx, ny, [nz], [vx, vy, [vz]], [kind] (0 fixed, 1 platen),
    the normal pointing into the domain; or an HDF5 group `walls` with point, normal,
    velocity, kind in the particles file.
The contact law is the scene's [material] (one law per scene). The run lasts
file.duration seconds at file.dt (0: the engine's stable step) with file.gravity, writes
file.n_frames frames to dem.h5 and a history of energies and total momenta.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import h5py
import numpy as np

from common.config import ConfigError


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
        with h5py.File(path, "r") as f:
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
    if np.any(rho <= 0):
        raise ConfigError(f"{field}:density", float(rho.min()), "densities in (0, inf)")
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
            with h5py.File(pp, "r") as f:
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


def load_scene(cfg: dict):
    """(Simulation, thickness) of a file scene; every input is validated first."""
    from dem.biaxial import contact_params
    from dem.engine import Simulation
    from dem.particles import Particles
    from dem.walls import Walls

    dim = cfg["dim"]
    fc = cfg["file"]
    p = read_particles(fc["particles"], dim, cfg["material"]["density"])
    w = read_walls(fc["walls"], dim, fc["particles"])
    g = np.asarray(fc["gravity"], float)[:dim]
    parts = Particles.spheres(p["x"], p["radius"], p["density"], v=p["v"], omega=p["omega"])
    walls = Walls.planes(w["point"], w["normal"], w["kind"]) if len(w["point"]) \
        else Walls.empty(dim)
    if len(w["point"]):
        walls.velocity[:] = w["velocity"]
    h = fc["thickness"] or float(2 * p["radius"].mean())
    sim = Simulation(parts, walls, contact_params(cfg), dt=fc["dt"] or None,
                     dt_safety=cfg["loading"]["dt_safety"],
                     gravity=g if np.any(g != 0) else None,
                     thickness=h if dim == 2 else None)
    return sim, h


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
    from dem.config import public
    from dem.output import DemWriter

    nw = len(wall_kinds)
    return DemWriter(path, config=public(cfg), dim=p.dim, thickness=h,
                     particles={"radius": p.radius, "mass": p.mass, "inertia": p.inertia,
                                "group": p.group, "x0": p.x0},
                     walls={"id": [-(k + 1) for k in range(nw)],
                            "kind": ["platen" if k == 1 else "wall" for k in wall_kinds]},
                     attrs={"scene": "file", "dt": dt, **(attrs or {})}, resume=resume)


class SceneRun:
    """A file scene's run: frames and history to dem.h5, checkpoints to DIR/checkpoint.npz
    (every output.checkpoint_every steps and output.checkpoint_every_s wall seconds, at
    history boundaries), and `dem resume DIR` continues it to the same bits."""

    def __init__(self, cfg: dict, out_dir: str | Path, progress: bool | None = None):
        self.cfg, self.out = cfg, Path(out_dir)
        self.show = cfg["output"]["progress"] if progress is None else progress

    def start(self) -> SceneRun:
        from dem.output import HISTORY_FIELDS

        self.sim, self.h = load_scene(self.cfg)
        fc = self.cfg["file"]
        self.n_steps = max(1, int(math.ceil(fc["duration"] / self.sim.dt)))
        if self.n_steps > self.cfg["loading"]["max_steps"]:
            raise ConfigError("file.duration", fc["duration"],
                              f"<= loading.max_steps x dt = "
                              f"{self.cfg['loading']['max_steps'] * self.sim.dt:.3g} s "
                              f"(dt = {self.sim.dt:.3g} s)")
        self.hist = {k: [] for k in HISTORY_FIELDS + SCENE_HISTORY}
        self.open_writer()
        self.record()
        self.frame()
        return self

    def open_writer(self, resume=None) -> None:
        self.writer = scene_writer(self.out / "dem.h5", self.cfg, self.sim.particles,
                                   self.sim.walls.kind, self.h, self.sim.dt, resume=resume)

    @classmethod
    def from_checkpoint(cls, meta: dict, groups: dict, out_dir, progress=None) -> SceneRun:
        from dem.biaxial import contact_params
        from dem.engine import Simulation

        run = cls(meta["config"], out_dir, progress)
        run.sim = Simulation.from_state_dict(groups["sim"], contact_params(run.cfg))
        run.h, run.n_steps = meta["thickness"], meta["n_steps"]
        run.hist = {}
        for k, v in groups["hist"].items():   # rows of (momenta) vectors or scalars
            arr = np.asarray(v, dtype=float)
            run.hist[k] = list(arr) if arr.ndim == 2 else [float(a) for a in np.atleast_1d(arr)]
        run.open_writer(resume=(meta["n_frames"], 0))
        return run

    def checkpoint(self) -> None:
        from dem.checkpoint import write_checkpoint

        arrays = {f"sim/{k}": np.asarray(v) for k, v in self.sim.state_dict().items()}
        arrays.update({f"hist/{k}": np.asarray(v, dtype=float) for k, v in self.hist.items()})
        meta = {"scene": "file", "config": self.cfg, "n_frames": self.writer.n_frames,
                "thickness": self.h, "n_steps": self.n_steps}
        write_checkpoint(self.out / "checkpoint.npz", meta, arrays)

    def checkpoint_due(self, clock) -> bool:
        return clock.due(self.sim.step_count)

    def record(self) -> None:
        sim, hist = self.sim, self.hist
        e = sim.energies()
        lin, ang = momenta(sim)
        for key, val in (("t", sim.t), ("kinetic_energy", e["kinetic"]),
                         ("elastic_energy", e["elastic"]),
                         ("dissipated_friction", e["dissipated_friction"]),
                         ("dissipated_damping", e["dissipated_damping"]),
                         ("coordination", sim.coordination()),
                         ("work_external", e.get("work_external", np.nan))):
            hist[key].append(float(val))
        con = sim.contacts()
        hist["n_contacts"].append(float(np.sum(np.asarray(con["kind"]) == 0)))
        for key in ("axial_strain", "axial_stress", "lateral_stress", "volumetric_strain",
                    "inertia_number"):
            hist[key].append(np.nan)
        hist["momentum"].append(lin)
        hist["angular_momentum"].append(ang)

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
        from dem.checkpoint import CheckpointClock
        from dem.engine import DivergenceError

        sim, n_steps = self.sim, self.n_steps
        every = self.cfg["output"]["history_every"]
        frame_every = max(1, n_steps // self.cfg["file"]["n_frames"])
        prog = Progress("scene", n_steps, enabled=self.show)
        clock = CheckpointClock(self.cfg["output"])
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
                if recorded and sim.step_count < n_steps and self.checkpoint_due(clock):
                    self.checkpoint()
                prog.update(sim.step_count)
        except DivergenceError as err:
            self.writer.close(self.hist, status=f"diverged: {err}")
            raise
        except BaseException:   # interrupted: keep dem.h5.partial for `dem resume`
            self.writer.abandon()
            raise
        return self.writer.close(self.hist, status="complete")


def run_scene(cfg: dict, out_dir: str | Path, progress: bool | None = None) -> Path:
    return SceneRun(cfg, out_dir, progress).start().run()
