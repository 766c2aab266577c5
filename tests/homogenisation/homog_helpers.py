"""Synthetic packings and a contract-conforming dem.h5 writer for the homogenisation tests.

Independent of `dem`: the files follow docs/design.md §4 only (format_version dem-1.0, as dem/output.py writes).
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
from scipy.spatial import cKDTree


# ---------------------------------------------------------------- packings
def hex_lattice(nx, ny, D=1.0):
    """Monodisperse hexagonal lattice (touching, spacing D), centred on the origin."""
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    x = np.stack([(i + 0.5 * (j % 2)) * D, j * D * np.sqrt(3) / 2], -1).reshape(-1, 2)
    x -= x.mean(0)
    return x, np.full(x.shape[0], 0.5 * D)


def fcc_lattice(n, D=1.0):
    """Monodisperse FCC lattice (nearest-neighbour distance D) in an n^3 block of cells."""
    a = D * np.sqrt(2.0)
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 1, 3)
    x = ((g + base[None]) * a).reshape(-1, 3)
    x -= x.mean(0)
    return x, np.full(x.shape[0], 0.5 * D)


def random_packing(n, dim, seed=0, ratio=2.0, fraction=None, iters=400):
    """Dense random polydisperse discs/spheres (radii uniform in [1, ratio] x r_min, mean
    diameter 1) in a box centred on the origin: random centres at the target solid
    fraction, then overlap removal (each overlapping pair pushed apart by half its overlap,
    centres clamped to the box) until overlaps are < 1e-3 mean diameters."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(1.0, ratio, n)
    r *= 0.5 / r.mean()
    fraction = fraction or (0.80 if dim == 2 else 0.56)
    vol = (np.pi * r ** 2).sum() if dim == 2 else (4 / 3 * np.pi * r ** 3).sum()
    box = (vol / fraction) ** (1.0 / dim)
    x = rng.uniform(0, box, (n, dim))
    for _ in range(iters):
        x = np.clip(x, r[:, None], box - r[:, None])
        pairs = cKDTree(x).query_pairs(2 * r.max(), output_type="ndarray")
        a, b = pairs[:, 0], pairs[:, 1]
        e = x[a] - x[b]
        L = np.linalg.norm(e, axis=1)
        ov = r[a] + r[b] - L
        hit = ov > 0
        if not hit.any() or ov.max() < 1e-3:
            break
        push = (0.5 * ov[hit] / np.maximum(L[hit], 1e-12))[:, None] * e[hit]
        dx = np.zeros_like(x)
        np.add.at(dx, a[hit], push)
        np.add.at(dx, b[hit], -push)
        x += dx
    x = np.clip(x, r[:, None], box - r[:, None])
    return x - box / 2, r


def periodic_random_packing(n, dim, seed=0, ratio=2.0, fraction=0.5, iters=400):
    """random_packing in a periodic box [0, L)^dim (overlaps removed between nearest
    images): returns (x, radius, L)."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(1.0, ratio, n)
    r *= 0.5 / r.mean()
    vol = (np.pi * r ** 2).sum() if dim == 2 else (4 / 3 * np.pi * r ** 3).sum()
    L = (vol / fraction) ** (1.0 / dim)
    x = rng.uniform(0, L, (n, dim))
    for _ in range(iters):
        x = np.mod(x, L)
        pairs = cKDTree(x, boxsize=L).query_pairs(2 * r.max(), output_type="ndarray")
        a, b = pairs[:, 0], pairs[:, 1]
        e = x[a] - x[b]
        e -= L * np.rint(e / L)
        dist = np.linalg.norm(e, axis=1)
        ov = r[a] + r[b] - dist
        hit = ov > 0
        if not hit.any() or ov.max() < 1e-3:
            break
        push = (0.5 * ov[hit] / np.maximum(dist[hit], 1e-12))[:, None] * e[hit]
        dx = np.zeros_like(x)
        np.add.at(dx, a[hit], push)
        np.add.at(dx, b[hit], -push)
        x += dx
    return np.mod(x, L), r, L


# (particles, solid fraction, simulated time) of periodic_dem_h5 in test_homog_periodic and
# benchmarks/homog_rev_accuracy: a box of ~27 (2-d) / ~13 (3-d) mean diameters, wider than
# twice the REV radius of 6 diameters; jammed (above random close packing), so that the
# relaxed contacts carry a pressure
PERIODIC_CASES = {2: (800, 0.86, 6e-3), 3: (2600, 0.66, 6e-3)}


def periodic_dem_h5(dim, out, n, fraction, duration, seed=11):
    """An equilibrated periodic packing from the DEM: periodic_random_packing (size ratio
    1.5, mean diameter 1 mm) relaxed by a periodic file scene run through `python -m dem`
    (paper law, Table-1 springs, a dashpot at ~0.3 of critical, mu = 0.3) for `duration`
    seconds. Returns (path of dem.h5, the CompletedProcess)."""
    import os
    import subprocess
    import sys

    # above jamming the overlaps cannot vanish: a few sweeps, the DEM relaxes the rest
    x, r, L = periodic_random_packing(n, dim, seed=seed, ratio=1.5, fraction=fraction,
                                      iters=60)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    np.savetxt(out / "grains.csv", np.column_stack([x, r]), delimiter=",",
               header=",".join([*"xyz"[:dim], "radius"]), comments="")
    (out / "scene.toml").write_text(f"""scene = "file"
dim = {dim}
[material]
E_n = 1.0e4
E_t = 1.0e2
D_n = 5.0e-4
mu0 = 0.3
mu = 0.3
[file]
particles = "grains.csv"
duration = {duration}
n_frames = 1
periodic = [{", ".join(["true"] * dim)}]
box_lo = [{", ".join(["0.0"] * dim)}]
box_hi = [{", ".join([repr(float(L))] * dim)}]
""")
    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, PYTHONPATH=str(root), NUMBA_NUM_THREADS="1")
    res = subprocess.run([sys.executable, "-m", "dem", "run", str(out / "scene.toml"),
                          "--out", str(out / "run"), "--no-progress"], capture_output=True,
                         text=True, env=env, cwd=root, timeout=3600)
    return out / "run" / "dem.h5", res


def near_contacts(x, radius, gap=0.05):
    """Particle 'contacts' for the synthetic packings: pairs whose surfaces are closer than
    `gap` x mean diameter; the contact point halfway across the gap."""
    pairs = cKDTree(x).query_pairs(2 * radius.max() + gap * 2 * radius.mean(),
                                   output_type="ndarray")
    a, b = pairs[:, 0], pairs[:, 1]
    dist = np.linalg.norm(x[a] - x[b], axis=1)
    keep = dist - radius[a] - radius[b] < gap * 2 * radius.mean()
    a, b = a[keep], b[keep]
    return np.stack([a, b], 1)


def contact_points(x, radius, pair):
    a, b = pair[:, 0], pair[:, 1]
    e = x[b] - x[a]
    L = np.linalg.norm(e, axis=1, keepdims=True)
    s = (L[:, 0] - radius[a] - radius[b]) / 2 + radius[a]   # middle of gap / overlap
    return x[a] + e / L * s[:, None]


def wall_rows(x, radius, margin=0.6):
    """Rigid walls around the packing's bounding box: one row (kind 1) for each particle
    within `margin` mean diameters of a face; returns (pair, point) with wall ids -1-face."""
    D = x.shape[1]
    lo, hi = (x - radius[:, None]).min(0), (x + radius[:, None]).max(0)
    pairs, pts = [], []
    for k in range(D):
        for side, plane in ((0, lo[k]), (1, hi[k])):
            gapd = (x[:, k] - radius - plane) if side == 0 else (plane - x[:, k] - radius)
            ids = np.nonzero(np.abs(gapd) < margin * 2 * radius.mean())[0]
            for i in ids:
                p = x[i].copy()
                p[k] = plane
                pairs.append((i, -1 - (2 * k + side)))
                pts.append(p)
    return np.asarray(pairs, np.int64).reshape(-1, 2), np.asarray(pts).reshape(-1, D)


def equilibrium_forces(x, pair, point, f_guess, central=False, axes=None):
    """Contact forces closest to `f_guess` (C x D) that put every particle in force and
    moment equilibrium (minimum-norm correction through the equilibrium matrix).

    central=True: forces along `axes` (C x D unit vectors, default the branch or the
    centre-to-point direction) only, so every l_c x f_c vanishes."""
    N, D = x.shape
    C = pair.shape[0]
    P = 1 if D == 2 else 3
    neq = N * (D + P)
    a, b = pair[:, 0], pair[:, 1]
    if central:
        if axes is None:
            axes = np.where((b >= 0)[:, None], x[np.maximum(b, 0)] - x[a], point - x[a])
            axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
        nun = C
    else:
        nun = C * D
    A = np.zeros((neq, nun))
    ends = [(a, 1.0, point - x[a], np.ones(C, bool))]
    has_b = b >= 0
    ends.append((np.where(has_b, b, 0), -1.0, point - x[np.maximum(b, 0)], has_b))
    for owner, sign, lvec, use in ends:
        cs = np.nonzero(use)[0]
        dirs = [axes[cs]] if central else [np.tile(np.eye(D)[q], (cs.size, 1))
                                           for q in range(D)]
        for q, dv in enumerate(dirs):
            cols = cs if central else cs * D + q
            fvec = sign * dv
            for k in range(D):
                np.add.at(A, (owner[cs] * (D + P) + k, cols), fvec[:, k])
            mom = (lvec[cs, 0] * fvec[:, 1] - lvec[cs, 1] * fvec[:, 0])[:, None] if D == 2 \
                else np.cross(lvec[cs], fvec)
            for k in range(P):
                np.add.at(A, (owner[cs] * (D + P) + D + k, cols), mom[:, k])
    if central:
        g = np.einsum("cd,cd->c", f_guess, axes)
    else:
        g = f_guess.reshape(-1)
    # minimum-norm correction delta = A^T y, (A A^T + eps I) y = A g; eps (1e-13 of the
    # mean diagonal) only regularises equations without unknowns; residual ~ eps |y|
    from scipy.linalg import cho_factor, cho_solve
    AAT = A @ A.T
    eps = 1e-13 * max(np.trace(AAT) / AAT.shape[0], 1e-300)
    y = cho_solve(cho_factor(AAT + eps * np.eye(AAT.shape[0])), A @ g)
    delta = A.T @ y
    sol = g - delta
    return (sol[:, None] * axes) if central else sol.reshape(C, D)


def uniform_stress_forces(x, pair, sigma, cell_volume):
    """Central contact forces of a lattice carrying the uniform stress sigma (tension
    positive): sum over the lattice directions of f_k (x) b_k = sigma V_cell, with f on
    pair[:, 0] and b = x_b - x_a; solved for the scalar tensions along the directions."""
    a, b = pair[:, 0], pair[:, 1]
    br = x[b] - x[a]
    L = np.linalg.norm(br, axis=1)
    e = br / L[:, None]
    # lattice directions up to sign
    first = np.argmax(np.abs(e) > 1e-9, axis=1)
    flip = e[np.arange(len(e)), first] < 0
    key = np.round(np.where(flip[:, None], -e, e) * 1e6).astype(np.int64)
    dirs, first_of, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    dvec = np.where(flip[first_of, None], -e[first_of], e[first_of])   # exact directions
    Lm = L[first_of]
    # force on a (from b) is -t e for tension t along the direction; f (x) b = -t L e (x) e
    D = x.shape[1]
    E = np.stack([np.outer(v, v).reshape(-1) * Ld for v, Ld in zip(dvec, Lm, strict=True)], 1)
    t = np.linalg.lstsq(-E, np.asarray(sigma).reshape(-1) * cell_volume, rcond=None)[0]
    return -t[inv][:, None] * e.reshape(-1, D), dvec, t


# ---------------------------------------------------------------- dem.h5 writer
def frame_dict(x, phi, pair, force, point, kind, t=0.0, axial_strain=0.0, dissipation=None):
    return dict(x=np.asarray(x, float), phi=np.asarray(phi, float), pair=np.asarray(pair),
                force=np.asarray(force, float), point=np.asarray(point, float),
                kind=np.asarray(kind, np.uint8), t=t, axial_strain=axial_strain,
                dissipation=None if dissipation is None else np.asarray(dissipation, float))


def write_dem_h5(path, radius, frames, dim, thickness=None, group=None, x0=None,
                 format_version="dem-1.0", seed=0):
    """A dem.h5 after docs/design.md §4 (only what the contract names)."""
    path = Path(path)
    N = radius.size
    with h5py.File(path, "w") as f:
        f.attrs.update(format_version=format_version, units="mm-N-s-t", dim=dim,
                       config=json.dumps({"synthetic": True}), seed=seed,
                       code_version="tests", created="2026-01-01T00:00:00")
        if dim == 2:
            f.attrs["thickness"] = float(thickness if thickness else 2 * radius.mean())
        p = f.create_group("particles")
        vol = (4 / 3) * np.pi * radius ** 3
        p["radius"] = radius
        p["mass"] = 2.65e-9 * vol
        p["inertia"] = 0.4 * p["mass"][...] * radius ** 2
        p["group"] = np.zeros(N, np.uint8) if group is None else group.astype(np.uint8)
        p["x0"] = frames[0]["x"] if x0 is None else x0
        for k, fr in enumerate(frames):
            g = f.create_group(f"frames/{k:06d}")
            g.attrs.update(t=fr["t"], step=k, axial_strain=fr["axial_strain"])
            C = len(fr["kind"])
            g["x"] = fr["x"]
            g["u"] = fr["x"] - p["x0"][...]
            g["phi"] = fr["phi"].reshape(N, 1 if dim == 2 else 3)
            g["v"] = np.zeros((N, dim))
            g["omega"] = np.zeros((N, 1 if dim == 2 else 3))
            g["pair"] = fr["pair"].reshape(C, 2)
            g["force"] = fr["force"].reshape(C, dim)
            g["point"] = fr["point"].reshape(C, dim)
            g["state"] = np.ones(C, np.uint8)
            g["dissipation"] = (np.zeros(C) if fr.get("dissipation") is None
                                else fr["dissipation"])
            g["kind"] = fr["kind"]
        w = f.create_group("walls")
        w["id"] = -1 - np.arange(2 * dim)
        w["kind"] = np.array([b"wall"] * (2 * dim))
    return path


def packing_with_walls(n, dim, seed=0, ratio=2.0, gap=0.05):
    """Random packing + near contacts + wall rows: (x, radius, pair, point, kind)."""
    x, r = random_packing(n, dim, seed=seed, ratio=ratio)
    pp = near_contacts(x, r, gap)
    wp, wpt = wall_rows(x, r)
    pair = np.concatenate([pp, wp])
    point = np.concatenate([contact_points(x, r, pp), wpt])
    kind = np.concatenate([np.zeros(len(pp), np.uint8), np.ones(len(wp), np.uint8)])
    return x, r, pair, point, kind


def membrane_rows(x, radius, side_frac=0.08):
    """A membrane chain on the left side (kind 2 links between height-ordered neighbours)
    and a pressure load row (kind 3, at the centre) on each chain particle."""
    xmin = x[:, 0].min()
    chain = np.nonzero(x[:, 0] < xmin + side_frac * (np.ptp(x[:, 0])))[0]
    chain = chain[np.argsort(x[chain, 1])]
    links = np.stack([chain[:-1], chain[1:]], 1)
    lpts = 0.5 * (x[links[:, 0]] + x[links[:, 1]])
    pres = np.stack([chain, np.full(chain.size, -99)], 1)
    pair = np.concatenate([links, pres])
    point = np.concatenate([lpts, x[chain]])
    kind = np.concatenate([np.full(len(links), 2, np.uint8), np.full(chain.size, 3, np.uint8)])
    return pair, point, kind, chain


def equilibrated_frame(n, dim, seed=0, central=False, membrane=False, ratio=2.0):
    """A random polydisperse packing with walls (and optionally a membrane) carrying
    statically admissible forces around a compressive mean state: (x, r, pair, point,
    kind, force)."""
    x, r, pair, point, kind = packing_with_walls(n, dim, seed=seed, ratio=ratio)
    if membrane:
        mp, mpt, mk, _ = membrane_rows(x, r)
        pair, point, kind = (np.concatenate([pair, mp]), np.concatenate([point, mpt]),
                             np.concatenate([kind, mk]))
    rng = np.random.default_rng(seed + 1)
    a, b = pair[:, 0], pair[:, 1]
    e = np.where((b >= 0)[:, None], x[a] - x[np.maximum(b, 0)], x[a] - point)
    e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-12)
    guess = e * rng.uniform(0.5, 1.5, (len(pair), 1)) + 0.3 * rng.normal(size=e.shape)
    if membrane:  # pressure rows act at the centre: only their force matters
        guess[kind == 3] = 0.0
    axes = None
    if central:
        axes = np.where((kind == 3)[:, None], np.eye(dim)[0], e)
    f = equilibrium_forces(x, pair, point, guess, central=central, axes=axes)
    return x, r, pair, point, kind, f
