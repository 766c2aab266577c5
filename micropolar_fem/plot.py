"""PNG maps from fem.h5: accumulated plastic strain, micro-rotation, couple stress and
curvature (the top row of the paper's Fig. 6), and the load-displacement curve.

Reads fem.h5 only (no dolfinx), so it runs anywhere h5py and matplotlib do.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

MAPS = (  # (title, function of the step group)
    ("accumulated plastic strain [-]", lambda g: g["eps_p_eq"][:]),
    ("micro-rotation phi [rad]", lambda g: g["phi"][:]),
    ("couple stress |m| [N/mm]", lambda g: np.hypot(g["M"][:, 0], g["M"][:, 1])),
    ("curvature |kappa| [1/mm]", lambda g: np.hypot(g["kappa"][:, 0], g["kappa"][:, 1])),
)


def _h5_path(source: str | Path) -> Path:
    p = Path(source)
    return p / "fem.h5" if p.is_dir() else p


def plot_run(source: str | Path, out_dir: str | Path | None = None,
             step: int | None = None, dpi: int = 110) -> list[Path]:
    """Write fem_maps.png and fem_load_curve.png; returns their paths."""
    from common.config import ConfigError

    path = _h5_path(source)
    if not path.is_file():
        raise ConfigError("source", str(source), "a run directory with fem.h5 or a fem.h5 file")
    out = Path(out_dir) if out_dir else path.parent
    out.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "r") as f:
        names = sorted(f["steps"])
        if not names:
            raise ConfigError("source", str(path), "a fem.h5 with at least one step")
        if step is None:
            key = names[-1]
        else:
            key = f"{step:06d}"
            if key not in f["steps"]:
                raise ConfigError("--step", step, "one of " + ", ".join(str(int(n))
                                                                         for n in names))
        g = f["steps"][key]
        pts = f["points"][:]
        shape = tuple(int(v) for v in f.attrs["grid_shape"])
        W, H = float(f.attrs["width"]), float(f.attrs["height"])
        maps = [(t, fn(g).reshape(shape)) for t, fn in MAPS]
        curve = {k: f["load_curve"][k][:] for k in f["load_curve"]}
        if "axial_strain" in g.attrs:
            label = f"axial strain {float(g.attrs['axial_strain']):.4g}"
        else:
            label = f"load factor {float(g.attrs.get('load_factor', 0.0)):.4g}"
    x = pts[:, 0].reshape(shape)
    y = pts[:, 1].reshape(shape)
    fig, axes = plt.subplots(1, 4, figsize=(11, 2.2 * H / W + 0.8), constrained_layout=True)
    for ax, (title, v) in zip(axes, maps, strict=True):
        vmax = np.nanmax(np.abs(v)) if np.isfinite(v).any() else 1.0
        cmap, vmin = ("RdBu_r", -vmax) if title.startswith("micro") else ("viridis", 0.0)
        im = ax.pcolormesh(x, y, v, shading="nearest", cmap=cmap, vmin=vmin, vmax=vmax or 1)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xticks([0, W])
        ax.set_yticks([0, H])
        fig.colorbar(im, ax=ax, shrink=0.8, format="%.2g")
    fig.suptitle(f"micropolar FEM, step {int(key)} ({label})",
                 fontsize=10)
    p_maps = out / "fem_maps.png"
    fig.savefig(p_maps, dpi=dpi)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 3.6), constrained_layout=True)
    if "axial_strain" in curve:
        ax.plot(100 * curve["axial_strain"], curve["axial_stress"], "o-", ms=3)
        ax.set_xlabel("axial strain [%]")
        ax.set_ylabel("axial stress [N/mm²]")
    else:
        ax.plot(curve["load_factor"], np.hypot(curve["reaction_x"], curve["reaction_y"]),
                "o-", ms=3)
        ax.set_xlabel("load factor [-]")
        ax.set_ylabel("|reaction| at `load` [N/mm]")
    ax.grid(alpha=0.3)
    p_curve = out / "fem_load_curve.png"
    fig.savefig(p_curve, dpi=dpi)
    plt.close(fig)
    return [p_maps, p_curve]
