"""LAMMPS as a second DEM engine: the paper's law mapped onto the GRANULAR package, driven
through the LAMMPS Python API on rank-local data (docs/dem-lammps.md).

The law (contact_laws.py, eqs. 2-7) in LAMMPS terms, per pair and per wall:

    hertz {4/3 E_n} {D_n} damping velocity
        tangential linear_history {E_t} {D_t/D_n} {mu} limit_damping

`hertz k_n` is F = k_n sqrt(r* delta) delta, so k_n = 4/3 E_n (eq. 4); `damping velocity`
is the constant dashpot D_n; `limit_damping` clamps the total normal force at >= 0; the
tangential spring is eq. (7) with the Coulomb cap mu |f_n| (eq. 5). A wall is a
`fix wall/gran/region` on a `region plane` (r* = r_i), moved by internal variables. Where
LAMMPS differs (the derivations in docs/dem-lammps.md):
  - one friction coefficient: mu0 != mu is refused unless `lammps.single_mu = true`
    (then LAMMPS' mu = material.mu, the sliding coefficient, sticks and slides);
  - the slip velocity of a pair uses the radii, (r_i w_i + r_j w_j) x n (this project:
    the branch lengths r - delta/2); the wall torque lever is r_i (this project: the
    centre's distance to the wall, r_i - delta);
  - the tangential dashpot is x_gammat times the normal dashpot prefactor, so D_t > 0 needs
    D_n > 0, and the restitution law (gamma_t ~ sqrt(E_t m*), not ~ gamma_n) is refused.
Everything else (Hertz spring, dashpot on the half-step velocity, the spring's rotation
into the tangent plane keeping its length, the return map) is the same operation.

The engine object lives on every MPI rank and holds only that rank's atoms. Forces that
are not contacts (membrane, confining pressure) come from hooks called every step inside a
`fix external` callback, after the contact and wall forces and before the second half
kick, exactly where the Numba engine calls its hooks; the same callback accumulates the
rotation phi += omega dt (omega of the half step, as the Numba drift does) and moves the
walls by velocity * dt.
"""

from __future__ import annotations

import math

import numpy as np

from common.config import ConfigError

WALL_FIX = "W{}"
LAMMPS_VERSION = "2025.7.22.4.0"   # the pinned PyPI wheel


# --------------------------------------------------------------------------- validation
def check_representable(cfg: dict) -> None:
    """Refuse (ConfigError, exit 2 before any work) a config the LAMMPS engine cannot run
    with the same law as the Numba engine."""
    m = cfg["material"]
    lm = cfg["lammps"]
    if m["damping"] != "paper":
        raise ConfigError("material.damping", m["damping"],
                          "'paper' with engine = 'lammps' (the restitution law's tangential "
                          "dashpot gamma_t = c sqrt(E_t m*) has no LAMMPS form: LAMMPS "
                          "scales gamma_t with the normal dashpot)")
    if m["mu0"] != m["mu"] and not lm["single_mu"]:
        raise ConfigError("material.mu0", m["mu0"],
                          f"= material.mu = {m['mu']} with engine = 'lammps' (LAMMPS has one "
                          "friction coefficient), or set lammps.single_mu = true to run "
                          "with mu for sticking and sliding")
    if cfg["scene"] == "file" and any(cfg["file"]["periodic"][:cfg["dim"]]):
        raise ConfigError("file.periodic", cfg["file"]["periodic"],
                          "no periodic axis with engine = 'lammps' (its box is shrink-wrapped; "
                          "periodic boxes run on engine = 'numba')")
    if m["D_t"] > 0 and m["D_n"] == 0:
        raise ConfigError("material.D_t", m["D_t"],
                          "0 when material.D_n = 0 with engine = 'lammps' (LAMMPS' tangential "
                          "dashpot is a multiple of the normal one)")


def law_args(params, friction_factor: float = 1.0, single_mu: bool = False) -> str:
    """The granular model arguments of pair_coeff / fix wall/gran/region for ContactParams
    (a wall's friction factor multiplies mu; 0 gives a frictionless wall)."""
    if params.mu0 != params.mu and not single_mu:
        raise ValueError(f"mu0 = {params.mu0} != mu = {params.mu}: LAMMPS has one mu")
    kn = 4.0 / 3.0 * params.E_n                      # eq. (4): F = kn sqrt(r* delta) delta
    xgt = params.D_t / params.D_n if params.D_n > 0 else 0.0
    mu = friction_factor * params.mu
    if params.friction and mu > 0:
        tang = f"tangential linear_history {_f(params.E_t)} {_f(xgt)} {_f(mu)}"
    else:
        tang = "tangential linear_nohistory 0.0 0.0"
    return f"hertz {_f(kn)} {_f(params.D_n)} damping velocity {tang} limit_damping"


def lammps_instance(comm=None):
    """A quiet LAMMPS instance (libmpi loaded through mpi4py first)."""
    from mpi4py import MPI  # noqa: I001  (libmpi is loaded before LAMMPS links to it)
    import lammps

    return lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"],
                         comm=comm if comm is not None else MPI.COMM_WORLD)


# --------------------------------------------------------------------------- the engine
class LammpsSim:
    """A DEM run on LAMMPS with the Numba engine's conventions (units mm-N-s-t, wall w has
    id -(w+1), phi accumulated omega dt, 2-d rotation about e3).

    Construction takes the global initial state (every rank passes the same arrays, each
    keeps its own atoms). `walls` (dem.walls.Walls) is mirrored on every rank: point moves
    by velocity * dt each step (a hook may set velocity), force is the force BY the
    particles ON each wall at the last step (summed over ranks)."""

    def __init__(self, x, radius, mass, walls, params, *, dt, v=None, omega=None,
                 gravity=None, single_mu=False, skin=None, comm=None):
        from mpi4py import MPI

        self.comm = comm if comm is not None else MPI.COMM_WORLD
        x = np.asarray(x, float)
        n, dim = x.shape
        self.n, self.dim, self.rdim = n, dim, 1 if dim == 2 else 3
        self.params, self.walls, self.dt = params, walls, float(dt)
        self.single_mu = bool(single_mu)
        self.gravity = np.zeros(dim) if gravity is None else np.asarray(gravity, float)
        self.hooks: list = []
        self.step_count = 0
        self.t = 0.0
        self.skin = 0.1 * float(np.mean(radius)) if skin is None else float(skin)
        self.wall_origin = walls.point.copy()
        self.moving = [bool(walls.kind[w] == 1 or np.any(walls.velocity[w] != 0))
                       for w in range(walls.n)]
        self._error: BaseException | None = None
        self._started = False
        self.lmp = lammps_instance(self.comm)
        self._build(x, np.asarray(radius, float), np.asarray(mass, float),
                    np.zeros((n, dim)) if v is None else np.asarray(v, float).reshape(n, dim),
                    np.zeros((n, self.rdim)) if omega is None
                    else np.asarray(omega, float).reshape(n, self.rdim))

    # ------------------------------------------------------------------ set-up
    def _build(self, x, radius, mass, v, omega):
        L, dim = self.lmp, self.dim
        lo = x.min(axis=0) - 2 * radius.max()
        hi = x.max(axis=0) + 2 * radius.max()
        if self.walls.n:
            lo = np.minimum(lo, self.walls.point.min(axis=0) - radius.max())
            hi = np.maximum(hi, self.walls.point.max(axis=0) + radius.max())
        zr = 4.0 * radius.max() + self.skin   # 2-d: a periodic e3 extent above the cutoff
        zlo, zhi = (lo[2], hi[2]) if dim == 3 else (-zr, zr)
        law = law_args(self.params, 1.0, self.single_mu)
        L.commands_string(f"""
units si
dimension {dim}
atom_style sphere
atom_modify map yes
boundary m m {'m' if dim == 3 else 'p'}
newton off
region box block {_f(lo[0])} {_f(hi[0])} {_f(lo[1])} {_f(hi[1])} {_f(zlo)} {_f(zhi)} units box
create_box 1 box
pair_style granular
pair_coeff * * {law}
""")
        self._settings()
        pos = np.zeros((self.n, 3))
        pos[:, :dim] = x
        vel = np.zeros((self.n, 3))
        vel[:, :dim] = v
        L.create_atoms(self.n, np.arange(1, self.n + 1), np.ones(self.n, np.int32),
                       pos.ravel(), v=vel.ravel(), shrinkexceed=True)
        total = self.comm.allreduce(L.extract_global("nlocal"))
        if total != self.n:
            raise ValueError(f"LAMMPS created {total} of {self.n} atoms")
        ids = self.local_ids()
        L.numpy.extract_atom("radius")[:len(ids)] = radius[ids]
        L.numpy.extract_atom("rmass")[:len(ids)] = mass[ids]
        om = L.numpy.extract_atom("omega")[:len(ids)]
        om[:] = 0.0
        if dim == 2:
            om[:, 2] = omega[ids, 0]
        else:
            om[:] = omega[ids]
        x0 = L.numpy.extract_atom("d2_x0")[:len(ids)]
        x0[:] = pos[ids]
        L.numpy.extract_atom("d2_phi")[:len(ids)] = 0.0
        self._fixes()

    def _settings(self):
        """What a restart file does not keep (set after create_box or read_restart)."""
        self.lmp.commands_string(f"""
comm_modify vel yes
neighbor {_f(self.skin)} bin
neigh_modify delay 0 every 1 check yes
timestep {_f(self.dt)}
thermo_modify lost error
atom_modify sort 0 0.0
variable halt internal 0
fix P all property/atom d2_x0 3 d2_phi 3 d2_fs 3 d2_ts 3 i_track ghost no
compute PL all pair/local dist fx fy fz p1 p2 p3 p10 p11 p12
compute PI all property/local patom1 patom2
""")

    def _fixes(self):
        L, dim = self.lmp, self.dim
        for w in range(self.walls.n):
            self._add_wall(w)
        if np.any(self.gravity != 0):
            g = float(np.linalg.norm(self.gravity))
            gv = np.zeros(3)
            gv[:dim] = self.gravity / g
            L.command(f"fix G all gravity {_f(g)} vector {_f(gv[0])} {_f(gv[1])} {_f(gv[2])}")
        L.command("fix I all nve/sphere")
        L.command("fix X all external pf/callback 1 1")
        if dim == 2:
            L.command("fix E all enforce2d")
        L.command("fix H all halt 1 v_halt != 0 error continue message no")
        L.set_fix_external_callback("X", self._callback, None)

    def _add_wall(self, w):
        p, nrm = np.zeros(3), np.zeros(3)
        p[:self.dim], nrm[:self.dim] = self.wall_origin[w], self.walls.normal[w]
        move = ""
        if self.moving[w]:
            for a in "xyz"[:self.dim]:
                self.lmp.command(f"variable wd{a}{w} internal 0.0")
            parts = [f"v_wd{a}{w}" for a in "xyz"[:self.dim]] + ["NULL"] * (3 - self.dim)
            move = "move " + " ".join(parts)
        # a resumed run defines its regions anew (LAMMPS 2025.7 fails to re-create a wall
        # fix on a region read from a restart file); the fix keeps its ID and so its
        # contact history
        rid = f"rw{w}s{self.step_count}"
        self.lmp.command(f"region {rid} plane {_f(p[0])} {_f(p[1])} {_f(p[2])} {_f(nrm[0])} "
                         f"{_f(nrm[1])} {_f(nrm[2])} side in {move} units box")
        fr = float(self.walls.friction[w])
        self.lmp.command(f"fix {WALL_FIX.format(w)} all wall/gran/region granular "
                         f"{law_args(self.params, fr, self.single_mu)} region {rid} contacts")

    # ------------------------------------------------------------------ rank-local data
    def nlocal(self) -> int:
        return int(self.lmp.extract_global("nlocal"))

    def local_ids(self) -> np.ndarray:
        """0-based global ids of this rank's atoms."""
        return self.lmp.numpy.extract_atom("id")[:self.nlocal()].astype(np.int64) - 1

    def local(self) -> dict:
        """Copies of this rank's per-atom state in the project's shapes."""
        L, n, D = self.lmp, self.nlocal(), self.dim
        om = L.numpy.extract_atom("omega")[:n]
        phi = L.numpy.extract_atom("d2_phi")[:n]
        rot = (slice(2, 3) if D == 2 else slice(0, 3))
        return {"id": self.local_ids(), "x": L.numpy.extract_atom("x")[:n, :D].copy(),
                "v": L.numpy.extract_atom("v")[:n, :D].copy(),
                "omega": om[:, rot].copy(), "phi": phi[:, rot].copy(),
                "x0": L.numpy.extract_atom("d2_x0")[:n, :D].copy(),
                "radius": L.numpy.extract_atom("radius")[:n].copy(),
                "mass": L.numpy.extract_atom("rmass")[:n].copy()}

    def track(self) -> np.ndarray:
        """This rank's view of the per-atom integer `track` (0 = untracked, k + 1 = the
        k-th grain of a hook's tracked set: migrates with the atom)."""
        return self.lmp.numpy.extract_atom("i_track")[:self.nlocal()]

    def set_track(self, ids: np.ndarray) -> None:
        """Tracked set: grain ids[k] gets track k + 1, every other grain 0."""
        ids = np.asarray(ids, np.int64)
        mine = self.local_ids()
        tr = self.track()
        tr[:] = 0
        order = np.argsort(ids)
        pos = np.searchsorted(ids[order], mine)
        pos = np.minimum(pos, len(ids) - 1)
        hit = ids[order][pos] == mine if len(ids) else np.zeros(len(mine), bool)
        tr[hit] = order[pos[hit]] + 1

    def gather_tracked(self, nt: int) -> np.ndarray:
        """(nt, D) positions of the tracked grains, on every rank."""
        tr = self.track()
        sel = np.flatnonzero(tr > 0)
        x = self.lmp.numpy.extract_atom("x")[:self.nlocal(), :self.dim]
        parts = self.comm.allgather((tr[sel] - 1, x[sel].copy()))
        out = np.zeros((nt, self.dim))
        for k, xs in parts:
            out[k] = xs
        return out

    # ------------------------------------------------------------------ stepping
    def _callback(self, caller, ntimestep, nlocal, tag, x, fext):
        """fix external, every step after pair and wall forces: walls, phi, hooks."""
        try:
            fext[:] = 0.0
            setup = ntimestep == self.step_count and self._in_setup
            self._in_setup = False
            if not setup:
                self.walls.point += self.walls.velocity * self.dt
                n = self.nlocal()
                om = self.lmp.numpy.extract_atom("omega")[:n]
                self.lmp.numpy.extract_atom("d2_phi")[:n] += om * self.dt
            resumed = setup and getattr(self, "_saved_forces", False)
            if self.hooks and not resumed:   # the servo reads them; else read on demand
                self._wall_forces()
            self.cb_x = x[:, :self.dim]
            self.cb_force = fext[:, :self.dim]
            self.step_count = ntimestep if setup else ntimestep - 1
            for hook in self.hooks:
                hook(self)
            self.step_count = ntimestep
            if resumed:   # the saved step's forces, not the setup's re-evaluation
                self._restore_forces(fext)
            for w in range(self.walls.n):   # where the wall will be at the next step
                if self.moving[w]:
                    d = self.walls.point[w] + self.walls.velocity[w] * self.dt \
                        - self.wall_origin[w]
                    for a in range(self.dim):
                        self.lmp.set_internal_variable(f"wd{'xyz'[a]}{w}", float(d[a]))
        except BaseException as err:     # a ctypes callback cannot raise: stop the run
            self._error = err
            self.lmp.set_internal_variable("halt", 1)

    def _restore_forces(self, fext):
        """At the set-up of a resumed run: the forces and torques of the checkpointed step
        (a restart keeps v of the full step; the contact dashpots of that step saw the
        half-step velocity, so a re-evaluation would differ in the last bits)."""
        n = self.nlocal()
        L = self.lmp.numpy
        fext[:] = 0.0
        L.extract_atom("f")[:n] = L.extract_atom("d2_fs")[:n]
        L.extract_atom("torque")[:n] = L.extract_atom("d2_ts")[:n]
        self._saved_forces = False

    def _wall_forces(self):
        nw = self.walls.n
        if not nw:
            return
        n = self.nlocal()
        loc = np.zeros((nw, self.dim))
        for w in range(nw):
            c = self.wall_contacts(w, n)
            if c is not None:
                loc[w] = c[:, 1:1 + self.dim].sum(axis=0)
        self.walls.force[:] = -self.comm.allreduce(loc)

    def wall_contacts(self, w, n=None):
        from lammps import LMP_STYLE_ATOM, LMP_TYPE_ARRAY

        n = self.nlocal() if n is None else n
        a = self.lmp.numpy.extract_fix(WALL_FIX.format(w), LMP_STYLE_ATOM, LMP_TYPE_ARRAY)
        return None if a is None else a[:n]

    def step(self, n: int = 1) -> None:
        """Advance n steps (hooks every step); a hook's error is raised after the step it
        happened in."""
        from dem.engine import DivergenceError

        for w in range(self.walls.n):   # before a (re)start: where the walls are now
            if self.moving[w]:
                # a started run's next step moves the wall by the velocity set since
                d = self.walls.point[w] - self.wall_origin[w] \
                    + (self.walls.velocity[w] * self.dt if self._started else 0.0)
                for a in range(self.dim):
                    self.lmp.set_internal_variable(f"wd{'xyz'[a]}{w}", float(d[a]))
        self._in_setup = not self._started
        try:
            self.lmp.command(f"run {int(n)}" + (" pre no post no" if self._started else
                                                " post no"))
        except Exception as err:   # LAMMPS' own errors (lost atoms, ...)
            raise DivergenceError(self.step_count, -1, f"LAMMPS: {err}") from err
        self._started = True
        self.step_count = int(self.lmp.extract_global("ntimestep"))
        self.t = self.step_count * self.dt
        if not self.hooks:
            self._wall_forces()
        if self._error is not None:
            err, self._error = self._error, None
            self.lmp.set_internal_variable("halt", 0)
            raise err

    def close(self):
        self.lmp.close()

    # ------------------------------------------------------------------ checkpoints
    def save(self, directory) -> dict:
        """LAMMPS restart files (one per rank, `directory/lammps.restart.%`: atoms, pair
        and wall contact histories, per-atom x0, phi, track) and the Python side's state,
        returned as arrays. Collective."""
        from pathlib import Path

        d = Path(directory)
        if self.comm.rank == 0:
            d.mkdir(parents=True, exist_ok=True)
        self.comm.Barrier()
        n, L = self.nlocal(), self.lmp.numpy
        L.extract_atom("d2_fs")[:n] = L.extract_atom("f")[:n]
        L.extract_atom("d2_ts")[:n] = L.extract_atom("torque")[:n]
        self.lmp.command(f"write_restart {d / 'lammps.restart.%'}")
        # continue through the set-up a resume goes through (neighbour lists built anew,
        # the saved forces kept): the run and its resume then take the same steps
        self._saved_forces, self._started = True, False
        return {"step_count": np.array(self.step_count), "dt": np.array(self.dt),
                "skin": np.array(self.skin), "gravity": self.gravity, "n": np.array(self.n),
                "dim": np.array(self.dim), "single_mu": np.array(int(self.single_mu)),
                "wall_point": self.walls.point, "wall_normal": self.walls.normal,
                "wall_velocity": self.walls.velocity, "wall_kind": self.walls.kind,
                "wall_force": self.walls.force, "wall_friction": self.walls.friction,
                "wall_origin": self.wall_origin, "moving": np.array(self.moving, np.uint8)}

    @classmethod
    def restore(cls, directory, state: dict, params, comm=None) -> LammpsSim:
        """The run saved by `save` in `directory`, ready to continue (its next steps are
        those of the uninterrupted run: the same bits on the same number of ranks)."""
        from pathlib import Path

        from mpi4py import MPI

        from dem.walls import Walls

        sim = cls.__new__(cls)
        sim.comm = comm if comm is not None else MPI.COMM_WORLD
        a = {k: np.asarray(v) for k, v in state.items()}
        sim.n, sim.dim = int(a["n"]), int(a["dim"])
        sim.rdim = 1 if sim.dim == 2 else 3
        sim.params, sim.dt, sim.skin = params, float(a["dt"]), float(a["skin"])
        sim.single_mu = bool(int(a["single_mu"]))
        sim.gravity = a["gravity"].astype(float)
        sim.walls = Walls(point=a["wall_point"], normal=a["wall_normal"],
                          velocity=a["wall_velocity"], kind=a["wall_kind"],
                          force=a["wall_force"], friction=a["wall_friction"])
        sim.walls.normal = a["wall_normal"].astype(float)   # the saved bits
        sim.wall_origin = a["wall_origin"].astype(float)
        sim.moving = [bool(m) for m in a["moving"]]
        sim.hooks, sim.step_count = [], int(a["step_count"])
        sim.t = sim.step_count * sim.dt
        sim._error, sim._started = None, False
        sim.lmp = lammps_instance(sim.comm)
        sim.lmp.command(f"read_restart {Path(directory) / 'lammps.restart.%'}")
        # the pair style again: compute pair/local finds no pairs of a restored one (the
        # contact histories are restored all the same, by their fix IDs)
        sim.lmp.command("pair_style granular")
        sim.lmp.command(f"pair_coeff * * {law_args(params, 1.0, sim.single_mu)}")
        sim._settings()
        sim._fixes()
        sim._saved_forces = True
        return sim

    # ------------------------------------------------------------------ measures
    def pair_rows(self) -> dict:
        """This rank's open particle contacts as contact rows (dem.h5 convention): the
        force on pair[:, 0] re-evaluated by LAMMPS' pair single() at the end of the step
        (its dashpot sees the full-step velocity), the point in the middle of the overlap."""
        from lammps import LMP_SIZE_ROWS, LMP_STYLE_LOCAL, LMP_TYPE_ARRAY

        L, D = self.lmp, self.dim
        if not L.extract_compute("PL", LMP_STYLE_LOCAL, LMP_SIZE_ROWS):
            return empty_rows(D)
        pl = L.numpy.extract_compute("PL", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)
        pi = L.numpy.extract_compute("PI", LMP_STYLE_LOCAL, LMP_TYPE_ARRAY)
        pl, pi = np.atleast_2d(pl).copy(), np.atleast_2d(pi).astype(np.int64)
        n_all = self.nlocal() + int(L.extract_global("nghost"))
        tags = L.numpy.extract_atom("id", nelem=n_all).astype(np.int64)
        rad = L.numpy.extract_atom("radius", nelem=n_all)
        xa = L.numpy.extract_atom("x", nelem=n_all, dim=3)
        order = np.argsort(tags, kind="stable")
        ii = order[np.searchsorted(tags[order], pi[:, 0])]
        jj = order[np.searchsorted(tags[order], pi[:, 1])]
        dist = pl[:, 0]
        ri, rj = rad[ii], rad[jj]
        touch = dist < ri + rj
        pl, pi, ii, ri, rj, dist = pl[touch], pi[touch], ii[touch], ri[touch], rj[touch], \
            dist[touch]
        nvec = pl[:, 7:10] / dist[:, None]
        delta = ri + rj - dist
        f = pl[:, 1:4] + pl[:, 4:7]
        point = xa[ii] - (ri - 0.5 * delta)[:, None] * nvec
        ft = np.linalg.norm(pl[:, 4:7], axis=1)
        fn = np.linalg.norm(pl[:, 1:4], axis=1)
        bi = point - xa[ii]
        return {"pair": pi - 1, "force": f[:, :D], "point": point[:, :D],
                "state": self._state(ft, fn, self.params.mu),
                "kind": np.zeros(len(pi), np.uint8), "delta": delta,
                "rstar": ri * rj / (ri + rj), "rmin": np.minimum(ri, rj), "ft": ft,
                "bi": bi[:, :D], "bj": (bi + pl[:, 7:10])[:, :D]}

    def _state(self, ft, fn, mu):
        if not self.params.friction:
            return np.ones(len(ft), np.uint8)
        return np.where(ft >= mu * fn * (1.0 - 1e-9), 2, 1).astype(np.uint8)

    def wall_rows(self) -> dict:
        """This rank's wall contacts as rows (force on the particle, point on the wall)."""
        D = self.dim
        n = self.nlocal()
        ids = self.local_ids()
        x = self.lmp.numpy.extract_atom("x")[:n, :D]
        r = self.lmp.numpy.extract_atom("radius")[:n]
        out = []
        for w in range(self.walls.n):
            c = self.wall_contacts(w, n)
            if c is None:
                continue
            on = np.flatnonzero(c[:, 0] > 0)
            if not len(on):
                continue
            f = c[on, 1:1 + D]
            nrm = self.walls.normal[w]
            fn = f @ nrm
            ft = np.linalg.norm(f - fn[:, None] * nrm, axis=1)
            h = (x[on] - self.walls.point[w]) @ nrm
            out.append({"pair": np.column_stack([ids[on], np.full(len(on), -(w + 1))]),
                        "force": f.copy(), "point": c[on, 4:4 + D].copy(),
                        "state": self._state(ft, np.abs(fn),
                                             self.params.mu * self.walls.friction[w]),
                        "kind": np.ones(len(on), np.uint8), "delta": r[on] - h,
                        "rstar": r[on].copy(), "rmin": r[on].copy(), "ft": ft,
                        "bi": c[on, 4:4 + D] - x[on], "bj": np.zeros((len(on), D))})
        return concat_rows(out, D)

    def _refresh_ghosts(self):
        """Ghost atoms carry the velocities of the last communication (the half step); a
        set-up run brings them to the full step, so that LAMMPS' re-evaluation of a pair
        across ranks sees what it sees within a rank. The step's forces are kept (as at a
        resume), so the trajectory does not change."""
        n, L = self.nlocal(), self.lmp.numpy
        L.extract_atom("d2_fs")[:n] = L.extract_atom("f")[:n]
        L.extract_atom("d2_ts")[:n] = L.extract_atom("torque")[:n]
        self._saved_forces, self._started = True, False
        self.step(0)

    def rows(self) -> dict:
        """This rank's pair and wall rows of the current step (computed once per step)."""
        if getattr(self, "_rows_step", None) != self.step_count:
            if self.comm.size > 1 and self._started:
                self._refresh_ghosts()
            self._last_rows = concat_rows([self.pair_rows(), self.wall_rows()], self.dim)
            self._rows_step = self.step_count
        return self._last_rows

    def contacts(self) -> dict:
        """This rank's pair and wall rows (pair, force, point, state, kind)."""
        rows = self.rows()
        return {k: rows[k] for k in ("pair", "force", "point", "state", "kind")}

    def energies(self, rows: dict | None = None) -> dict:
        """Global kinetic and elastic energy (Hertz + tangential springs of the rows);
        the dissipated work is not available from LAMMPS (NaN)."""
        loc = self.local()
        I = 0.4 * loc["mass"] * loc["radius"] ** 2
        ke = 0.5 * float(np.sum(loc["mass"][:, None] * loc["v"] ** 2)) \
            + 0.5 * float(np.sum(I[:, None] * loc["omega"] ** 2))
        rows = self.rows() if rows is None else rows
        E_n, E_t = self.params.E_n, self.params.E_t
        d = np.maximum(rows["delta"], 0.0)
        el = float(np.sum(8.0 / 15.0 * E_n * np.sqrt(rows["rstar"] * d) * d * d))
        if self.params.friction and E_t > 0:
            el += float(np.sum(0.5 * rows["ft"] ** 2 / E_t))
        ke, el = self.comm.allreduce(np.array([ke, el]))
        return {"kinetic": float(ke), "elastic": float(el), "dissipated_friction": math.nan,
                "dissipated_damping": math.nan}

    def n_pair_contacts(self, rows: dict | None = None) -> int:
        rows = self.rows() if rows is None else rows
        return int(self.comm.allreduce(int(np.sum(rows["kind"] == 0))))

    def coordination(self, rows: dict | None = None) -> float:
        return 2.0 * self.n_pair_contacts(rows) / self.n

    def check_state(self) -> None:
        """DivergenceError on non-finite state, a particle moving more than half its radius
        per step, or an overlap above half the smaller radius (of the last rows)."""
        from dem.engine import DivergenceError

        loc = self.local()
        bad = ~np.all(np.isfinite(np.hstack([loc["x"], loc["v"], loc["omega"]])), axis=1)
        travel = np.linalg.norm(loc["v"], axis=1) * self.dt / loc["radius"]
        k_travel = int(np.argmax(travel)) if len(travel) else -1
        worst = (float(travel[k_travel]) if k_travel >= 0 else 0.0,
                 int(loc["id"][k_travel]) if k_travel >= 0 else -1)
        rows = self.rows()
        ov = 0.0
        if len(rows["delta"]):
            ov = float(np.max(rows["delta"] / rows["rmin"]))
        nbad = self.comm.allreduce(int(bad.sum()))
        if nbad:
            raise DivergenceError(self.step_count, -1, f"non-finite state of {nbad} particles")
        t_max = self.comm.allreduce(worst, op=_max_op())
        if t_max[0] > 0.5:
            raise DivergenceError(self.step_count, t_max[1], f"kinetic-energy blow-up: the "
                                  f"particle moves {t_max[0]:.3g} radii per step")
        if self.comm.allreduce(ov, op=_max_op()) > 0.5:
            raise DivergenceError(self.step_count, -1, "overlap > 0.5 x the smaller radius "
                                  "(time step too large or load too high)")


def _f(v) -> str:
    """A float as LAMMPS reads it back exactly (shortest round-trip repr)."""
    return repr(float(v))


def _max_op():
    from mpi4py import MPI

    return MPI.MAX


def empty_rows(dim: int) -> dict:
    return {"pair": np.zeros((0, 2), np.int64), "force": np.zeros((0, dim)),
            "point": np.zeros((0, dim)), "state": np.zeros(0, np.uint8),
            "kind": np.zeros(0, np.uint8), "delta": np.zeros(0), "rstar": np.zeros(0),
            "rmin": np.zeros(0), "ft": np.zeros(0), "bi": np.zeros((0, dim)),
            "bj": np.zeros((0, dim))}


def concat_rows(parts: list[dict], dim: int) -> dict:
    parts = [p for p in parts if len(p["pair"])]
    if not parts:
        return empty_rows(dim)
    keys = set.intersection(*(set(p) for p in parts))
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k in keys}
