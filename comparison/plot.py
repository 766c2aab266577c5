"""Fig. 6-style figure: indicator maps with bands and the cut (continuum above, homogenised
below), and per quantity the FEM profile, the DEM profile and both normalised, overlaid."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .fields import QUANTITIES  # noqa: E402
from .metrics import normalise  # noqa: E402


def _map(ax, state, name, pattern, cut, title, indicator_grid):
    xs, ys, v = indicator_grid(state, name)
    im = ax.pcolormesh(xs, ys, v, shading="auto", cmap="viridis")
    cb = plt.colorbar(im, ax=ax, fraction=0.08, pad=0.04)
    cb.ax.tick_params(labelsize=6)
    for k, band in enumerate(pattern.bands if pattern is not None else []):
        c, d = np.asarray(band.centre), np.asarray(band.direction)
        L = 2 * max(np.ptp(xs), np.ptp(ys))
        seg = np.array([c - L * d, c + L * d])
        ax.plot(seg[:, 0], seg[:, 1], "w--" if k == 0 else "w:", lw=1)
    p = cut.points
    ax.plot(p[[0, -1], 0], p[[0, -1], 1], "r-", lw=1.5)
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(ys[0], ys[-1])
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=8)
    ax.tick_params(labelsize=6)


def plot_fig6(path, dem, fem, pat_dem, pat_fem, cut, profiles, metrics, dem_ind, fem_ind,
              dpi=90, cut_fem=None, title=None):
    """`pat_*`: BandPattern (dominant band dashed, its conjugate dotted) or None; `cut_fem`:
    the FEM's own cut when it differs from the DEM's (own-band normal cuts)."""
    from .compare import indicator_grid

    qs = list(profiles)
    nq = max(len(qs), 1)
    fig = plt.figure(figsize=(3.2 + 1.9 * nq, 6.4))
    left, right = fig.subfigures(1, 2, width_ratios=[3.2, 1.9 * nq])

    def ang(p):
        if p is None:
            return "no band"
        b = p.dominant
        return f"{b.angle_deg:.1f}°, w={b.width:.2g} mm ({p.kind})"

    axl = left.subplots(2, 1)
    _map(axl[0], fem, fem_ind, pat_fem, cut_fem or cut,
         f"continuum (FEM) {fem_ind}, {fem.label}\nband {ang(pat_fem)}", indicator_grid)
    _map(axl[1], dem, dem_ind, pat_dem, cut,
         f"homogenised (DEM) {dem_ind}, {dem.label}\nband {ang(pat_dem)}", indicator_grid)
    s = cut.s
    axr = right.subplots(3, nq, squeeze=False)
    right.subplots_adjust(wspace=0.5, hspace=0.45, left=0.04, right=0.99, top=0.88, bottom=0.1)
    for k, q in enumerate(qs):
        d, f = profiles[q]
        unit = QUANTITIES[q][1]
        ax = axr[0, k]
        ax.plot(s, f, "C0-", lw=1)
        ax.set_title(f"{q} [{unit}]", fontsize=8)
        ax = axr[1, k]
        ax.plot(s, d, "C1-", lw=1)
        ax = axr[2, k]
        ax.plot(s, normalise(f)[0], "C0-", lw=1, label="FEM")
        ax.plot(s, normalise(d)[0], "C1-", lw=1, label="DEM")
        m = metrics.get(q, {})
        r = m.get("correlation")
        ax.set_title(f"r={r:.2f}" if r is not None else "r=n/a", fontsize=7)
        ax.set_xlabel("s [mm]", fontsize=7)
        if k == 0:
            ax.legend(fontsize=6)
        for a in axr[:, k]:
            a.tick_params(labelsize=6)
            a.yaxis.get_offset_text().set_fontsize(6)
    right.suptitle(f"{title or cut.kind + ' cut'}; top: continuum (FEM), middle: homogenised (DEM), "
                   "bottom: normalised overlay", fontsize=8)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
