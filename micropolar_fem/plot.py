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
    """Write fem_maps.png, fem_load_curve.png and, where fem.h5 has probes, fem_probes.png;
    returns their paths. The file is read completely before the output folder is made, so
    a bad file (ConfigError) leaves nothing behind."""
    from common.config import ConfigError

    path = _h5_path(source)
    if not path.is_file():
        raise ConfigError("source", str(source), "a run directory with fem.h5 or a fem.h5 file")
    try:
        data = _read(path, step)
    except (OSError, KeyError, ValueError, TypeError) as err:  # not HDF5, or not fem.h5
        raise ConfigError("source", str(path), f"a readable fem.h5 ({type(err).__name__}: "
                          f"{err})") from err
    out = Path(out_dir) if out_dir else path.parent
    out.mkdir(parents=True, exist_ok=True)
    paths = [_plot_maps(data, out / "fem_maps.png", dpi),
             _plot_curve(data["curve"], out / "fem_load_curve.png", dpi)]
    if data["probes"]:
        paths.append(_plot_probes(data, out / "fem_probes.png", dpi))
    return paths


def _read(path: Path, step: int | None) -> dict:
    from common.config import ConfigError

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
        d = {"key": key, "x": pts[:, 0].reshape(shape), "y": pts[:, 1].reshape(shape),
             "W": float(f.attrs["width"]), "H": float(f.attrs["height"]),
             "maps": [(t, fn(g).reshape(shape)) for t, fn in MAPS],
             "curve": {k: f["load_curve"][k][:] for k in f["load_curve"]}, "probes": {}}
        if "axial_strain" in g.attrs:
            d["label"] = f"axial strain {float(g.attrs['axial_strain']):.4g}"
        else:
            d["label"] = f"load factor {float(g.attrs.get('load_factor', 0.0)):.4g}"
        for name, pg in f.get("probes", {}).items():
            d["probes"][name] = {k: pg[k][()] for k in pg}
            d["probes"][name]["kind"] = str(pg.attrs["kind"])
    return d


def _plot_maps(d: dict, path: Path, dpi: int) -> Path:
    W, H = d["W"], d["H"]
    fig, axes = plt.subplots(1, 4, figsize=(11, 2.2 * H / W + 0.8), constrained_layout=True)
    for ax, (title, v) in zip(axes, d["maps"], strict=True):
        vmax = np.nanmax(np.abs(v)) if np.isfinite(v).any() else 1.0
        cmap, vmin = ("RdBu_r", -vmax) if title.startswith("micro") else ("viridis", 0.0)
        im = ax.pcolormesh(d["x"], d["y"], v, shading="nearest", cmap=cmap, vmin=vmin,
                           vmax=vmax or 1)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xticks([0, W])
        ax.set_yticks([0, H])
        fig.colorbar(im, ax=ax, shrink=0.8, format="%.2g")
    fig.suptitle(f"micropolar FEM, step {int(d['key'])} ({d['label']})", fontsize=10)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _plot_curve(curve: dict, path: Path, dpi: int) -> Path:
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
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


PROBE_PANELS = (  # (title, [(label, function of the probe's arrays (steps, n, ...))])
    ("stress [N/mm²]", [(f"T{i + 1}{j + 1}", lambda p, i=i, j=j: p["T"][..., i, j])
                        for i, j in ((0, 0), (1, 1), (0, 1), (1, 0))]),
    ("displacement [mm]", [("u1", lambda p: p["u"][..., 0]), ("u2", lambda p: p["u"][..., 1])]),
    ("plastic dissipation [mJ/mm³]", [("D", lambda p: p["dissipation"])]),
)


def _plot_probes(d: dict, path: Path, dpi: int) -> Path:
    """One row per probe: a point probe against the load (axial strain or load factor), a
    line probe along its length at the plotted step."""
    probes = d["probes"]
    fig, axes = plt.subplots(len(probes), 3, figsize=(12, 2.8 * len(probes)),
                             constrained_layout=True, squeeze=False)
    for row, (name, p) in zip(axes, probes.items(), strict=True):
        if p["kind"] == "point":
            by_strain = "axial_strain" in p
            x = 100 * p["axial_strain"] if by_strain else p["load_factor"]
            xlabel = ("axial strain [%]" if by_strain else "load factor [-]") + (
                f" (point {p['points'][0, 0]:g}, {p['points'][0, 1]:g} mm)")
            at, where = slice(None), ""
        else:
            k = int(np.flatnonzero(p["step"] == int(d["key"]))[0])
            pts = p["points"]
            x = np.hypot(*(pts - pts[0]).T)
            xlabel = (f"distance from ({pts[0, 0]:g}, {pts[0, 1]:g}) to "
                      f"({pts[-1, 0]:g}, {pts[-1, 1]:g}) mm")
            at, where = k, f", step {int(d['key'])}"
        for ax, (title, curves) in zip(row, PROBE_PANELS, strict=True):
            for label, fn in curves:
                v = fn(p)[at]
                ax.plot(x, v.reshape(len(x)), "o-" if len(x) < 40 else "-", ms=3, label=label)
            ax.set_title(f"{name}{where}: {title}", fontsize=9)
            ax.set_xlabel(xlabel, fontsize=8)
            ax.grid(alpha=0.3)
            if len(curves) > 1:
                ax.legend(fontsize=7)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
