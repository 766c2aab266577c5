"""The biaxial compression test of paper §2.2: pack, consolidate isotropically to p, shear.

Specimen: grains between a bottom platen (wall 0, fixed) and a top platen (wall 1, moved by
the servo during consolidation, at constant velocity during shearing); left and right free
sides carry the membrane and the confining pressure p (dem.membrane); in 3-d, fixed walls 2
and 3 normal to e3 give plane strain. Friction applies at the platens (rough platens,
`specimen.platens`); the e3 walls are smooth by default (`specimen.plane_strain_walls`): plane
strain constrains the normal displacement only, and wall friction there would carry part of
the lateral load (+3.4 % of p at full 3-d size with rough walls).

Quasi-static: with Table 1's dashpot the run is slow in physical time (the damping force
D_n eps_rate d is small against p h d only for eps_rate << p h / D_n), so the density is scaled
to rho = p (I / (eps_rate d))^2 for a target inertia number I (docs/design.md §3): the explicit
time step grows with the mass while I stays below 1e-3. No other numerical damping is used.

Measures (compression positive, 2-d stresses per thickness h):
- specimen: the polygon through the membrane grains' centres closed by the platens, area
  A (2-d) and V = A h; 3-d: V = the volume between the two membrane nets (through the
  centres, extended to the platens and e3 walls), the volume the pressure acts on.
- axial stress = platen force / (V / H), lateral stress = -(1/V) sum over every force row of
  f_x (x_c - x_p)_x, the Love-Weber mean of the contact forces (pairs, walls, membrane links;
  pressure loads act at the centres and add nothing), which in equilibrium equals p by the
  virial theorem; axial strain = (H0 - H)/H0; volumetric strain = (V0 - V)/V0, both from the
  consolidated state.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dem import membrane as mb
from dem.checkpoint import (
    SNAPSHOT,
    CheckpointClock,
    checkpoint_when_due,
    remove_checkpoint,
    run_folder,
    run_hash,
    write_checkpoint,
)
from dem.config import contact_params, public
from dem.output import HISTORY_FIELDS, DemWriter
from dem.packing import Packing, hexagonal_lattice, inflate, jitter_radii, stacked_lattice

BOTTOM, TOP = 0, 1


def mean_diameter(cfg: dict) -> float:
    pk = cfg["packing"]
    return pk["diameter"] if pk["kind"] != "inflation" else 0.5 * (pk["d_min"] + pk["d_max"])


def scaled_density(cfg: dict, d: float | None = None) -> float:
    """rho = p (I / (eps_rate d))^2: the density giving the target inertia number (or the
    material density when mass scaling is off)."""
    ld = cfg["loading"]
    if not ld["mass_scaling"]:
        return float(cfg["material"]["density"])
    d = mean_diameter(cfg) if d is None else d
    return float(ld["pressure"] * (ld["inertia_number"] / (ld["strain_rate"] * d)) ** 2)


def inertia_number(strain_rate: float, d: float, rho: float, p: float) -> float:
    return float(abs(strain_rate) * d * math.sqrt(rho / p))


def append_history_row(h: dict, sim, spec, *, lateral_stress: float, energies: dict,
                       n_contacts: float, coordination: float, d: float, density: float,
                       stage: str) -> None:
    """One row of the biaxial test's history (dem.h5 `history`), the same columns for the
    Numba and the LAMMPS engine: strains against the reference height and volume of the
    shearing stage, the membrane's energy counted as elastic."""
    H, V = spec.height(sim), spec.volume(sim)
    H0, V0 = spec.ref.get("H0", H), spec.ref.get("V0", V)
    rate = abs(sim.walls.velocity[TOP, 1] - sim.walls.velocity[BOTTOM, 1]) / H
    h["t"].append(sim.t)
    h["axial_strain"].append((H0 - H) / H0)
    h["axial_stress"].append(spec.axial_stress(sim))
    h["lateral_stress"].append(float(lateral_stress))
    h["volumetric_strain"].append((V0 - V) / V0)
    h["kinetic_energy"].append(float(energies["kinetic"]))
    h["elastic_energy"].append(float(energies["elastic"]) + spec.membrane.energy)
    h["dissipated_friction"].append(float(energies["dissipated_friction"]))
    h["dissipated_damping"].append(float(energies["dissipated_damping"]))
    h["inertia_number"].append(inertia_number(rate, d, density, spec.p))
    h["n_contacts"].append(float(n_contacts))
    h["coordination"].append(float(coordination))
    h["stage"].append(0 if stage == "consolidation" else 1)


def hertz_overlap(E_n: float, rstar: float, force: float) -> float:
    """Overlap carrying `force` under eq. (4) without damping: f = 4/3 E_n sqrt(r*) delta^1.5."""
    return (3.0 * force / (4.0 * E_n * math.sqrt(rstar))) ** (2.0 / 3.0)


def time_step(cfg: dict, d_min: float, d_mean: float, rho: float, thickness: float) -> float:
    """Stable step for the smallest grain: dt_safety x the Hertz and Rayleigh limits at the
    overlap a contact carries under about twice the confining pressure (the stiffest
    contacts of the run), and half the explicit-dashpot limit (a strict bound, so it needs
    no further safety)."""
    from dem.engine import time_step_limits
    from dem.particles import Particles

    p = cfg["loading"]["pressure"]
    dim = cfg["dim"]
    f = 2.0 * p * d_mean * (thickness if dim == 2 else d_mean)
    r = 0.5 * d_min
    ratio = min(hertz_overlap(cfg["material"]["E_n"], 0.5 * r, f) / r, 0.3)
    lim = time_step_limits(Particles.spheres(np.zeros((2, dim)), r, rho), contact_params(cfg),
                           max_overlap_ratio=ratio)
    safety = cfg["loading"]["dt_safety"]
    return float(min(safety * lim["hertz"], safety * lim["rayleigh"], 0.5 * lim["dashpot"]))


def estimate_steps(cfg: dict) -> dict:
    """Time step, density and step count before any work (refused beyond loading.max_steps)."""
    from common.config import ConfigError

    ld = cfg["loading"]
    pk = cfg["packing"]
    d = mean_diameter(cfg)
    dmin = pk["diameter"] * (1 - pk["radius_jitter"]) if pk["kind"] != "inflation" else pk["d_min"]
    h = cfg["specimen"]["thickness"] or d
    rho = scaled_density(cfg, d)
    dt = time_step(cfg, dmin, d, rho, h)
    n_shear = int(math.ceil(ld["final_strain"] / (ld["strain_rate"] * dt)))
    n_cons = int(math.ceil(ld["max_consolidation_strain"] / (ld["consolidation_rate"] * dt)))
    inertia = inertia_number(ld["strain_rate"], d, rho, ld["pressure"])
    if inertia > ld["max_inertia_number"]:
        raise ConfigError("loading.strain_rate", ld["strain_rate"],
                          f"a rate giving I <= {ld['max_inertia_number']} (I = {inertia:.3g} "
                          f"at density {rho:.3g} t/mm³; enable loading.mass_scaling)")
    if n_shear > ld["max_steps"]:
        raise ConfigError("loading.strain_rate", ld["strain_rate"],
                          f"a run of <= loading.max_steps = {ld['max_steps']} steps (needs "
                          f"{n_shear} at dt = {dt:.3g} s; raise the rate or scale the mass)")
    return {"dt": dt, "density": rho, "n_shear_steps": n_shear, "max_consolidation_steps":
            n_cons, "inertia_number": inertia, "thickness": h}


# --------------------------------------------------------------------------- stage 1: pack
def build_packing(cfg: dict, rng: np.random.Generator, progress=None, on_cycle=None,
                  state: dict | None = None) -> Packing:
    """on_cycle, state: an inflation's checkpoint hook and the state it continues from
    (packing.inflate)."""
    pk = cfg["packing"]
    dim = cfg["dim"]
    if pk["kind"] == "hexagonal":
        pack = hexagonal_lattice(pk["nx"], pk["ny"], pk["diameter"])
    elif pk["kind"] in ("fcc", "hcp"):
        pack = stacked_lattice(pk["nx"], pk["ny"], pk["nz"], pk["diameter"], pk["kind"])
    else:
        sp = cfg["specimen"]
        box = np.array([sp["width"], sp["height"]] + ([sp["depth"]] if dim == 3 else []))
        d = mean_diameter(cfg)
        return inflate(pk["n_particles"], box, pk["d_min"], pk["d_max"],
                       pk["target_coordination"], rate=pk["growth_rate"],
                       initial_scale=pk["initial_scale"], max_cycles=pk["max_cycles"],
                       balance_tol=pk["balance_tol"], params=contact_params(cfg),
                       density=scaled_density(cfg, d), pressure=cfg["loading"]["pressure"],
                       thickness=cfg["specimen"]["thickness"] or d, rng=rng,
                       progress=progress, on_cycle=on_cycle, state=state)
    pack.radius = jitter_radii(pack.radius, pk["radius_jitter"], rng)
    return pack


# --------------------------------------------------------------------------- platen servo
class PlatenServo:
    """Stage 2 hook: the top platen's velocity follows the axial stress error,
    v = -v_max clip(gain (p - sigma_axial)/p, -1, 1), bottom platen fixed."""

    def __init__(self, spec: Specimen, v_max: float, gain: float = 2.0):
        self.spec, self.v_max, self.gain = spec, float(v_max), float(gain)
        self.active = True

    def __call__(self, sim) -> None:
        if not self.active:
            return
        err = (self.spec.p - self.spec.axial_stress(sim)) / self.spec.p
        sim.walls.velocity[TOP, 1] = -self.v_max * min(1.0, max(-1.0, self.gain * err))


@dataclass
class Specimen:
    """Geometry helpers of the running specimen (membrane, platens, measures)."""

    dim: int
    p: float
    h: float
    membrane: mb.Membrane
    depth: float = 1.0
    ref: dict = field(default_factory=dict)   # H0, V0 of the consolidated state

    def height(self, sim) -> float:
        return float(sim.walls.point[TOP, 1] - sim.walls.point[BOTTOM, 1])

    def volume(self, sim) -> float:
        x = sim.particles.x
        left, right = self.membrane.sides
        if self.dim == 2:
            poly = mb.specimen_polygon_2d(x, left, right, sim.walls.point[BOTTOM, 1],
                                          sim.walls.point[TOP, 1])
            return mb.polygon_area(poly) * self.h
        return self.membrane.enclosed_volume_3d(x, sim.walls)

    def axial_stress(self, sim) -> float:
        f = 0.5 * (sim.walls.force[TOP, 1] - sim.walls.force[BOTTOM, 1])
        return float(f * self.height(sim) / self.volume(sim))

    def polygon(self, sim) -> np.ndarray:
        left, right = self.membrane.sides
        return mb.specimen_polygon_2d(sim.particles.x, left, right,
                                      sim.walls.point[BOTTOM, 1], sim.walls.point[TOP, 1])


def all_rows(sim, spec: Specimen) -> dict:
    """Contact rows of the engine (kinds 0, 1) plus membrane links and pressure loads."""
    con = sim.contacts()
    extra = spec.membrane.contact_rows(sim.particles.x)
    out = {}
    for key in extra:
        a = np.asarray(con[key])
        out[key] = np.concatenate([a.reshape((-1,) + extra[key].shape[1:]).astype(
            extra[key].dtype), extra[key]])
    return out


def love_weber_stress(rows: dict, x: np.ndarray, volume: float) -> np.ndarray:
    """sigma = -(1/V) sum_rows f (x) (x_c - x_p) summed over both partners of pair rows
    (compression positive): the mean stress of the contact forces."""
    pair, f, pt = rows["pair"], rows["force"], rows["point"]
    i, j = pair[:, 0], pair[:, 1]
    branch = pt - x[i]
    s = np.einsum("ca,cb->ab", f, branch)
    inner = j >= 0
    bj = pt[inner] - x[j[inner]]
    s += np.einsum("ca,cb->ab", -f[inner], bj)
    return -0.5 * (s + s.T) / volume


def specimen_walls(cfg: dict, box: np.ndarray):
    """(Walls, walls_meta, pressure ids) of the specimen box: platens 0 (bottom) and 1 (top)
    normal to e2, in 3-d the plane-strain walls 2 and 3 normal to e3; friction factors from
    specimen.platens and specimen.plane_strain_walls."""
    from dem.walls import Walls

    dim = cfg["dim"]
    H = box[1]
    pts = [np.zeros(dim), np.eye(dim)[1] * H]
    nrm = [np.eye(dim)[1], -np.eye(dim)[1]]
    kinds = [1, 1]
    names = ["bottom platen", "top platen"]
    if dim == 3:
        T = box[2]
        pts += [np.zeros(3), np.array([0.0, 0.0, T])]
        nrm += [np.eye(3)[2], -np.eye(3)[2]]
        kinds += [0, 0]
        names += ["front wall (plane strain)", "back wall (plane strain)"]
    nw = len(kinds)
    factor = {"rough": 1.0, "smooth": 0.0}  # on the grains' mu0, mu
    sp = cfg["specimen"]
    friction = [factor[sp["platens"]]] * 2 + [factor[sp["plane_strain_walls"]]] * (nw - 2)
    walls = Walls.planes(np.array(pts), np.array(nrm), np.array(kinds), friction=friction)
    pids = (-(nw + 1), -(nw + 2))
    meta = {"id": [-(w + 1) for w in range(nw)] + list(pids),
            "kind": ["platen" if k == 1 else "wall" for k in kinds] + ["pressure", "pressure"],
            "name": names + ["left membrane pressure", "right membrane pressure"]}
    return walls, meta, pids


def specimen_of_packing(cfg: dict, pack: Packing):
    """(Particles, Walls, walls_meta, Membrane, {density, h, d, dt}) of a packing: grains
    at the scaled density, platens (and e3 walls), the membrane identified on the outer
    layers (its grains in group 1), the stable time step."""
    from dem.particles import Particles

    d = float(2 * pack.radius.mean())
    h = cfg["specimen"]["thickness"] or d
    rho = scaled_density(cfg, d)
    walls, meta, pids = specimen_walls(cfg, pack.box)
    parts = Particles.spheres(pack.x, pack.radius, rho)
    memb = mb.Membrane(parts.x, parts.radius, pressure=cfg["loading"]["pressure"],
                       E_m=cfg["membrane"]["E_m"], thickness=h, platens=(BOTTOM, TOP),
                       y_bottom=0.0, y_top=pack.box[1], gap_factor=cfg["membrane"]["gap_factor"],
                       pressure_ids=pids, walls=walls)
    parts.group[memb.members()] = 1
    dt = time_step(cfg, float(2 * pack.radius.min()), d, rho, h)
    return parts, walls, meta, memb, {"density": rho, "h": h, "d": d, "dt": dt}


# --------------------------------------------------------------------------- the run
class BiaxialTest:
    """Pack -> consolidate -> shear, with history, frames, checkpoints and resume."""

    def __init__(self, cfg: dict, out_dir: str | Path, progress: bool | None = None):
        self.cfg = cfg
        self.out = Path(out_dir)
        self.show = cfg["output"]["progress"] if progress is None else progress
        self.history = {k: [] for k in HISTORY_FIELDS}
        self.history["stage"] = []
        self.stage = "consolidation"
        self.frame_steps: list[int] = []
        self.walls_meta = None
        self.hash = run_hash(cfg)
        self.clock = CheckpointClock(cfg["output"])

    # ---- set-up
    def start(self, pack_state: dict | None = None) -> BiaxialTest:
        """Stage 1 (pack, or continue a packing's checkpoint), the specimen, the first
        record, frame and checkpoint: ready for `run()`."""
        self.setup(pack_state)
        self.open_writer()
        self.record()
        self.frame()
        self.maybe_checkpoint(force=True)
        return self

    def setup(self, pack_state: dict | None = None) -> None:
        from common.progress import Progress
        from dem.engine import Simulation

        cfg = self.cfg
        self.est = estimate_steps(cfg)
        rng = np.random.default_rng(cfg["seed"])
        t0 = time.perf_counter()
        progress = Progress("pack", cfg["packing"]["max_cycles"], enabled=self.show)
        if pack_state is not None:
            progress.update(pack_state["cycle"])
        pack = build_packing(cfg, rng, progress, on_cycle=self.packing_checkpoint,
                             state=pack_state)
        self.pack_info = pack.info
        self.timings = {"pack_s": time.perf_counter() - t0}
        dim = cfg["dim"]
        try:
            parts, walls, self.walls_meta, memb, geo = specimen_of_packing(cfg, pack)
        except ValueError as err:   # a config whose packing no membrane can wrap
            from common.config import ConfigError

            remove_checkpoint(self.out)     # a resume would pack the same again
            raise ConfigError("packing", pack.info.get("kind"), f"a packing two membranes "
                              f"can wrap ({err}; cycles {pack.info.get('cycles', '-')} of "
                              "packing.max_cycles: widen the specimen or pack longer)"
                              ) from err
        self.density, h, H, dt = geo["density"], geo["h"], pack.box[1], geo["dt"]
        self.spec = Specimen(dim, cfg["loading"]["pressure"], h, memb)
        self.servo = PlatenServo(self.spec, cfg["loading"]["consolidation_rate"] * H)
        self.sim = Simulation(parts, walls, contact_params(cfg), dt=dt,
                              thickness=h if dim == 2 else None)
        self.sim.hooks = [memb, self.servo]
        self.clock = CheckpointClock(cfg["output"])

    def open_writer(self, resume=None) -> None:
        p = self.sim.particles
        attrs = {"density_scaled": self.density, "density_material": self.cfg["material"]["density"],
                 "mass_scaling": bool(self.cfg["loading"]["mass_scaling"]),
                 "numerical_damping": "none (contact dashpot D_n only)",
                 "dt": self.sim.dt, "pressure": self.spec.p, "scene": "biaxial",
                 "config_hash": self.hash}
        group = p.group
        self.writer = DemWriter(self.out / "dem.h5", config=public(self.cfg), dim=self.cfg["dim"],
                                thickness=self.spec.h,
                                particles={"radius": p.radius, "mass": p.mass,
                                           "inertia": p.inertia, "group": group, "x0": p.x0},
                                walls=self.walls_meta, attrs=attrs, resume=resume)

    # ---- measurements
    def record(self) -> None:
        sim, spec = self.sim, self.spec
        rows = all_rows(sim, spec)
        sig = love_weber_stress(rows, sim.particles.x, spec.volume(sim))
        append_history_row(self.history, sim, spec, lateral_stress=sig[0, 0],
                           energies=sim.energies(), n_contacts=np.sum(rows["kind"] == 0),
                           coordination=sim.coordination(),
                           d=float(2 * sim.particles.radius.mean()), density=self.density,
                           stage=self.stage)

    def frame(self) -> None:
        sim = self.sim
        p = sim.particles
        rows = all_rows(sim, self.spec)
        H = self.spec.height(sim)
        H0 = self.spec.ref.get("H0", H)
        wp = np.full((len(self.walls_meta["id"]), self.cfg["dim"]), np.nan)
        wn, wf = wp.copy(), wp.copy()
        nw = sim.walls.n
        wp[:nw], wn[:nw], wf[:nw] = sim.walls.point, sim.walls.normal, sim.walls.force
        for side in (0, 1):   # pressure rows: the total load on each side
            wf[nw + side] = -self.spec.membrane.loads[side].sum(axis=0)
        group = np.zeros(p.n, np.uint8)
        group[self.spec.membrane.members()] = 1
        self.writer.write_frame(t=sim.t, step=sim.step_count, axial_strain=(H0 - H) / H0,
                                stage=self.stage, x=p.x, x0=p.x0, phi=p.phi, v=p.v,
                                omega=p.omega, contacts=rows, wall_point=wp, wall_normal=wn,
                                wall_force=wf, group=group)
        self.frame_steps.append(sim.step_count)

    # ---- checks
    def check(self) -> None:
        self.sim.check_state()
        x = self.sim.particles.x
        margin = float(2 * self.sim.particles.radius.max())
        if self.cfg["dim"] == 2:
            out = mb.points_outside_polygon(x, self.spec.polygon(self.sim), margin)
        else:   # 3-d: beyond the outer layers' extreme x by more than a diameter
            left, right = self.spec.membrane.sides
            out = np.flatnonzero((x[:, 0] < x[left, 0].min() - margin)
                                 | (x[:, 0] > x[right, 0].max() + margin))
        if len(out):
            raise mb.MembraneError(self.sim.step_count, int(out[0]),
                                   "grain left the specimen through the membrane")

    def unbalanced(self) -> float:
        from dem.packing import unbalanced_force_ratio
        return unbalanced_force_ratio(self.sim)

    # ---- stages
    def consolidate(self) -> None:
        from common.progress import Progress

        cfg, sim, spec = self.cfg, self.sim, self.spec
        tol = cfg["loading"]["consolidation_tol"]
        every = cfg["output"]["history_every"]
        max_steps = self.est["max_consolidation_steps"]
        prog = Progress("consolidation", max_steps, enabled=self.show)
        while sim.step_count < max_steps:
            sim.step(every)
            self.check()
            self.record()
            sa = self.history["axial_stress"][-1]
            sl = self.history["lateral_stress"][-1]
            ub = self.unbalanced()
            prog.update(sim.step_count, step=sim.step_count, axial=sa, lateral=sl, unbalanced=ub)
            # the lateral stress is NOT a criterion: that it equals p is the check (virial)
            if abs(sa - spec.p) < tol * spec.p and ub < self.cfg["loading"]["balance_tol"]:
                break
            self.maybe_checkpoint()
        else:
            raise mb.MembraneError(sim.step_count, -1, "consolidation did not reach p within "
                                   "loading.max_consolidation_strain")
        self.consolidation = {"steps": sim.step_count, "axial_stress": sa, "lateral_stress": sl,
                              "unbalanced": ub, "lateral_error": (sl - spec.p) / spec.p}
        self.servo.active = False
        sim.walls.velocity[TOP, 1] = 0.0
        spec.ref = {"H0": spec.height(sim), "V0": spec.volume(sim), "step0": sim.step_count}
        self.stage = "shearing"
        self.frame()
        self.maybe_checkpoint(force=True)

    def shear(self) -> None:
        from common.progress import Progress

        cfg, sim, spec = self.cfg, self.sim, self.spec
        ld = cfg["loading"]
        every = cfg["output"]["history_every"]
        H0 = spec.ref["H0"]
        sim.walls.velocity[TOP, 1] = -ld["strain_rate"] * H0
        n_total = int(math.ceil(ld["final_strain"] / (ld["strain_rate"] * sim.dt)))
        n_total = int(math.ceil(n_total / every) * every)
        frame_every = max(every, int(round(n_total / cfg["output"]["n_frames"] / every)) * every)
        step0 = spec.ref["step0"]
        prog = Progress("shearing", n_total, enabled=self.show)
        while sim.step_count - step0 < n_total:
            sim.step(every)
            self.check()
            self.record()
            done = sim.step_count - step0
            prog.update(done, step=sim.step_count, strain=self.history["axial_strain"][-1],
                        q=self.history["axial_stress"][-1] - self.history["lateral_stress"][-1])
            if done % frame_every == 0 or done >= n_total:
                self.frame()
            self.maybe_checkpoint()
        prog.done(strain=self.history["axial_strain"][-1])

    # ---- checkpoint
    def maybe_checkpoint(self, force: bool = False) -> None:
        checkpoint_when_due(self.clock, self.sim.step_count, self.checkpoint, self.out, force)

    def checkpoint(self) -> Path:
        sim, spec = self.sim, self.spec
        arrays = {f"sim/{k}": np.asarray(v) for k, v in sim.state_dict().items()}
        mem_meta, mem_arrays = spec.membrane.checkpoint()
        arrays.update({f"mem/{k}": np.asarray(v) for k, v in mem_arrays.items()})
        arrays.update({f"hist/{k}": np.asarray(v) for k, v in self.history.items()})
        arrays.update(_pack_arrays(self.pack_info))
        meta = {
            "scene": "biaxial", "config": self.cfg, "config_hash": self.hash,
            "stage": self.stage, "ref": spec.ref, "frame_steps": self.frame_steps,
            "density": self.density, "est": self.est, "walls_meta": self.walls_meta,
            "servo_active": self.servo.active, "servo": [self.servo.v_max, self.servo.gain],
            "timings": self.timings, "consolidation": getattr(self, "consolidation", None),
            "membrane": mem_meta,
            "pack_info": {k: v for k, v in self.pack_info.items()
                          if not isinstance(v, np.ndarray)},
            "spec": {"dim": spec.dim, "p": spec.p, "h": spec.h},
        }
        return write_checkpoint(self.out, meta, arrays, self.writer)

    def packing_checkpoint(self, step: int, state) -> None:
        """packing.inflate's hook after each growth cycle: `state()` is the packing's."""
        def save():
            st = state()
            arrays = {f"sim/{k}": np.asarray(v) for k, v in st.pop("sim").items()}
            arrays.update(_pack_arrays(st))
            meta = {"scene": "biaxial", "config": self.cfg, "config_hash": self.hash,
                    "stage": "packing",
                    "packing": {k: v for k, v in st.items() if not isinstance(v, np.ndarray)}}
            write_checkpoint(self.out, meta, arrays)
        checkpoint_when_due(self.clock, step, save, self.out)

    @classmethod
    def from_checkpoint(cls, meta: dict, g: dict, out_dir, progress=None) -> BiaxialTest:
        """The run of a checkpoint (load_checkpoint's meta and arrays), ready for `run()`."""
        from dem.engine import Simulation

        cfg = meta["config"]
        test = cls(cfg, out_dir, progress)
        if meta["stage"] == "packing":
            return test.start(pack_state={"sim": g["sim"], **meta["packing"], **g["pack"]})
        memb = mb.Membrane.restore(meta["membrane"], g["mem"])
        s = meta["spec"]
        test.spec = Specimen(s["dim"], s["p"], s["h"], memb, ref=meta["ref"])
        test.servo = PlatenServo(test.spec, *meta["servo"])
        test.servo.active = meta["servo_active"]
        test.sim = Simulation.from_state_dict(g["sim"], contact_params(cfg),
                                              hooks=(memb, test.servo))
        test.stage = meta["stage"]
        test.frame_steps = list(meta["frame_steps"])
        test.density, test.est = meta["density"], meta["est"]
        test.walls_meta, test.timings = meta["walls_meta"], meta["timings"]
        if meta["consolidation"] is not None:
            test.consolidation = meta["consolidation"]
        test.pack_info = dict(meta["pack_info"])
        test.pack_info.update(g["pack"])
        test.history = {k: list(np.atleast_1d(v)) for k, v in g["hist"].items()}
        test.clock = CheckpointClock(cfg["output"], test.sim.step_count)
        test.open_writer(resume=(Path(out_dir) / SNAPSHOT, meta["n_frames"]))
        return test

    def finish(self, status="complete") -> Path:
        mem = self.spec.membrane
        extra = {"membrane_events": json.dumps(mem.events),
                 "inertia_number_max": float(np.max(self.history["inertia_number"][-max(
                     1, len(self.history["inertia_number"]) // 2):]))
                 if self.history["inertia_number"] else 0.0,
                 "frame_steps": np.asarray(self.frame_steps, dtype=np.int64)}
        if hasattr(self, "consolidation"):
            extra["consolidation"] = json.dumps(self.consolidation)
        if getattr(self, "pack_info", None):
            extra["packing"] = json.dumps({k: v for k, v in self.pack_info.items()
                                           if not isinstance(v, np.ndarray)}, default=float)
        hist = dict(self.history)
        for key in ("d_drawn", "d_final"):
            if getattr(self, "pack_info", None) and key in self.pack_info:
                hist[f"packing_{key}"] = self.pack_info[key]
        path = self.writer.close(hist, status=status, extra_attrs=extra)
        remove_checkpoint(self.out)     # a finished run is not resumed
        return path

    def run(self) -> Path:
        """Stages 2 and 3 after setup() (or after a resume)."""
        try:
            if self.stage == "consolidation":
                self.consolidate()
            self.shear()
        except BaseException as err:
            from dem.engine import DivergenceError

            if isinstance(err, DivergenceError | mb.MembraneError):
                self.finish(status=f"diverged: {err}")
            else:   # interrupted (a stop request, an error): the checkpoint stays
                self.writer.abandon()
            raise
        return self.finish()


def run_biaxial(cfg: dict, out_dir: str | Path, progress: bool | None = None) -> Path:
    """The whole test in out_dir (locked for the run; an old checkpoint there is deleted)."""
    with run_folder(out_dir, fresh=True):
        return BiaxialTest(cfg, out_dir, progress).start().run()


def _pack_arrays(info: dict) -> dict:
    return {f"pack/{key}": np.asarray(info[key]) for key in ("d_drawn", "d_placed", "d_final")
            if key in info}
