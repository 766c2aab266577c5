"""File scenes and the biaxial test on the LAMMPS engine (`python -m dem run SCENE --engine
lammps`, also under `mpirun -n N`): the Numba runners' stages, history, frames and exit
codes, with every measure summed over ranks (docs/dem-lammps.md).

The runners subclass dem.scene_file.SceneRun and dem.biaxial.BiaxialTest and replace only
what touches particle data: set-up, measures, frames, checks. The membrane of eq. (8) and
the confining pressure are `DistributedMembrane`: the dem.membrane kernels on the tracked
membrane grains only (their positions gathered from all ranks every
`lammps.membrane_every` steps, O(surface) data), their forces applied on each rank through
fix external; a topology check gathers the grains near the sides (3 r_max band).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from common.config import ConfigError
from dem import checkpoint as ck
from dem import membrane as mb
from dem.biaxial import BiaxialTest, PlatenServo, Specimen
from dem.config import contact_params
from dem.lammps_engine import LAMMPS_VERSION, LammpsSim, concat_rows
from dem.lammps_output import FramePieces
from dem.scene_file import SceneRun, append_record


def _comm():
    from mpi4py import MPI

    return MPI.COMM_WORLD


class RankWriter:
    """The DemWriter interface the runners use, on every rank: rank 0 owns the main file,
    every rank its frame piece (dem/lammps_output.py)."""

    def __init__(self, comm, writer, pieces: FramePieces):
        self.comm, self.main, self.pieces = comm, writer, pieces

    @property
    def n_frames(self) -> int:
        return self.comm.bcast(self.main.n_frames if self.main is not None else None)

    def close(self, history: dict, status: str = "complete", extra_attrs: dict | None = None):
        self.pieces.close()
        path = self.main.close(history, status, extra_attrs) if self.main is not None else None
        return self.comm.bcast(str(path) if path is not None else None)

    def abandon(self) -> None:
        self.pieces.close()
        if self.main is not None:
            self.main.abandon()


def engine_attrs(comm) -> dict:
    return {"engine": f"lammps {LAMMPS_VERSION}", "lammps_ranks": int(comm.size)}


def love_weber_sum(rows: dict) -> np.ndarray:
    """sum over rows of f (x) (x_c - x_p), both partners of pair rows (the Love-Weber
    numerator of biaxial.love_weber_stress) of this rank's rows."""
    f, bi = rows["force"], rows["bi"]
    s = np.einsum("ca,cb->ab", f, bi)
    inner = rows["pair"][:, 1] >= 0
    s -= np.einsum("ca,cb->ab", f[inner], rows["bj"][inner])
    return s


def momenta_local(loc: dict, dim: int) -> tuple[np.ndarray, np.ndarray]:
    m, x, v, om = loc["mass"], loc["x"], loc["v"], loc["omega"]
    inertia = 0.4 * m * loc["radius"] ** 2
    lin = (m[:, None] * v).sum(axis=0)
    if dim == 2:
        ang = np.array([float(np.sum(m * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0])
                                     + inertia * om[:, 0]))])
    else:
        ang = (m[:, None] * np.cross(x, v) + inertia[:, None] * om).sum(axis=0)
    return lin, ang


# --------------------------------------------------------------------------- file scenes
class LammpsSceneRun(SceneRun):
    """A file scene on LAMMPS (SceneRun's loop; measures summed over ranks)."""

    def __init__(self, cfg: dict, out_dir, progress: bool | None = None):
        super().__init__(cfg, out_dir, progress)
        self.comm = _comm()
        self.show = self.show and self.comm.rank == 0

    def prepare(self) -> LammpsSceneRun:
        """The scene's inputs read and checked (dem.scene_file.scene_inputs), the engine."""
        from dem.engine import stable_time_step
        from dem.scene_file import scene_inputs, scene_steps

        cfg = self.cfg
        inp = scene_inputs(cfg)
        parts, params = inp["particles"], inp["params"]
        dt = inp["dt"] or stable_time_step(parts, params, safety=cfg["loading"]["dt_safety"])
        self.h, self.n_steps, self.parts0 = inp["h"], scene_steps(cfg, dt), parts
        self.sim = LammpsSim(parts.x, parts.radius, parts.mass, inp["walls"], params, dt=dt,
                             v=parts.v, omega=parts.omega, gravity=inp["gravity"],
                             single_mu=cfg["lammps"]["single_mu"], comm=self.comm)
        return self

    def start(self) -> LammpsSceneRun:
        if not hasattr(self, "sim"):
            self.prepare()
        self.sim.step(0)
        return super().start()

    def open_writer(self, resume=None) -> None:
        """The writers; resume: (snapshot, n_frames) of a checkpoint."""
        from dem.output import DemWriter
        from dem.scene_file import scene_writer

        comm, sim = self.comm, self.sim
        main = None
        if comm.rank == 0 and resume is not None:
            main = DemWriter(self.out / "dem.h5", config=None, dim=sim.dim, thickness=self.h,
                             particles=None, walls=None, resume=resume)
        elif comm.rank == 0:
            p = self.parts0
            main = scene_writer(self.out / "dem.h5", self.cfg, p, sim.walls.kind, self.h,
                                sim.dt, attrs={"config_hash": self.hash, **engine_attrs(comm),
                                               **extent_attrs(p.x, p.dim)})
        pieces = FramePieces(self.out, comm, sim.n, sim.dim, main,
                             resume_frames=None if resume is None else resume[1])
        self.writer = RankWriter(comm, main, pieces)

    def maybe_checkpoint(self) -> None:
        collective_checkpoint(self.comm, self.clock, self.sim.step_count, self.checkpoint,
                              self.out)

    def checkpoint(self) -> None:
        meta = {"scene": "file", "config": self.cfg, "config_hash": self.hash,
                "thickness": self.h, "n_steps": self.n_steps}
        arrays = {f"hist/{k}": np.asarray(v, dtype=float) for k, v in self.hist.items()}
        save_checkpoint(self, meta, arrays)

    def record(self) -> None:
        sim, hist = self.sim, self.hist
        rows = sim.rows()
        e = sim.energies(rows)
        loc = sim.local()
        lin, ang = momenta_local(loc, sim.dim)
        lin, ang = self.comm.allreduce(lin), self.comm.allreduce(ang)
        e = dict(e, work_external=np.nan)
        append_record(hist, sim.t, e, sim.coordination(rows), float(sim.n_pair_contacts(rows)),
                      lin, ang)

    def frame(self) -> None:
        sim = self.sim
        loc = sim.local()
        loc["group"] = np.zeros(len(loc["id"]), np.uint8)
        rows = sim.rows()
        self.writer.pieces.write_frame(t=sim.t, step=sim.step_count, axial_strain=0.0,
                                       stage="run", loc=loc, rows=rows,
                                       wall_point=sim.walls.point,
                                       wall_normal=sim.walls.normal,
                                       wall_force=sim.walls.force, with_group=False)

    def run(self) -> Path:
        return Path(super().run())


def collective_checkpoint(comm, clock, step: int, save, out: Path,
                          force: bool = False) -> None:
    """dem.checkpoint.checkpoint_when_due on all ranks at once: rank 0's clock decides, a
    stop request (SIGTERM, SIGINT) on any rank stops every rank after the checkpoint."""
    from mpi4py import MPI

    stop = comm.allreduce(ck.stop_requested() or 0, op=MPI.MAX)
    if comm.bcast(clock.due(step, force or stop != 0) if comm.rank == 0 else None):
        save()
    if stop:
        raise ck.Paused(stop, step, out)


def save_checkpoint(run, meta: dict, arrays: dict) -> Path:
    """A LAMMPS run's checkpoint (collective), in this order: LAMMPS restart files in
    DIR/lammps-STEP/ and each rank's frame-piece snapshot, then rank 0's dem.h5 snapshot
    and DIR/checkpoint.npz naming the restart folder (written last and atomically: a kill
    at any point leaves the previous checkpoint whole; extra frames in the snapshots are
    dropped by the resume); older restart folders are removed."""
    import shutil

    comm, step = run.comm, run.sim.step_count
    restart = run.out / f"lammps-{step:012d}"
    arrays = dict(arrays)
    arrays.update({f"sim/{k}": v for k, v in run.sim.save(restart).items()})
    run.writer.pieces.snapshot()
    meta = dict(meta, engine="lammps", restart=restart.name, ranks=comm.size,
                config_hash=run.hash)
    if comm.rank == 0:
        ck.write_checkpoint(run.out, meta, arrays, run.writer.main)
        for old in run.out.glob(ck.LAMMPS_RESTARTS):
            if old.name != restart.name:
                shutil.rmtree(old, ignore_errors=True)
    comm.Barrier()
    return run.out / ck.CHECKPOINT


def resume_lammps(meta: dict, groups: dict, out_dir, progress=None):
    """The LAMMPS run of DIR/checkpoint.npz, ready for `.run()` (dem.cli.resume_run
    dispatches here); refused (ConfigError) on another number of ranks than wrote it."""
    out_dir = Path(out_dir)
    comm = _comm()
    if int(meta["ranks"]) != comm.size:
        raise ConfigError("checkpoint", str(out_dir / ck.CHECKPOINT),
                          f"a resume on the {meta['ranks']} MPI ranks that wrote it (this "
                          f"run has {comm.size}: `mpirun -n {meta['ranks']} python -m dem "
                          "resume DIR`)")
    cfg = meta["config"]
    sim = LammpsSim.restore(out_dir / meta["restart"], groups["sim"], contact_params(cfg),
                            comm=comm)
    if meta["scene"] == "file":
        return LammpsSceneRun.from_checkpoint(meta, groups, out_dir, progress, sim=sim)
    return LammpsBiaxialTest.from_checkpoint(meta, groups, out_dir, sim, progress)


def extent_attrs(x: np.ndarray, dim: int) -> dict:
    """The dem.h5 box contract of a non-periodic run: the initial particle extent."""
    return {"box_lo": x.min(axis=0).astype(float), "box_hi": x.max(axis=0).astype(float),
            "periodic": np.zeros(dim, np.uint8)}


# --------------------------------------------------------------------------- membrane
class DistributedMembrane(mb.Membrane):
    """dem.membrane.Membrane on the tracked grains only: `ids` are the global ids of the
    membrane grains, sides and links index them (compact numbering). As a LammpsSim hook
    it gathers their positions, computes eq. (8) and the pressure loads, and adds each
    rank's share into the fix external forces."""

    @classmethod
    def compact(cls, mem: mb.Membrane, every: int = 1) -> DistributedMembrane:
        m = cls.__new__(cls)
        m.__dict__.update(mem.__dict__)
        m.every = int(every)
        m.ids = np.asarray(mem.members(), np.int64)
        m._renumber(None)
        m.xc = None
        m.fc = None
        return m

    def _renumber(self, old_to_global: np.ndarray | None, new_ids: np.ndarray | None = None):
        """Rewrite sides and links from a numbering `old_to_global` (None: the global ids
        themselves) into `new_ids` (default: the compact numbering of self.ids)."""
        target = self.ids if new_ids is None else new_ids
        pos = {int(g): k for k, g in enumerate(target)}

        def remap(a):
            g = np.ravel(a) if old_to_global is None else old_to_global[np.ravel(a)]
            return np.array([pos[int(i)] for i in g], np.int64).reshape(np.shape(a))

        self.sides = [remap(s) for s in self.sides]
        self.links = remap(self.links)

    def bind(self, sim: LammpsSim) -> None:
        sim.set_track(self.ids)
        self.radius_c = None

    def _ns(self, sim, x, radius):
        return SimpleNamespace(step_count=sim.step_count, walls=sim.walls,
                               particles=SimpleNamespace(x=x, radius=radius),
                               force=np.zeros_like(x))

    def __call__(self, sim) -> None:
        if self.xc is None or sim.step_count % self.every == 0 or self.fc is None:
            self.xc = sim.gather_tracked(len(self.ids))
            if self.radius_c is None:
                self.radius_c = self._radius_of(sim, self.ids)
            ns = self._ns(sim, self.xc, self.radius_c)
            mb.Membrane.__call__(self, ns)
            self.fc = ns.force
        tr = sim.track()
        sel = np.flatnonzero(tr > 0)
        sim.cb_force[sel] += self.fc[tr[sel] - 1]

    def _radius_of(self, sim, ids) -> np.ndarray:
        """Radii of the grains `ids` (global), on every rank."""
        mine = sim.local_ids()
        r = sim.lmp.numpy.extract_atom("radius")[:len(mine)]
        hit = np.isin(mine, ids)
        parts = sim.comm.allgather((mine[hit], r[hit].copy()))
        out = np.zeros(len(ids))
        order = np.argsort(ids)
        for g, rr in parts:
            out[order[np.searchsorted(ids[order], g)]] = rr
        return out

    def check_topology(self, ns) -> None:
        """The Numba membrane's check on the grains near the sides: the opening test on the
        tracked grains; when it or the outer-layer test is due, the band of grains within
        3 r_max of the chains is gathered and the base check runs on it."""
        x = ns.particles.x
        opening, _ = mb.max_link_opening(x, self.rest, self.links)
        due = opening > self.gap or (self.dim == 2 and (ns.step_count + 1)
                                     % (4 * self.check_every) == 0)
        if not due:
            return
        sim = self._sim
        near_ids, xn, rn = self._gather_near(sim, x)
        self._renumber(self.ids, near_ids)
        n_events = len(self.events)
        near = SimpleNamespace(step_count=ns.step_count, walls=ns.walls,
                               particles=SimpleNamespace(x=xn, radius=rn))
        try:
            mb.Membrane.check_topology(self, near)
        finally:
            members = np.unique(np.concatenate(self.sides))
            new_ids = near_ids[members]
            self._renumber(near_ids, new_ids)
            changed = len(self.events) != n_events
            self.ids = new_ids
            if changed:
                sim.set_track(self.ids)
                self.xc = xn[members]
                self.radius_c = rn[members]
                ns.particles.x = self.xc
                ns.particles.radius = self.radius_c
                ns.force = np.zeros_like(self.xc)
                self.link_force = np.zeros((len(self.links), self.dim))
                self.loads = [np.zeros((len(s), self.dim)) for s in self.sides]

    def _gather_near(self, sim, xc):
        """(ids, x, radius) of the grains within 3 r_max of the membrane sides, sorted."""
        loc = sim.local()
        band = 3.0 * float(sim.comm.allreduce(loc["radius"].max(initial=0.0),
                                              op=_max_op()))
        left, right = self.sides
        xl, xr = float(xc[left, 0].max()), float(xc[right, 0].min())
        sel = (loc["x"][:, 0] < xl + band) | (loc["x"][:, 0] > xr - band)
        parts = sim.comm.allgather((loc["id"][sel], loc["x"][sel], loc["radius"][sel]))
        ids = np.concatenate([p[0] for p in parts])
        order = np.argsort(ids)
        return (ids[order], np.vstack([p[1] for p in parts])[order],
                np.concatenate([p[2] for p in parts])[order])

    def global_rows(self) -> dict:
        """Membrane link and pressure rows with global particle ids (rank 0 writes them)."""
        rows = self.contact_rows(self.xc)
        pair = rows["pair"].copy()
        pair[:, 0] = self.ids[pair[:, 0]]
        inner = pair[:, 1] >= 0
        pair[inner, 1] = self.ids[pair[inner, 1]]
        rows["pair"] = pair
        x = self.xc
        c = rows["pair"].shape[0]
        bi = np.zeros((c, self.dim))
        bj = np.zeros((c, self.dim))
        links = rows["kind"] == 2
        li = self.links[np.linalg.norm(self.link_force, axis=1) > 0.0]
        bi[links] = rows["point"][links] - x[li[:, 0]]
        bj[links] = rows["point"][links] - x[li[:, 1]]
        rows.update({"bi": bi, "bj": bj})
        return rows


def _max_op():
    from mpi4py import MPI

    return MPI.MAX


class LammpsSpecimen(Specimen):
    """Specimen measures from the tracked membrane grains (no global particle array)."""

    def volume(self, sim) -> float:
        x = self.membrane.xc
        left, right = self.membrane.sides
        if self.dim == 2:
            poly = mb.specimen_polygon_2d(x, left, right, sim.walls.point[0, 1],
                                          sim.walls.point[1, 1])
            return mb.polygon_area(poly) * self.h
        return self.membrane.enclosed_volume_3d(x, sim.walls)

    def polygon(self, sim) -> np.ndarray:
        left, right = self.membrane.sides
        return mb.specimen_polygon_2d(self.membrane.xc, left, right, sim.walls.point[0, 1],
                                      sim.walls.point[1, 1])


# --------------------------------------------------------------------------- biaxial
class LammpsBiaxialTest(BiaxialTest):
    """The biaxial test on LAMMPS: BiaxialTest's stages, the measures summed over ranks."""

    def setup(self, pack_state: dict | None = None) -> None:
        """The packing on rank 0 (Numba, deterministic; no packing checkpoints: a run
        stopped while packing packs again), broadcast; the specimen on LAMMPS."""
        from common.progress import Progress
        from dem.biaxial import build_packing, estimate_steps, specimen_of_packing

        cfg, comm = self.cfg, _comm()
        self.comm = comm
        self.show = self.show and comm.rank == 0
        self.est = estimate_steps(cfg)
        pack = None
        if comm.rank == 0:   # the packing (Numba, deterministic) once, then broadcast
            rng = np.random.default_rng(cfg["seed"])
            pack = build_packing(cfg, rng, Progress("pack", cfg["packing"]["max_cycles"],
                                                    enabled=self.show))
        pack = comm.bcast(pack)
        self.pack_info = pack.info
        self.timings = {}
        dim = cfg["dim"]
        try:
            parts, walls, self.walls_meta, memb, geo = specimen_of_packing(cfg, pack)
        except ValueError as err:   # as in BiaxialTest.setup
            ck.remove_checkpoint(self.out)
            raise ConfigError("packing", pack.info.get("kind"), f"a packing two membranes "
                              f"can wrap ({err}; cycles {pack.info.get('cycles', '-')} of "
                              "packing.max_cycles: widen the specimen or pack longer)"
                              ) from err
        self.density, h, H, dt = geo["density"], geo["h"], pack.box[1], geo["dt"]
        self.parts0, self.d_mean = parts, geo["d"]
        dmem = DistributedMembrane.compact(memb, cfg["lammps"]["membrane_every"])
        self.spec = LammpsSpecimen(dim, cfg["loading"]["pressure"], h, dmem)
        self.servo = PlatenServo(self.spec, cfg["loading"]["consolidation_rate"] * H)
        self.sim = LammpsSim(parts.x, parts.radius, parts.mass, walls, contact_params(cfg),
                             dt=dt, single_mu=cfg["lammps"]["single_mu"], comm=comm)
        dmem._sim = self.sim
        dmem.bind(self.sim)
        self.sim.hooks = [dmem, self.servo]
        self.sim.step(0)

    def open_writer(self, resume=None) -> None:
        from dem.config import public
        from dem.output import DemWriter

        p, comm, sim = getattr(self, "parts0", None), self.comm, self.sim
        main = None
        if comm.rank == 0 and resume is not None:
            main = DemWriter(self.out / "dem.h5", config=None, dim=sim.dim,
                             thickness=self.spec.h, particles=None, walls=None, resume=resume)
        elif comm.rank == 0:
            attrs = {"density_scaled": self.density,
                     "density_material": self.cfg["material"]["density"],
                     "mass_scaling": bool(self.cfg["loading"]["mass_scaling"]),
                     "numerical_damping": "none (contact dashpot D_n only)",
                     "dt": self.sim.dt, "pressure": self.spec.p, "scene": "biaxial",
                     "config_hash": self.hash, **engine_attrs(comm), **extent_attrs(p.x, p.dim)}
            main = DemWriter(self.out / "dem.h5", config=public(self.cfg), dim=p.dim,
                             thickness=self.spec.h,
                             particles={"radius": p.radius, "mass": p.mass,
                                        "inertia": p.inertia, "group": p.group, "x0": p.x0},
                             walls=self.walls_meta, attrs=attrs, resume=resume)
        pieces = FramePieces(self.out, comm, sim.n, sim.dim, main,
                             resume_frames=None if resume is None else resume[1])
        self.writer = RankWriter(comm, main, pieces)

    def _rows(self) -> dict:
        return self.sim.rows()

    def record(self) -> None:
        from dem.biaxial import append_history_row

        sim, spec, comm = self.sim, self.spec, self.comm
        rows = self._rows()
        s = comm.allreduce(love_weber_sum(rows)) + love_weber_sum(spec.membrane.global_rows())
        sig = -0.5 * (s + s.T) / spec.volume(sim)
        append_history_row(self.history, sim, spec, lateral_stress=sig[0, 0],
                           energies=sim.energies(rows), n_contacts=sim.n_pair_contacts(rows),
                           coordination=sim.coordination(rows), d=self.d_mean,
                           density=self.density, stage=self.stage)

    def frame(self) -> None:
        sim, spec = self.sim, self.spec
        rows = self._rows()
        if self.comm.rank == 0:
            rows = concat_rows([rows, spec.membrane.global_rows()], sim.dim)
        H = spec.height(sim)
        H0 = spec.ref.get("H0", H)
        nw = sim.walls.n
        wp = np.full((len(self.walls_meta["id"]), sim.dim), np.nan)
        wn, wf = wp.copy(), wp.copy()
        wp[:nw], wn[:nw], wf[:nw] = sim.walls.point, sim.walls.normal, sim.walls.force
        for side in (0, 1):
            wf[nw + side] = -spec.membrane.loads[side].sum(axis=0)
        loc = sim.local()
        loc["group"] = (sim.track() > 0).astype(np.uint8)
        self.writer.pieces.write_frame(t=sim.t, step=sim.step_count,
                                       axial_strain=(H0 - H) / H0, stage=self.stage, loc=loc,
                                       rows=rows, wall_point=wp, wall_normal=wn,
                                       wall_force=wf, with_group=True)
        self.frame_steps.append(sim.step_count)

    def check(self) -> None:
        sim, comm = self.sim, self.comm
        sim.check_state()
        loc = sim.local()
        rmax = comm.allreduce(float(loc["radius"].max(initial=0.0)), op=_max_op())
        margin = 2.0 * rmax
        if self.cfg["dim"] == 2:
            out = mb.points_outside_polygon(loc["x"], self.spec.polygon(sim), margin)
        else:
            left, right = self.spec.membrane.sides
            xc = self.spec.membrane.xc
            out = np.flatnonzero((loc["x"][:, 0] < xc[left, 0].min() - margin)
                                 | (loc["x"][:, 0] > xc[right, 0].max() + margin))
        first = int(loc["id"][out[0]]) if len(out) else -1
        first = max(comm.allgather(first))
        if first >= 0:
            raise mb.MembraneError(sim.step_count, first,
                                   "grain left the specimen through the membrane")

    def unbalanced(self) -> float:
        """Mean |resultant| / mean |contact force| over all grains (packing's ratio): the
        resultant of the last step from LAMMPS' per-atom force (contacts, walls, hooks)."""
        sim, comm = self.sim, self.comm
        rows = sim.rows()
        n = sim.nlocal()
        f = sim.lmp.numpy.extract_atom("f")[:n, :sim.dim]
        fc = np.linalg.norm(rows["force"], axis=1)
        tot = comm.allreduce(np.array([np.linalg.norm(f, axis=1).sum(), fc.sum(),
                                       float(len(fc))]))
        if tot[2] == 0 or tot[1] == 0:
            return 0.0
        return float((tot[0] / sim.n) / (tot[1] / tot[2]))

    def maybe_checkpoint(self, force: bool = False) -> None:
        collective_checkpoint(self.comm, self.clock, self.sim.step_count, self.checkpoint,
                              self.out, force)

    def checkpoint(self) -> Path:
        spec, mem = self.spec, self.spec.membrane
        mem_meta, mem_arrays = mem.checkpoint()
        arrays = {f"mem/{k}": np.asarray(v) for k, v in mem_arrays.items()}
        arrays.update({"mem/ids": mem.ids, "mem/xc": mem.xc, "mem/fc": mem.fc,
                       "mem/radius_c": mem.radius_c})
        arrays.update({f"hist/{k}": np.asarray(v) for k, v in self.history.items()})
        meta = {"scene": "biaxial", "config": self.cfg, "stage": self.stage, "ref": spec.ref,
                "frame_steps": self.frame_steps,
                "density": self.density, "d_mean": self.d_mean, "est": self.est,
                "walls_meta": self.walls_meta, "servo_active": self.servo.active,
                "servo": [self.servo.v_max, self.servo.gain], "timings": self.timings,
                "consolidation": getattr(self, "consolidation", None), "membrane": mem_meta,
                "every": mem.every,
                "pack_info": {k: v for k, v in self.pack_info.items()
                              if not isinstance(v, np.ndarray)},
                "spec": {"dim": spec.dim, "p": spec.p, "h": spec.h}}
        return save_checkpoint(self, meta, arrays)

    @classmethod
    def from_checkpoint(cls, meta, g, out_dir, sim, progress=None) -> LammpsBiaxialTest:
        test = cls(meta["config"], out_dir, progress)
        test.comm, test.sim = sim.comm, sim
        test.show = test.show and sim.comm.rank == 0
        m = g["mem"]
        base = mb.Membrane.restore(meta["membrane"], m)
        memb = DistributedMembrane.__new__(DistributedMembrane)
        memb.__dict__.update(base.__dict__)
        memb.ids = np.asarray(m["ids"], np.int64)
        memb.every = int(meta["every"])
        memb.xc, memb.fc = np.asarray(m["xc"], float), np.asarray(m["fc"], float)
        memb.radius_c = np.asarray(m["radius_c"], float)
        memb._sim = sim
        s = meta["spec"]
        test.spec = LammpsSpecimen(s["dim"], s["p"], s["h"], memb, ref=meta["ref"])
        test.servo = PlatenServo(test.spec, *meta["servo"])
        test.servo.active = meta["servo_active"]
        sim.hooks = [memb, test.servo]
        test.stage, test.frame_steps = meta["stage"], list(meta["frame_steps"])
        test.density, test.d_mean, test.est = meta["density"], meta["d_mean"], meta["est"]
        test.walls_meta, test.timings = meta["walls_meta"], meta["timings"]
        if meta["consolidation"] is not None:
            test.consolidation = meta["consolidation"]
        test.pack_info = dict(meta["pack_info"])
        test.history = {k: list(np.atleast_1d(v)) for k, v in g["hist"].items()}
        test.clock = ck.CheckpointClock(test.cfg["output"], sim.step_count)
        test.open_writer(resume=(Path(out_dir) / ck.SNAPSHOT, meta["n_frames"]))
        return test

    def finish(self, status="complete") -> Path:
        return Path(super().finish(status))


def run_lammps(cfg: dict, out_dir, progress: bool | None = None) -> Path:
    """Run a validated config on the LAMMPS engine (every MPI rank calls this; rank 0
    holds out_dir's lock for all, an old checkpoint there is deleted)."""
    run = LammpsSceneRun(cfg, out_dir, progress).prepare() if cfg["scene"] == "file" \
        else LammpsBiaxialTest(cfg, out_dir, progress)
    with ck.run_folder(out_dir, fresh=True, comm=_comm()):
        return Path(run.start().run())
