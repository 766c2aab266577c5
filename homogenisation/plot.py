"""Maps of homogenised fields over the specimen, one panel per field (paper Fig. 5 style):
each valid REV drawn at its centroid as a disc of its radius d, diverging colours with
limits symmetric about zero for signed fields; or the stored grid as an image."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.config import ConfigError

from .fields import scalar_field
from .output import read_homog

LABELS = {"skew_stress": "skew stress (T12-T21)/2 [MPa]",
          "couple_stress": "|couple stress M̄| [N/mm]", "eps_dev": "deviatoric strain",
          "skew_strain": "skew strain (ε12-ε21)/2", "curvature": "|curvature κ| [1/mm]",
          "pressure": "pressure [MPa]", "q": "q [MPa]", "eps_vol": "volumetric strain",
          "phi": "rotation φ [rad]"}


def plot_maps(path, fields, frame=None, out=None, grid=False, dpi=110) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    h = read_homog(path, frame)
    if int(h["attrs"]["dim"]) != 2:
        raise ConfigError("homog_h5", str(path), "a 2-d homog.h5 (maps are 2-d; slice 3-d "
                          "output in ParaView through the .xdmf)")
    data = h
    if grid:
        if "grid" not in h:
            raise ConfigError("--grid", True, "a homog.h5 written with run --grid SPACING")
        data = h["grid"]
    vals = {}
    for name in fields:
        try:
            vals[name] = scalar_field(data, name)
        except (KeyError, ValueError, IndexError) as err:
            raise ConfigError("--field", name, "a scalar field: " + ", ".join(LABELS) +
                              ", or a component like T[0,1]") from err
    n = len(fields)
    fig, axes = plt.subplots(1, n, figsize=(3.0 * n + 0.6, 4.4), squeeze=False)
    d = float(h["attrs"]["rev_radius"])
    for ax, name in zip(axes[0], fields, strict=True):
        v = vals[name]
        signed = np.nanmin(v) < 0 < np.nanmax(v)
        lim = np.nanpercentile(np.abs(v), 98) if np.isfinite(v).any() else 1.0
        lim = lim if lim > 0 else 1.0
        cmap, vmin, vmax = ("coolwarm", -lim, lim) if signed else ("viridis", 0.0, lim)
        if grid:
            shape = tuple(int(s) for s in data["shape"])
            xg = data["x"].reshape(shape + (2,))
            im = ax.pcolormesh(xg[..., 0], xg[..., 1], v.reshape(shape), cmap=cmap,
                               vmin=vmin, vmax=vmax, shading="nearest")
        else:
            ok = h["valid"].astype(bool)
            xy = h["x"][ok]
            pc = PatchCollection([Circle(p, 0.5 * d) for p in xy], cmap=cmap,
                                 linewidths=0)
            pc.set_array(v[ok])
            pc.set_clim(vmin, vmax)
            im = ax.add_collection(pc)
            ax.autoscale_view()
        ax.set_aspect("equal")
        ax.set_title(LABELS.get(name, name), fontsize=9)
        ax.set_xlabel("x1 [mm]")
        fig.colorbar(im, ax=ax, shrink=0.7)
    axes[0, 0].set_ylabel("x2 [mm]")
    eps_ax = h["attrs"].get("frame_axial_strain", np.nan)
    fig.suptitle(f"{Path(path).name}, frame {h['frame']}, axial strain {eps_ax:.4g}, "
                 f"d = {h['attrs']['rev_size']} mean diameters", fontsize=9)
    fig.tight_layout()
    out = Path(out) if out else Path(path).with_name(f"{Path(path).stem}_{h['frame']:06d}.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
