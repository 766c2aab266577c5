"""The DEM engine: Simulation = particles + walls + contact law + neighbour list + integrator.

API contract: docs/file-formats.md 'DEM engine API'. No
renames. Additions beyond the contract: `Simulation.invalidate()` (after changing positions
or radii by hand), `Simulation.neighbour_builds`, `Simulation.dim`,
`Simulation.max_overlap_ratio()`, `time_step_limits()` (the three limits before safety),
energies()["potential_gravity"] (with gravity), `SERIAL_BELOW`, `serial_below()`,
`Simulation(..., box=walls.PeriodicBox(lo, hi, periodic))` (periodic axes: pairs interact
through their nearest images, positions are not wrapped) and `Simulation.box`.
Documentation of the law, the time-step rule (the explicit dashpot limit is 2 m/(lambda D_n),
lambda = 6 / 8 for dense 2-d / 3-d packings) and the measured numbers: docs/dem_engine.md.

A step (velocity Verlet, integrator.py): half kick + drift, walls move by velocity*dt, the
neighbour list is rebuilt if some particle travelled more than skin/2, contact forces (plus
gravity) are summed, hooks add their forces, second half kick. Without hooks the whole loop
runs inside one compiled function (`advance`), leaving it only to rebuild the list. Both
paths execute the same floating-point operations, so results are bitwise identical whether
or not hooks are set (and for any number of Numba threads: every sum has a fixed order).

Hooks are also called once for the initial force evaluation (before the first step, with
the contact history frozen), like LAMMPS's setup of its fixes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numba
import numpy as np
from numba import njit

from common.periodic import minimum_image

from .contact_laws import (
    ContactParams,
    LawParams,
    PairHistory,
    PassSettings,
    WallHistory,
    contact_elastic_energy,
    empty_history,
    empty_wall_history,
    particle_contact_forces,
    wall_reactions,
)
from .integrator import (
    CHUNK,
    Kicks,
    ParticleArrays,
    Resultants,
    Travel,
    gather_kicks,
    kick,
    kick_drift,
    move_walls,
    n_chunks,
)
from .neighbours import NeighbourList, PairList, transfer_history, wall_travel2
from .particles import Particles
from .walls import PeriodicBox, WallPlanes, Walls

# Assumed Poisson ratio for the Rayleigh time (E_n is a contact modulus E* = E/(2(1-nu^2))).
NU_RAYLEIGH = 0.3
# Largest eigenvalue of the normal-projected contact Laplacian of a dense packing:
# 2 for an isolated pair, 6 for the hexagonal (2-d) and 8 for the FCC (3-d) lattice (Bloch
# analysis). The explicit dashpot is stable for dt < 2 m / (lambda D_n): the "2 m/D_n" of a
# single contact is NOT sufficient in a dense packing.
DASHPOT_LAMBDA = {2: 6.0, 3: 8.0}
# Below this many particles a step runs on one thread, where a second thread gains nothing
# or loses: two chunks (integrator.CHUNK) with OpenMP's spinning workers (a region starts in
# ~2 us on two threads), 4000 with TBB's or the workqueue's (10-400 us, 28 us).
# None: by the threading layer numba runs (serial_below()); an int overrides.
SERIAL_BELOW: int | None = None
_NO_GROWTH = np.zeros(0)  # r_build of the kernels when no radius grew since the build


class StepArrays(NamedTuple):
    """Everything the kernels of a step read and write (Simulation._arrays)."""

    p: ParticleArrays
    out: Resultants
    kicks: Kicks
    travel: Travel
    nl: PairList
    hist: PairHistory
    walls: WallPlanes
    whist: WallHistory
    chunk_wf: np.ndarray  # (chunks, W, D) the wall forces summed per chunk
    wall_force: np.ndarray  # (W, D) force by the particles on each wall
    acc: np.ndarray  # (2,) t, work of the moving walls on the particles
    period: np.ndarray | None  # (D,) lengths of a periodic box (0: open axis), or None


class DivergenceError(RuntimeError):
    """The run diverged: which step, which particle (-1 if none) and why."""

    def __init__(self, step: int, particle: int, cause: str):
        self.step, self.particle, self.cause = int(step), int(particle), cause
        super().__init__(f"DEM diverged at step {step}, particle {particle}: {cause}")


def serial_below() -> int:
    """Particle count below which a step runs on one thread (SERIAL_BELOW)."""
    if SERIAL_BELOW is not None:
        return SERIAL_BELOW
    numba.get_num_threads()  # launches numba's threading layer, if not yet
    return 2 * CHUNK if numba.threading_layer() == "omp" else 4000


def time_step_limits(particles: Particles, params: ContactParams,
                     max_overlap_ratio: float = 0.01) -> dict:
    """The three stability limits (s) before any safety factor.

    rayleigh: pi r sqrt(rho/G)/(0.1631 nu + 0.8766), G = (1 - nu) E_n (nu = 0.3);
    hertz:    2/omega of the stiffest pair, omega^2 = k/m*, k = 2 E_n sqrt(r* delta) at
              delta = max_overlap_ratio * r (equal spheres: r* = r/2, m* = m/2);
    dashpot:  2 m/(lambda D_n), lambda = DASHPOT_LAMBDA[dim] (explicit dashpot), and
              2 m/(3.5 lambda D_t) for the optional tangential dashpot (the contact point of
              a pair has the mass m/7 once rotation is counted, 3.5 x less than m* = m/2);
              none for damping="restitution" (its damping ratio is fixed by e).
    """
    r = particles.radius
    m = particles.mass
    rho = m / (4.0 / 3.0 * np.pi * r**3)
    G = (1.0 - NU_RAYLEIGH) * params.E_n
    t_r = float(np.min(np.pi * r * np.sqrt(rho / G) / (0.1631 * NU_RAYLEIGH + 0.8766)))
    omega2 = 4.0 * params.E_n * r * np.sqrt(0.5 * max_overlap_ratio) / m
    t_h = float(np.min(2.0 / np.sqrt(omega2)))
    lam = DASHPOT_LAMBDA[particles.dim]
    t_d = math.inf
    if params.damping == "paper":  # the restitution model's dashpots scale with the springs
        if params.D_n > 0:
            t_d = float(2.0 * np.min(m) / (lam * params.D_n))
        if params.D_t > 0:  # tangential: contact-point mass m/7 of a pair (rotation)
            t_d = min(t_d, float(2.0 * np.min(m) / (3.5 * lam * params.D_t)))
    return {"rayleigh": t_r, "hertz": t_h, "dashpot": t_d}


def stable_time_step(particles: Particles, params: ContactParams,
                     max_overlap_ratio: float = 0.01, safety: float = 0.2) -> float:
    """safety x the smallest of the Rayleigh, Hertz-contact and explicit-dashpot limits."""
    if not 0 < safety <= 1:
        raise ValueError(f"safety = {safety!r}; allowed: (0, 1]")
    return safety * min(time_step_limits(particles, params, max_overlap_ratio).values())


@njit(cache=True, error_model="numpy")
def forces_and_kicks(integrate, drift, law, fp, a):
    """Contact forces of the law (LawParams) under fp (PassSettings) on the StepArrays a,
    complete (second particles included), and the walls' reactions; integrate: then the
    second half kick; drift: then the next step's first half kick and drift. Two passes
    over memory: the rows, then the gather with the kicks."""
    particle_contact_forces(a.p, law, fp, a.nl, a.hist, a.walls, a.whist, a.out, a.chunk_wf,
                            a.period)
    gather_kicks(integrate, drift, a.nl, a.hist, a.p, a.out, a.kicks, a.travel, fp.dt)
    a.acc[1] += wall_reactions(a.chunk_wf, a.walls.velocity, fp.dt, a.wall_force)


@njit(cache=True, error_model="numpy")
def advance(nsteps, law, fp, a, half_skin, wp_build):
    """Up to nsteps full steps without hooks (fp.update True), two passes over memory per
    step. Stops after the drift of a step that needs a new neighbour list (a particle or a
    wall moved more than half_skin since the build, the walls then at wp_build) and returns
    the number of completed steps and True then. On entry the forces are complete."""
    lim2 = half_skin * half_skin
    kick_drift(a.p, a.out, a.kicks, a.travel, fp.dt)
    for k in range(nsteps):
        move_walls(a.walls.point, a.walls.velocity, fp.dt)
        if a.travel.chunk_max.max() > lim2 or wall_travel2(a.walls.point, wp_build) > lim2:
            return k, True
        forces_and_kicks(True, k < nsteps - 1, law, fp, a)
        a.acc[0] += fp.dt
    return nsteps, False


class Simulation:
    """A DEM run. See the module docstring and docs/file-formats.md 'DEM engine API'."""

    def __init__(self, particles: Particles, walls: Walls | None, params: ContactParams, *,
                 dt: float | None = None, dt_safety: float = 0.2, gravity=None,
                 thickness: float | None = None, skin: float | None = None,
                 dt_check: bool = True, box: PeriodicBox | None = None):
        dim = particles.dim
        walls = Walls.empty(dim) if walls is None else walls
        if walls.dim != dim and walls.n > 0:
            raise ValueError(f"walls are {walls.dim}-d; allowed: {dim}-d like the particles")
        if walls.n == 0:
            walls = Walls.empty(dim)
        self.particles, self.walls, self.params = particles, walls, params
        if box is not None and box.lo.shape != (dim,):
            raise ValueError(f"box is {box.lo.size}-d; allowed: {dim}-d like the particles")
        self.box = box if box is not None and np.any(box.periodic) else None
        if dt is None:
            dt = stable_time_step(particles, params, safety=dt_safety)
        elif dt_check:
            crit = stable_time_step(particles, params, safety=1.0)
            if not 0 < dt <= crit:
                raise ValueError(f"dt = {dt!r}; allowed: (0, {crit:.4g}] (stability limit, "
                                 f"{time_step_limits(particles, params)})")
        self.dt = float(dt)
        self.dt_check = dt_check
        g = np.zeros(dim) if gravity is None else np.asarray(gravity, dtype=np.float64)
        if g.shape != (dim,):
            raise ValueError(f"gravity has shape {g.shape}; allowed: ({dim},)")
        self.gravity = g
        rmean = float(np.mean(particles.radius))
        if thickness is None and dim == 2:
            thickness = 2.0 * rmean  # docs/design.md §3: h = mean diameter
        self.thickness = thickness
        self.skin = 0.1 * rmean if skin is None else float(skin)
        self.hooks: list[Callable[[Simulation], None]] = []
        n = particles.n
        self.force = np.zeros((n, dim))
        self.torque = np.zeros((n, 1 if dim == 2 else 3))
        self.step_count = 0
        self._acc = np.zeros(2)  # t, work done by moving walls on the particles
        self._work = np.zeros((n, 2))  # frictional, dashpot work of each particle's contacts
        self._nl = NeighbourList(self.skin, self._box_view())
        self._nl.build(particles.x, particles.radius, walls.point, walls.normal)
        self._hist = empty_history(self._nl.nbr.size, dim, params.friction)
        self._whist = empty_wall_history(n, walls.n, dim, params.friction)
        self._forces_valid = False

    # ------------------------------------------------------------------ properties
    @property
    def t(self) -> float:
        return float(self._acc[0])

    @t.setter
    def t(self, value: float):
        self._acc[0] = value

    @property
    def dim(self) -> int:
        return self.particles.dim

    @property
    def neighbour_builds(self) -> int:
        return self._nl.n_builds

    def invalidate(self):
        """Call after changing positions or radii by hand: rebuild the list, recompute
        the forces before the next step."""
        self._rebuild()
        self._forces_valid = False

    # ------------------------------------------------------------------ stepping
    def _arrays(self, drift: bool = False) -> StepArrays:
        """The arrays of the kernels. drift: those of a step that drifts, whose travel must
        count radius growth (otherwise no build radii are passed, and none are compared)."""
        p = self.particles
        quat = p.quat if p.quat is not None else np.zeros((0, 4))
        shape = (n_chunks(p.n), self.walls.n, self.dim)
        if getattr(self, "_cwf", None) is None or self._cwf.shape != shape:
            self._cwf = np.zeros(shape)
            self._cmax = np.zeros(shape[0])
        if getattr(self, "_hm", None) is None or self._hm.shape != p.v.shape:
            # the half-step kick factors dt/2m, dt/2I per component (the kicks are loops over
            # flat elements); kick_drift refreshes them every step
            self._hm = np.repeat(0.5 * self.dt / p.mass, p.v.shape[1]).reshape(p.v.shape)
            self._hi = np.repeat(0.5 * self.dt / p.inertia,
                                 p.omega.shape[1]).reshape(p.omega.shape)
        # the build radii only where some radius grew since (integrator.travel_max)
        grown = drift and np.any(p.radius > self._nl.r_build)
        r_build = self._nl.r_build if grown else _NO_GROWTH
        return StepArrays(
            ParticleArrays(p.x, p.v, p.omega, p.phi, quat, p.mass, p.inertia, p.radius),
            Resultants(self.force, self.torque, self._work), Kicks(self._hm, self._hi),
            Travel(self._nl.x_build, r_build, self._cmax), self._nl.kernel_view, self._hist,
            self.walls.kernel_view, self._whist, self._cwf, self.walls.force, self._acc,
            None if self.box is None else self.box.period)

    def _box_view(self):
        """(box_lo, period) of the periodic box, or None (neighbours.NeighbourList)."""
        return None if self.box is None else (self.box.lo, self.box.period)

    def _period_or_zero(self) -> np.ndarray:
        return np.zeros(self.dim) if self.box is None else self.box.period

    def _branch(self, i, j):
        """x_i - x_j of the pairs (i, j), nearest images in a periodic box."""
        d = self.particles.x[i] - self.particles.x[j]
        return d if self.box is None else minimum_image(d, self.box.period)

    def _law(self) -> LawParams:
        return self.params.kernel_params()

    def _pass(self, update: bool) -> PassSettings:
        return PassSettings(self.gravity, bool(np.any(self.gravity != 0)), self.dt, update)

    def _forces(self, update: bool, integrate: bool = False):
        forces_and_kicks(integrate, False, self._law(), self._pass(update), self._arrays())

    def threads(self) -> int:
        """Threads a step runs on: one below serial_below() particles (a parallel region's
        start-up costs more than it saves there), else numba's current setting."""
        return 1 if self.particles.n < serial_below() else numba.get_num_threads()

    def _initial_forces(self):
        acc1 = self._acc[1]
        self._forces(update=False)
        self._acc[1] = acc1  # no work counted for the setup evaluation
        for hook in self.hooks:
            hook(self)
        self._forces_valid = True

    def _rebuild(self):
        p = self.particles
        old_row, old_nbr, old_hist = self._nl.row, self._nl.nbr, self._hist
        self._nl.build(p.x, p.radius, self.walls.point, self.walls.normal)
        new_hist = empty_history(self._nl.nbr.size, self.dim, self.params.friction)
        transfer_history(old_row, old_nbr, self._nl.row, self._nl.nbr, old_hist, new_hist,
                         self.params.friction)
        self._hist = new_hist

    def _finish_step(self):
        """Forces at the drifted positions, hooks, second half kick."""
        if self.hooks:
            self._forces(update=True)
            for hook in self.hooks:
                hook(self)
            a = self._arrays()
            kick(a.p, a.out, a.kicks)
        else:
            self._forces(update=True, integrate=True)
        self._acc[0] += self.dt
        self.step_count += 1

    def step(self, n: int = 1) -> None:
        """Advance n steps (on self.threads() threads; the results are the same bits for any
        number)."""
        outer = numba.get_num_threads()
        numba.set_num_threads(min(outer, self.threads()))
        try:
            self._step(n)
        finally:
            numba.set_num_threads(outer)

    def _step(self, n: int) -> None:
        if not self._forces_valid:
            self._initial_forces()
        done = 0
        while done < n:
            a = self._arrays(drift=True)
            half_skin = 0.5 * self._nl.skin
            if self.hooks:
                kick_drift(a.p, a.out, a.kicks, a.travel, self.dt)
                move_walls(self.walls.point, self.walls.velocity, self.dt)
                if (self._cmax.max() > half_skin * half_skin
                        or wall_travel2(self.walls.point, self._nl.wp_build)
                        > half_skin * half_skin):
                    self._rebuild()
                self._finish_step()
                done += 1
                continue
            k, mid = advance(n - done, self._law(), self._pass(True), a, half_skin,
                             self._nl.wp_build)
            self.step_count += k
            done += k
            if mid:
                self._rebuild()
                self._finish_step()
                done += 1

    # ------------------------------------------------------------------ output
    def contacts(self) -> dict:
        """Snapshot of the open contacts (pairs kind 0, walls kind 1) of the last step."""
        p = self.particles
        h = self._hist
        state, diss, fj = h.state, h.diss, h.fj
        s = np.nonzero(state)[0]
        i = self._nl.first[s]
        j = self._nl.nbr[s]
        dx = self._branch(i, j)
        dist = np.linalg.norm(dx, axis=1)
        nrm = dx / dist[:, None]
        delta = p.radius[i] + p.radius[j] - dist
        point_p = p.x[i] - (p.radius[i] - 0.5 * delta)[:, None] * nrm
        wh = self._whist
        wstate, wdiss, wf = wh.state, wh.diss, wh.f
        iw, w = np.nonzero(wstate)
        h = np.einsum("kd,kd->k", p.x[iw] - self.walls.point[w], self.walls.normal[w])
        # the wall's contact point: the middle of the overlap as well, lever r - delta/2
        point_w = p.x[iw] - (0.5 * (p.radius[iw] + h))[:, None] * self.walls.normal[w]
        return {
            "pair": np.concatenate([np.stack([i, j], axis=1),
                                    np.stack([iw, -(w + 1)], axis=1)]).astype(np.int64),
            "force": np.concatenate([-fj[s], wf[iw, w]]),
            "point": np.concatenate([point_p, point_w]),
            "state": np.concatenate([state[s], wstate[iw, w]]).astype(np.uint8),
            "dissipation": np.concatenate([diss[s], wdiss[iw, w]]),
            "kind": np.concatenate([np.zeros(s.size, np.uint8), np.ones(iw.size, np.uint8)]),
        }

    def coordination(self) -> float:
        """Mean number of particle contacts per particle (pairs only)."""
        return 2.0 * np.count_nonzero(self._hist.state) / max(self.particles.n, 1)

    def energies(self) -> dict:
        p = self.particles
        prm = self.params
        kinetic = 0.5 * float(np.sum(p.mass * np.sum(p.v**2, axis=1))
                              + np.sum(p.inertia * np.sum(p.omega**2, axis=1)))
        elastic = contact_elastic_energy(p.x, p.radius, self._nl.first, self._nl.nbr,
                                         self._hist, self.walls.kernel_view, self._whist,
                                         prm.kernel_params(), self._period_or_zero())
        out = {
            "kinetic": kinetic,
            "elastic": float(elastic),
            "dissipated_friction": float(self._work[:, 0].sum()),
            "dissipated_damping": float(self._work[:, 1].sum()),
            "work_external": float(self._acc[1]),
        }
        if np.any(self.gravity != 0):
            out["potential_gravity"] = float(-np.sum(p.mass * (p.x @ self.gravity)))
        return out

    def max_overlap_ratio(self) -> tuple[float, int]:
        """Largest overlap / min radius over open contacts and the particle concerned."""
        c = self.contacts()
        if len(c["pair"]) == 0:
            return 0.0, -1
        p = self.particles
        i, j = c["pair"][:, 0], c["pair"][:, 1]
        wall = j < 0
        jj = np.where(wall, 0, j)
        dist = np.linalg.norm(self._branch(i, jj), axis=1)
        delta = np.where(wall, 0.0, p.radius[i] + p.radius[jj] - dist)
        rmin = np.where(wall, p.radius[i], np.minimum(p.radius[i], p.radius[jj]))
        if np.any(wall):
            w = -j[wall] - 1
            h = np.einsum("kd,kd->k", p.x[i[wall]] - self.walls.point[w], self.walls.normal[w])
            delta[wall] = p.radius[i[wall]] - h
        ratio = delta / rmin
        k = int(np.argmax(ratio))
        return float(ratio[k]), int(i[k])

    def check_state(self) -> None:
        """Raise DivergenceError on NaN/inf, a particle moving more than half its radius
        per step (kinetic-energy blow-up), an overlap above half the smaller radius, or a
        time step above the critical step of the stiffest open contact."""
        p = self.particles
        for name in ("x", "v", "omega"):
            bad = ~np.all(np.isfinite(getattr(p, name)), axis=1)
            if np.any(bad):
                k = int(np.argmax(bad))
                raise DivergenceError(self.step_count, k, f"non-finite {name} = "
                                      f"{getattr(p, name)[k].tolist()}")
        travel = np.linalg.norm(p.v, axis=1) * self.dt / p.radius
        k = int(np.argmax(travel))
        if travel[k] > 0.5:
            raise DivergenceError(self.step_count, k, f"kinetic-energy blow-up: speed "
                                  f"{np.linalg.norm(p.v[k]):.4g} mm/s moves the particle "
                                  f"{travel[k]:.3g} radii per step")
        ratio, k = self.max_overlap_ratio()
        if ratio > 0.5:
            raise DivergenceError(self.step_count, k, f"overlap {ratio:.3g} x the smaller "
                                  "radius > 0.5 (time step too large or load too high)")
        if self.dt_check:
            self._check_stiffest_contact()

    def _check_stiffest_contact(self):
        p = self.particles
        state = self._hist.state
        s = np.nonzero(state)[0]
        if s.size == 0:
            return
        i, j = self._nl.first[s], self._nl.nbr[s]
        dist = np.linalg.norm(self._branch(i, j), axis=1)
        delta = np.maximum(p.radius[i] + p.radius[j] - dist, 0.0)
        rstar = p.radius[i] * p.radius[j] / (p.radius[i] + p.radius[j])
        mstar = p.mass[i] * p.mass[j] / (p.mass[i] + p.mass[j])
        k = 2.0 * self.params.E_n * np.sqrt(rstar * delta)
        with np.errstate(divide="ignore"):
            dt_c = 2.0 * np.sqrt(mstar / k)
        c = int(np.argmin(dt_c))
        if self.dt > dt_c[c]:
            raise DivergenceError(self.step_count, int(i[c]),
                                  f"time step {self.dt:.4g} s exceeds the critical step "
                                  f"{dt_c[c]:.4g} s of the stiffest contact ({i[c]}, {j[c]})")

    # ------------------------------------------------------------------ resume
    def state_dict(self) -> dict:
        """Everything needed to continue bit-identically (copies)."""
        p, w = self.particles, self.walls
        d = {"dim": p.dim, "step_count": self.step_count, "dt": self.dt, "skin": self.skin,
             "thickness": math.nan if self.thickness is None else float(self.thickness),
             "dt_check": int(self.dt_check), "forces_valid": int(self._forces_valid),
             "n_builds": self._nl.n_builds}
        arrays = {"x": p.x, "v": p.v, "omega": p.omega, "phi": p.phi, "radius": p.radius,
                  "mass": p.mass, "inertia": p.inertia, "group": p.group, "x0": p.x0,
                  "wall_point": w.point, "wall_normal": w.normal, "wall_velocity": w.velocity,
                  "wall_kind": w.kind, "wall_force": w.force,
                  "wall_friction": w.friction, "gravity": self.gravity,
                  "force": self.force, "torque": self.torque, "acc": self._acc,
                  "work": self._work, "nl_row": self._nl.row, "nl_nbr": self._nl.nbr,
                  "nl_x_build": self._nl.x_build, "nl_r_build": self._nl.r_build,
                  "nl_wrow": self._nl.wrow, "nl_wnbr": self._nl.wnbr,
                  "nl_wp_build": self._nl.wp_build}
        if p.quat is not None:
            arrays["quat"] = p.quat
        if self.box is not None:
            arrays.update(box_lo=self.box.lo, box_hi=self.box.hi,
                          box_periodic=self.box.periodic.astype(np.uint8))
        for k, a in self._hist._asdict().items():
            arrays["hist_" + k] = a
        for k, a in self._whist._asdict().items():
            arrays["whist_" + k] = a
        d.update({k: np.array(a, copy=True) for k, a in arrays.items()})
        return d

    @classmethod
    def from_state_dict(cls, d: dict, params: ContactParams, hooks=()) -> Simulation:
        a = {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
             for k, v in d.items()}
        p = Particles(x=a["x"], v=a["v"], omega=a["omega"], phi=a["phi"], radius=a["radius"],
                      mass=a["mass"], inertia=a["inertia"], group=a["group"],
                      quat=a.get("quat"), x0=a["x0"])
        w = Walls(point=a["wall_point"], normal=a["wall_normal"],
                  velocity=a["wall_velocity"], kind=a["wall_kind"], force=a["wall_force"],
                  friction=a.get("wall_friction"))  # absent in older checkpoints: 1
        w.normal = a["wall_normal"]  # exact bits, no renormalisation
        saved_friction = (a["hist_xi"].shape[0] == a["hist_state"].shape[0]
                          and a["whist_xi"].shape[0] == p.n)
        if params.friction != saved_friction:
            raise ValueError(f"params.friction = {params.friction} does not match the saved "
                             f"contact history (friction = {saved_friction})")
        sim = cls.__new__(cls)
        sim.particles, sim.walls, sim.params = p, w, params
        sim.box = (PeriodicBox(a["box_lo"], a["box_hi"], a["box_periodic"].astype(bool))
                   if "box_lo" in a else None)
        sim.dt = float(a["dt"])
        sim.dt_check = bool(a["dt_check"])
        sim.gravity = a["gravity"]
        th = float(a["thickness"])
        sim.thickness = None if math.isnan(th) else th
        sim.skin = float(a["skin"])
        sim.hooks = list(hooks)
        sim.force, sim.torque = a["force"], a["torque"]
        sim.step_count = int(a["step_count"])
        sim._acc, sim._work = a["acc"], a["work"]
        nl = NeighbourList(sim.skin, sim._box_view())
        nl.set_pairs(a["nl_row"], a["nl_nbr"], a["nl_wrow"], a["nl_wnbr"])
        nl.x_build, nl.r_build = a["nl_x_build"], a["nl_r_build"]
        nl.wp_build = a["nl_wp_build"]
        nl.n_builds = int(a["n_builds"])
        sim._nl = nl
        sim._hist = PairHistory(*(a["hist_" + k] for k in PairHistory._fields))
        sim._whist = WallHistory(*(a["whist_" + k] for k in WallHistory._fields))
        sim._forces_valid = bool(a["forces_valid"])
        return sim
