"""Synthetic homog.h5 / fem.h5 files with a known straight shear band, written to the
contracts (docs/design.md §4, docs/file-formats.md 'fem.h5'), and the analytic fields behind them.

The band: centre line through `centre` at `angle_deg` (counter-clockwise from +x), normal
distance d = (x − c)·n, profile g(d) = exp(−d²/2σ²) with σ = width/(2√(2 ln 2)) (so `width`
is the FWHM). Kinematics: slip along the band u = Γ σ√(π/2) erf(d/(σ√2)) t (shear strain
Γ g(d) across the band) plus a homogeneous part, the rotation φ = Φ g(d). Strains
ε_ij = u_i,j + e_ij3 φ, curvature κ = ∇φ, stresses from isotropic micropolar elasticity
T = λ tr ε I + 2μ sym ε + 2μc skw ε, m = B κ, plastic strain ε_p = P g(d).
"""

from __future__ import annotations

import math

import h5py
import numpy as np
from scipy.special import erf

from common.h5meta import standard_attrs

FWHM_PER_SIGMA = 2.0 * math.sqrt(2.0 * math.log(2.0))
LAME = {"lam": 100.0, "mu": 80.0, "mu_c": 20.0, "B": 5.0}


def band_fields(points, angle_deg=60.0, centre=(20.0, 40.0), width=4.0, Gamma=0.05, Phi=0.02,
                P=0.1, E0=((-0.001, 0.0), (0.0, -0.004)), noise=0.0, rng=None):
    """Analytic fields at `points` (P, 2) as the contracts store them."""
    x = np.asarray(points, float)
    th = math.radians(angle_deg)
    t = np.array([math.cos(th), math.sin(th)])
    n = np.array([t[1], -t[0]])
    sig = width / FWHM_PER_SIGMA
    d = (x - np.asarray(centre)) @ n
    g = np.exp(-0.5 * d**2 / sig**2)
    E0 = np.asarray(E0, float)
    u = x @ E0.T + np.outer(Gamma * sig * math.sqrt(math.pi / 2) * erf(d / (sig * math.sqrt(2))), t)
    gradu = np.broadcast_to(E0, (len(x), 2, 2)).copy()
    gradu += Gamma * g[:, None, None] * np.einsum("i,j->ij", t, n)[None]
    phi = Phi * g
    if noise:
        rng = rng or np.random.default_rng(0)
        phi = phi + noise * Phi * rng.standard_normal(len(x))
    kappa = (Phi * g * (-d / sig**2))[:, None] * n[None, :]
    eps = gradu.copy()
    eps[:, 0, 1] += phi        # e_123 = +1
    eps[:, 1, 0] -= phi        # e_213 = −1
    T = micropolar_stress(eps)
    return {"u": u, "phi": phi, "eps": eps, "kappa": kappa, "T": T, "M": LAME["B"] * kappa,
            "eps_p_eq": P * g, "d": d, "g": g}


def micropolar_stress(eps):
    lam, mu, mu_c = LAME["lam"], LAME["mu"], LAME["mu_c"]
    tr = eps[:, 0, 0] + eps[:, 1, 1]
    sym = 0.5 * (eps + eps.transpose(0, 2, 1))
    skw = 0.5 * (eps - eps.transpose(0, 2, 1))
    return lam * tr[:, None, None] * np.eye(2)[None] + 2 * mu * sym + 2 * mu_c * skw


def growing_band(strains, band):
    """The default field of the writers: `band_fields(**band)` with amplitudes growing in
    proportion to the strain (full amplitude at the last strain)."""
    def field_fn(p, e):
        s = e / strains[-1]
        kw = dict(band)
        for k, v in (("Gamma", 0.05), ("Phi", 0.02), ("P", 0.1)):
            kw[k] = kw.get(k, v) * s
        return band_fields(p, **kw)
    return field_fn


def fem_points(W=40.0, H=80.0, spacing=0.5, shuffle_seed=None):
    xs = np.arange(0.0, W + 1e-9, spacing)
    ys = np.arange(0.0, H + 1e-9, spacing)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    if shuffle_seed is not None:
        pts = pts[np.random.default_rng(shuffle_seed).permutation(len(pts))]
    return pts


def write_fem_h5(path, W=40.0, H=80.0, spacing=0.5, strains=(0.01, 0.02, 0.03),
                 field_fn=None, shuffle_seed=None, **band):
    """fem.h5 per the contract; step k holds `field_fn(points, strain)` (default: the band
    of `band_fields(**band)` with amplitudes growing in proportion to the strain)."""
    pts = fem_points(W, H, spacing, shuffle_seed)
    if field_fn is None:
        field_fn = growing_band(strains, band)
    with h5py.File(path, "w") as f:
        for k, v in standard_attrs("fem-1", {"synthetic": True}).items():
            f.attrs[k] = v
        f.attrs.update({"dim": 2, "width": W, "height": H, "pressure": 20.0,
                        "internal_length": 1.0})
        f["points"] = pts
        f["points"].attrs["spacing"] = spacing
        if shuffle_seed is None:   # an extra of micropolar_fem's writer that its plots use
            f.attrs["grid_shape"] = np.array([round(H / spacing) + 1, round(W / spacing) + 1])
        lc = f.create_group("load_curve")
        n = len(strains)
        lc["step"] = np.arange(1, n + 1)
        lc["axial_strain"] = np.asarray(strains, float)
        lc["axial_stress"] = 20.0 + 1000.0 * np.asarray(strains)
        lc["lateral_strain"] = -0.5 * np.asarray(strains)
        lc["volumetric_strain"] = -0.5 * np.asarray(strains)
        lc["newton_iterations"] = np.full(n, 3)
        for k, e in enumerate(strains, start=1):
            g = f.create_group(f"steps/{k:06d}")
            g.attrs["step"] = k
            g.attrs["axial_strain"] = e
            fl = field_fn(pts, e)
            for key in ("u", "phi", "T", "M", "eps", "kappa", "eps_p_eq"):
                g[key] = fl[key]
            g["yield_state"] = (fl["eps_p_eq"] > 0.01).astype(np.int8)
    return path


def rev_centres(W=40.0, H=80.0, d=1.0, jitter=0.1, seed=0):
    """Centres of a jittered hexagonal packing of diameter d inside the specimen."""
    rng = np.random.default_rng(seed)
    rows = []
    dy = d * math.sqrt(3) / 2
    j = 0
    y = d / 2
    while y <= H - d / 2 + 1e-9:
        x0 = d / 2 + (d / 2 if j % 2 else 0.0)
        xs = np.arange(x0, W - d / 2 + 1e-9, d)
        rows.append(np.column_stack([xs, np.full(xs.size, y)]))
        y += dy
        j += 1
    c = np.vstack(rows)
    return c + jitter * d * rng.uniform(-1, 1, c.shape)


def write_homog_h5(path, centres=None, rev_size=1.0, strains=(0.01, 0.02, 0.03),
                   field_fn=None, invalid_every=0, with_grid_spacing=None, mean_diameter=1.0,
                   with_dissipation=False, frame_numbers=None, **band):
    """homog.h5 per docs/design.md §4: one row per REV at `centres`; `Mbar` holds the couple
    stress (B κ), `M` a deliberately different stress moment; phi stored (R, 1);
    `rev_size` in mean diameters, attribute `rev_radius` = rev_size × mean_diameter (mm)."""
    c = rev_centres() if centres is None else np.asarray(centres, float)
    if field_fn is None:
        field_fn = growing_band(strains, band)
    with h5py.File(path, "w") as f:
        for k, v in standard_attrs("homog-1", {"synthetic": True}).items():
            f.attrs[k] = v
        f.attrs.update({"dim": 2, "rev_size": rev_size, "rev_radius": rev_size * mean_diameter,
                        "source": "synthetic dem.h5"})
        numbers = frame_numbers or range(1, len(strains) + 1)
        for k, e in zip(numbers, strains, strict=True):
            g = f.create_group(f"frames/{k:06d}")
            g.attrs.update({"t": float(k), "step": k, "axial_strain": e})
            fl = field_fn(c, e)
            R = len(c)
            valid = np.ones(R, bool)
            if invalid_every:
                valid[::invalid_every] = False
            g["centre"] = np.arange(R)
            g["x"] = c
            g["volume"] = np.full(R, (rev_size * mean_diameter)**2)
            g["n_particles"] = np.full(R, 7)
            g["n_boundary"] = np.full(R, 6)
            g["T"] = fl["T"]
            g["Mbar"] = fl["M"]
            g["M"] = -1e3 * fl["M"]
            g["eps"] = fl["eps"]
            g["kappa"] = fl["kappa"]
            phi = fl["phi"].copy()
            if invalid_every:
                phi[~valid] = 1e3  # garbage that must be ignored
            g["phi"] = phi[:, None]
            g["residual_force"] = np.zeros(R)
            g["residual_moment"] = np.zeros(R)
            g["valid"] = valid
            if with_dissipation:   # homogenisation's per-REV density: the band's profile
                diss = 10.0 * fl["eps_p_eq"]
                if invalid_every:
                    diss[~valid] = 1e3
                g["dissipation"] = diss
            if with_grid_spacing:  # homogenisation's layout: nodes (G, 2), fields (G, ...)
                xs = np.arange(0.5, 40.0 - 0.5 + 1e-9, with_grid_spacing)
                ys = np.arange(0.5, 80.0 - 0.5 + 1e-9, with_grid_spacing)
                X, Y = np.meshgrid(xs, ys, indexing="ij")
                gp = np.column_stack([X.ravel(), Y.ravel()])
                fg = field_fn(gp, e)
                gg = g.create_group("grid")
                gg["x"] = gp
                gg["shape"] = np.array(X.shape)
                for key in ("T", "eps", "kappa"):
                    gg[key] = fg[key]
                gg["Mbar"] = fg["M"]
                gg["M"] = -1e3 * fg["M"]
                phi = fg["phi"][:, None].copy()
                phi[0] = np.nan   # an empty node (no REV near it), as homogenisation marks it
                gg["phi"] = phi
    return path
