"""Figures from dem.h5: particles coloured by a field (paper Figs. 1, 3), the stress-strain and
volumetric curves, the size distribution before/after inflation (Fig. 2), and the shear-band
inclination from the rotation field."""

from __future__ import annotations

from pathlib import Path

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PatchCollection  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from common.demh5 import consolidated_frame, frame_names  # noqa: E402

FIELDS = ("rotation", "dissipation", "displacement", "velocity", "group")


def _frames(f) -> list[str]:
    return frame_names(f)


def consolidated_index(f) -> int:
    """Position in frame order of the consolidated frame (common.demh5; 0 if the run never
    reached shearing)."""
    names = frame_names(f)
    try:
        return names.index(next(n for n in names if int(n) == consolidated_frame(f.filename)))
    except ValueError:
        return 0


def particle_field(f, k: int, field: str, ref: int | None = None) -> tuple[np.ndarray, str]:
    """Per-particle values of `field` at frame k (rotation: since frame `ref`, default the
    consolidated state = the first shearing frame)."""
    names = _frames(f)
    g = f["frames"][names[k]]
    n = f["particles/radius"].shape[0]
    if field == "rotation":
        if ref is None:
            ref = consolidated_index(f)
        phi = g["phi"][()] - f["frames"][names[ref]]["phi"][()]
        val = phi[:, 0] if phi.shape[1] == 1 else phi[:, 2]
        return val, "rotation about e3 [rad]"
    if field == "dissipation":
        pair, diss = g["pair"][()], g["dissipation"][()]
        val = np.zeros(n)
        np.add.at(val, pair[:, 0], 0.5 * diss)
        inner = pair[:, 1] >= 0
        np.add.at(val, pair[inner, 1], 0.5 * diss[inner])
        np.add.at(val, pair[~inner, 0], 0.5 * diss[~inner])
        return val, "dissipated friction energy [N mm]"
    if field == "displacement":
        return np.linalg.norm(g["u"][()], axis=1), "|u| [mm]"
    if field == "velocity":
        return np.linalg.norm(g["v"][()], axis=1), "|v| [mm/s]"
    if field == "group":
        return f["particles/group"][()].astype(float), "group (1 membrane)"
    raise ValueError(f"field must be one of {', '.join(FIELDS)}, not {field!r}")


def plot_frame(path, out, frame: int = -1, field: str = "rotation", dpi: int = 110) -> Path:
    """Discs coloured by `field` (3-d: the grains seen along e3, nearest layer on top)."""
    with h5py.File(path, "r") as f:
        names = _frames(f)
        k = frame % len(names)
        g = f["frames"][names[k]]
        x = g["x"][()]
        r = f["particles/radius"][()]
        val, label = particle_field(f, k, field)
        eps = float(g.attrs["axial_strain"])
        t = float(g.attrs["t"])
    order = np.argsort(-x[:, 2]) if x.shape[1] == 3 else np.arange(len(r))
    circles = [Circle((x[i, 0], x[i, 1]), r[i]) for i in order]
    cmap = "coolwarm" if field == "rotation" else "viridis"
    vmax = np.percentile(np.abs(val), 99) or 1.0
    col = PatchCollection(circles, cmap=cmap, linewidths=0)
    col.set_array(val[order])
    col.set_clim((-vmax, vmax) if field == "rotation" else (0, vmax))
    span = x[:, :2].max(axis=0) - x[:, :2].min(axis=0) + 2 * r.max()
    fig, ax = plt.subplots(figsize=(4.0 * span[0] / span[1] + 1.4, 5.2))
    ax.add_collection(col)
    ax.set_xlim(x[:, 0].min() - r.max(), x[:, 0].max() + r.max())
    ax.set_ylim(x[:, 1].min() - r.max(), x[:, 1].max() + r.max())
    ax.set_aspect("equal")
    ax.set_xlabel("x1 [mm]")
    ax.set_ylabel("x2 [mm]")
    ax.set_title(f"axial strain {100 * eps:.1f} %, t = {t:.4g} s", fontsize=9)
    fig.colorbar(col, ax=ax, label=label, shrink=0.8)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def plot_curves(paths, out, labels=None) -> Path:
    """Deviator (axial - lateral stress) and volumetric strain vs axial strain."""
    paths = [paths] if isinstance(paths, str | Path) else list(paths)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    for q, path in enumerate(paths):
        with h5py.File(path, "r") as f:
            h = {k: f["history"][k][()] for k in f["history"]}
        shear = h["stage"] == 1 if "stage" in h else np.ones_like(h["t"], bool)
        e = 100 * h["axial_strain"][shear]
        lab = labels[q] if labels else Path(path).parent.name
        a1.plot(e, h["axial_stress"][shear], label=f"axial, {lab}")
        a1.plot(e, h["lateral_stress"][shear], "--", label=f"lateral, {lab}")
        a2.plot(e, 100 * h["volumetric_strain"][shear], label=lab)
    a1.set_xlabel("axial strain [%]")
    a1.set_ylabel("stress [N/mm²]")
    a1.legend(fontsize=7)
    a2.set_xlabel("axial strain [%]")
    a2.set_ylabel("volumetric strain [%] (compression +)")
    a2.legend(fontsize=7)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return Path(out)


def plot_size_distribution(path, out) -> Path:
    """Paper Fig. 2: cumulative number fraction of diameters (normalised by the mean)
    before (drawn) and after inflation."""
    with h5py.File(path, "r") as f:
        h = f["history"]
        d0 = h["packing_d_drawn"][()]
        d1 = h["packing_d_final"][()]
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for d, lab in ((d0, "before inflation (drawn)"), (d1, "after inflation")):
        s = np.sort(d / d.mean())
        ax.plot(s, np.arange(1, len(s) + 1) / len(s), label=lab)
    ax.set_xlabel("diameter / mean diameter")
    ax.set_ylabel("cumulative number fraction")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return Path(out)


def band_inclination(path, frame: int = -1) -> dict:
    """The band of the rotation field of `frame` (|rotation since consolidation|, the
    project's one detector, common.band.particle_band with a kernel of one mean diameter):
    its angle to e1 on the current positions and on those at the end of consolidation (the
    lattice's own directions), its FWHM, and the pattern (single or pair)."""
    from common.band import particle_band

    with h5py.File(path, "r") as f:
        names = _frames(f)
        k = frame % len(names)
        rot, _ = particle_field(f, k, "rotation")
        ref = consolidated_index(f)
        d = float(2 * f["particles/radius"][()].mean())
        out = {}
        for key, q in (("current", k), ("reference", ref)):
            pat = particle_band(f["frames"][names[q]]["x"][()], rot, d)
            out[key] = None if pat is None else pat.dominant.angle_deg
            if key == "current":
                out["width"] = None if pat is None else pat.dominant.width
                out["pattern"] = None if pat is None else pat.kind
    return out
