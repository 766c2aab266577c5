"""Initial packings of the biaxial specimen (docs/design.md §3 'Packings', paper §2.2).

- monodisperse lattices: hexagonal in 2-d (rows along e1, 60° contact directions: the
  packing that gives the paper's 60° bands), FCC (ABC) or HCP (AB) stacks of such layers
  along e3 in 3-d, so that every e3-layer is the same hexagonal arrangement;
- polydisperse: a constructive inflation after Ergenzinger, Seifried & Eberhard (2011):
  grains drawn from a size distribution are placed at random with shrunken radii inside
  rigid walls, then grow by r_i <- r_i [1 + g max(0, c* - c_i)/c*] (own coordination c_i,
  target c*), each growth step followed by a frictionless relaxation, until the mean
  coordination reaches c* (and the packing carries a stress of order p). Poorly connected
  grains grow more, which skews the size distribution: paper Fig. 2's before/after.

Lattices touch the walls at y = 0 (bottom platen), x = 0 (left) and, in 3-d, z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SQ3 = np.sqrt(3.0)


@dataclass
class Packing:
    x: np.ndarray          # (N, D) centres
    radius: np.ndarray     # (N,)
    box: np.ndarray        # (D,) extent: the walls lie at 0 and box[k]
    info: dict = field(default_factory=dict)   # e.g. radii before inflation, cycles

    @property
    def dim(self) -> int:
        return self.x.shape[1]


def hexagonal_lattice(nx: int, ny: int, d: float) -> Packing:
    """Rows of nx touching discs along e1, odd rows shifted by d/2; row spacing d sqrt(3)/2.

    The specimen is W = (nx + 1/2) d wide and H = d + (ny - 1) d sqrt(3)/2 high, so the first
    and the last row touch the platens and both sides zigzag the same way.
    """
    r = 0.5 * d
    j, i = np.divmod(np.arange(nx * ny), nx)
    x = np.column_stack([r + i * d + 0.5 * d * (j % 2), r + j * d * SQ3 / 2]).astype(float)
    box = np.array([(nx + 0.5) * d, d + (ny - 1) * d * SQ3 / 2])
    return Packing(x, np.full(nx * ny, r), box, {"kind": "hexagonal"})


def stacked_lattice(nx: int, ny: int, nz: int, d: float, stacking: str = "fcc") -> Packing:
    """Hexagonal layers (as `hexagonal_lattice`) stacked along e3 at spacing d sqrt(2/3).

    fcc: ABC stacking, hcp: AB. Layer offsets in the e1-e2 plane: A (0, 0), B (d/2, d/(2
    sqrt 3)), C (0, d/sqrt 3), the hollows of the layer below, so each grain touches 3
    grains of each neighbouring layer (12 neighbours in the bulk).
    """
    if stacking not in ("fcc", "hcp"):
        raise ValueError(f"stacking must be 'fcc' or 'hcp', not {stacking!r}")
    layer = hexagonal_lattice(nx, ny, d)
    offsets = {0: (0.0, 0.0), 1: (0.5 * d, d / (2 * SQ3)), 2: (0.0, d / SQ3)}
    seq = [0, 1, 2] if stacking == "fcc" else [0, 1]
    xs = []
    for k in range(nz):
        ox, oy = offsets[seq[k % len(seq)]]
        z = 0.5 * d + k * d * np.sqrt(2.0 / 3.0)
        xs.append(np.column_stack([layer.x[:, 0] + ox, layer.x[:, 1] + oy,
                                   np.full(layer.x.shape[0], z)]))
    x = np.vstack(xs)
    box = np.array([layer.box[0] + 0.5 * d, x[:, 1].max() + 0.5 * d,
                    d + (nz - 1) * d * np.sqrt(2.0 / 3.0)])
    return Packing(x, np.full(x.shape[0], 0.5 * d), box, {"kind": stacking})


def jitter_radii(radius: np.ndarray, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """Shrink radii by a random fraction in [0, amplitude): breaks the lattice's symmetry
    without creating overlaps (the lattice stays at contact or opens slightly)."""
    if amplitude <= 0:
        return radius.copy()
    return radius * (1.0 - amplitude * rng.random(radius.size))


def draw_diameters(n: int, d_min: float, d_max: float, rng: np.random.Generator) -> np.ndarray:
    """Diameters uniform in [d_min, d_max] (a linear grading curve by number)."""
    return d_min + (d_max - d_min) * rng.random(n)


def random_placement(radius: np.ndarray, box: np.ndarray, rng: np.random.Generator,
                     max_tries: int = 2000) -> np.ndarray:
    """Random sequential placement without overlap inside [0, box], largest grains first."""
    dim = box.size
    order = np.argsort(-radius)
    x = np.zeros((radius.size, dim))
    cell = 2.0 * radius.max()
    ncell = np.maximum((box / cell).astype(int), 1)
    grid: dict[tuple, list[int]] = {}
    for idx in order:
        r = radius[idx]
        for _ in range(max_tries):
            p = r + (box - 2 * r) * rng.random(dim)
            c = tuple(np.minimum((p / cell).astype(int), ncell - 1))
            ok = True
            for off in np.ndindex(*(3,) * dim):
                key = tuple(ci + o - 1 for ci, o in zip(c, off, strict=True))
                for j in grid.get(key, ()):
                    if np.sum((x[j] - p) ** 2) < (r + radius[j]) ** 2:
                        ok = False
                        break
                if not ok:
                    break
            if ok:
                x[idx] = p
                grid.setdefault(c, []).append(idx)
                break
        else:
            raise RuntimeError("random placement failed: lower packing.initial_scale")
    return x


def inflation_growth(radius: np.ndarray, coordination: np.ndarray, target: float,
                     rate: float) -> np.ndarray:
    """r_i <- r_i [1 + g max(0, c* - c_i)/c*] (Ergenzinger et al. 2011 type rule)."""
    return radius * (1.0 + rate * np.maximum(0.0, target - coordination) / target)


def particle_coordination(pair: np.ndarray, n: int) -> np.ndarray:
    """Contacts per particle from a (C, 2) pair list (walls, i.e. negative ids, excluded)."""
    pair = np.asarray(pair, dtype=np.int64).reshape(-1, 2)
    pp = pair[pair[:, 1] >= 0]
    return (np.bincount(pp[:, 0], minlength=n) + np.bincount(pp[:, 1], minlength=n)).astype(float)


def box_walls_arrays(box: np.ndarray):
    """Points and inward normals of the 2D rigid walls of [0, box] (order: -x, +x, -y, +y, ...)."""
    dim = box.size
    pts, nrm = [], []
    for k in range(dim):
        lo = np.zeros(dim)
        hi = np.zeros(dim)
        hi[k] = box[k]
        e = np.zeros(dim)
        e[k] = 1.0
        pts += [lo, hi]
        nrm += [e, -e]
    return np.array(pts), np.array(nrm)


def inflate(n: int, box: np.ndarray, d_min: float, d_max: float, target: float, *,
            rate: float, initial_scale: float, max_cycles: int, balance_tol: float,
            params, density: float, pressure: float, thickness: float | None,
            rng: np.random.Generator, progress=None, max_relax_steps: int = 4000,
            on_cycle=None, state: dict | None = None) -> Packing:
    """Constructive inflation in the rigid box [0, box] (frictionless relaxation per cycle).

    Stops when the mean coordination (pairs) reaches `target` and the mean wall stress
    reaches the confining pressure, or after `max_cycles` (info says what was reached). Returns the packing with
    info['d_initial'] (drawn diameters) and info['d_final'].

    on_cycle(step, state) is called after each growth cycle (a checkpoint may be taken
    there); `state()` returns what `state=` needs to continue to the same bits: the
    simulation's state_dict, the cycle, the drawn and placed diameters.
    """
    from dem.contact_laws import ContactParams
    from dem.engine import Simulation
    from dem.particles import Particles
    from dem.walls import Walls

    dim = box.size
    frictionless = ContactParams(E_n=params.E_n, E_t=params.E_t, D_n=params.D_n, mu0=0.0,
                                 mu=0.0)
    if state is None:
        d0 = draw_diameters(n, d_min, d_max, rng)
        # shrink to a loose density so random placement succeeds, then scale by
        # initial_scale
        vol_box = float(np.prod(box))
        solid = np.sum(np.pi / 4 * d0**2) if dim == 2 else np.sum(np.pi / 6 * d0**3)
        dense = 0.80 if dim == 2 else 0.60
        s_fill = (dense * vol_box / solid) ** (1.0 / dim)   # size that would just fill the box
        radius = 0.5 * d0 * s_fill * initial_scale
        x = random_placement(radius, box, rng)
        pts, nrm = box_walls_arrays(box)
        walls = Walls.planes(pts, nrm)
        parts = Particles.spheres(x, radius, density)
        sim = Simulation(parts, walls, frictionless, dt_check=True)
        first, mean_c, sigma = 1, 0.0, 0.0
    else:
        d0, radius = np.asarray(state["d_drawn"]), 0.5 * np.asarray(state["d_placed"])
        sim = Simulation.from_state_dict(state["sim"], frictionless)
        first, mean_c, sigma = state["cycle"] + 1, state["coordination"], state["wall_stress"]
    h = thickness
    d_mean = float(2 * radius.mean() / initial_scale)
    f_p = pressure * d_mean * (h if dim == 2 else d_mean)
    ratio_p = (3 * f_p / (4 * params.E_n * np.sqrt(0.25 * d_mean))) ** (2 / 3) / (0.5 * d_mean)
    cycles = first - 1
    for cycles in range(first, max_cycles + 1):
        relax(sim, balance_tol, max_relax_steps)
        con = sim.contacts()
        c_i = particle_coordination(con["pair"], n)
        mean_c = float(c_i.mean())          # pairs only, the engine's coordination
        # a grain pressed against a wall is held: its wall contacts count for its growth
        c_i += np.bincount(con["pair"][con["pair"][:, 1] < 0, 0], minlength=n)
        sigma = mean_wall_stress(sim.walls.force, box, sim.walls.point, h)
        if progress is not None:
            progress.update(cycles, coordination=mean_c, stress=sigma)
        if mean_c >= target and sigma >= pressure:
            break
        r_old = sim.particles.radius
        # once a skeleton forms, the growth per cycle is a quarter of the overlap a contact
        # carries at p (delta_p / r, a few %), less as the stress approaches p: no overshoot
        if mean_c < 1.0 and sigma < 0.02 * pressure:
            cap = rate
        else:
            cap = max(0.25 * ratio_p * (1.0 - sigma / pressure), 0.02 * ratio_p)
        if mean_c >= target:   # connected enough: grow uniformly to the target stress
            r_new = r_old * (1.0 + cap)
        else:                  # eq.-type rule: poorly connected grains grow
            r_new = r_old * np.minimum(inflation_growth(r_old, c_i, target, rate) / r_old,
                                       1.0 + cap)
            if sigma > pressure:   # ... while all shrink alike to hold the stress near p
                r_new *= 1.0 - min(0.25 * ratio_p * (sigma / pressure - 1.0), 0.5 * ratio_p)
        set_radii(sim, r_new, density)
        if on_cycle is not None:
            on_cycle(sim.step_count, lambda c=cycles, m=mean_c, s=sigma: {
                "sim": sim.state_dict(), "cycle": c, "coordination": m, "wall_stress": s,
                "d_drawn": d0, "d_placed": 2 * radius})
    final = sim.particles
    info = {"kind": "inflation", "d_drawn": d0, "d_placed": 2 * radius,
            "d_final": 2 * final.radius.copy(),
            "cycles": cycles, "coordination": mean_c, "wall_stress": sigma}
    return Packing(final.x.copy(), final.radius.copy(), box.copy(), info)


def set_radii(sim, radius: np.ndarray, density: float) -> None:
    """Grow the grains in place (mass and inertia follow) and let the engine re-check dt."""
    p = sim.particles
    p.radius[:] = radius
    vol = (4.0 / 3.0) * np.pi * radius**3
    p.mass[:] = density * vol
    p.inertia[:] = 0.4 * p.mass * radius**2
    sim.invalidate()


def relax(sim, balance_tol: float, max_steps: int, chunk: int = 100) -> float:
    """Step until the unbalanced-force ratio mean|F_i| / mean|f_c| < balance_tol."""
    ratio = np.inf
    for _ in range(max(1, max_steps // chunk)):
        sim.step(chunk)
        ratio = unbalanced_force_ratio(sim)
        if ratio < balance_tol:
            break
    return ratio


def unbalanced_force_ratio(sim) -> float:
    con = sim.contacts()
    f = con["force"]
    if f.shape[0] == 0:
        return 0.0
    mean_fc = np.linalg.norm(f, axis=1).mean()
    if mean_fc == 0.0:
        return 0.0
    return float(np.linalg.norm(sim.force, axis=1).mean() / mean_fc)


def mean_wall_stress(wall_force: np.ndarray, box: np.ndarray, wall_point: np.ndarray,
                     thickness: float | None) -> float:
    """Mean normal stress on the box walls (force / area; 2-d areas per thickness h)."""
    dim = box.size
    ext = np.abs(wall_point[1::2] - wall_point[0::2]).max(axis=1)   # current box extent
    s = 0.0
    for k in range(dim):
        area = np.prod(np.delete(ext, k)) * (thickness if dim == 2 else 1.0)
        fn = 0.5 * (abs(wall_force[2 * k, k]) + abs(wall_force[2 * k + 1, k]))
        s += fn / area
    return s / dim
