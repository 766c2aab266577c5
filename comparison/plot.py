"""Fig. 6-style figure: indicator maps with bands and the cut (continuum above, homogenised
below), and per group of quantities both profiles in their units and both normalised."""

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


# Fig. 6 in groups of quantities that share units and meaning
GROUPS = (("strains", ("eps11", "eps22", "eps12")),
          ("rotation and curvatures", ("phi", "kappa1", "kappa2")),
          ("skew and couple stresses", ("skew_stress", "m1", "m2")))


def plot_fig6(path, dem, fem, pat_dem, pat_fem, cut, profiles, metrics, dem_ind, fem_ind,
              dpi=90, cut_fem=None, title=None):
    """`pat_*`: BandPattern (dominant band dashed, its conjugate dotted) or None; `cut_fem`:
    the FEM's own cut when it differs from the DEM's (own-band normal cuts). Per group of
    quantities two labelled rows: both models in their units (FEM blue, DEM orange), then
    both normalised with the correlation r and the amplitude ratio DEM/FEM."""
    from .compare import indicator_grid

    groups = [(g, [q for q in qs if q in profiles]) for g, qs in GROUPS]
    groups = [(g, qs) for g, qs in groups if qs]
    extra = [q for q in profiles if all(q not in qs for _, qs in GROUPS)]
    if extra:
        groups.append(("other", extra))
    ncol = max(len(qs) for _, qs in groups) if groups else 1
    fig = plt.figure(figsize=(4.0 + 3.0 * ncol, 2.3 * 2 * max(len(groups), 1) + 0.6))
    left, right = fig.subfigures(1, 2, width_ratios=[4.0, 3.0 * ncol])

    def ang(p):
        if p is None:
            return "no band"
        b = p.dominant
        return f"{b.angle_deg:.1f}°, w = {b.width:.2g} mm ({p.kind})"

    axl = left.subplots(2, 1)
    _map(axl[0], fem, fem_ind, pat_fem, cut_fem or cut,
         f"continuum (FEM), {fem_ind}, {fem.label}\nband {ang(pat_fem)}", indicator_grid)
    _map(axl[1], dem, dem_ind, pat_dem, cut,
         f"homogenised (DEM), {dem_ind}, {dem.label}\nband {ang(pat_dem)}", indicator_grid)
    s = cut.s
    axr = right.subplots(2 * len(groups), ncol, squeeze=False)
    right.subplots_adjust(wspace=0.45, hspace=0.75, left=0.09, right=0.99, top=0.93,
                          bottom=0.05)
    for gi, (gname, qs) in enumerate(groups):
        for k in range(ncol):
            top, bot = axr[2 * gi, k], axr[2 * gi + 1, k]
            if k >= len(qs):
                top.axis("off")
                bot.axis("off")
                continue
            q = qs[k]
            d, f = profiles[q]
            desc, unit = QUANTITIES[q]
            top.plot(s, f, "C0-", lw=1, label="FEM")
            top.plot(s, d, "C1-", lw=1, label="DEM")
            top.set_title(f"{desc} [{unit}]", fontsize=8)
            bot.plot(s, normalise(f)[0], "C0-", lw=1)
            bot.plot(s, normalise(d)[0], "C1-", lw=1)
            m = metrics.get(q, {})
            r, ar = m.get("correlation"), m.get("amplitude_ratio")
            bot.set_title(("r = n/a" if r is None else f"r = {r:.2f}")
                          + ("" if ar is None else f", amplitude DEM/FEM = {ar:.2g}"),
                          fontsize=7)
            bot.set_xlabel("s [mm]", fontsize=7)
            if k == 0:
                top.set_ylabel(f"{gname}\nin units", fontsize=7)
                bot.set_ylabel("normalised", fontsize=7)
                top.legend(fontsize=6)
            for a in (top, bot):
                a.tick_params(labelsize=6)
                a.yaxis.get_offset_text().set_fontsize(6)
                a.grid(alpha=0.25)
    right.suptitle(f"{title or cut.kind + ' cut'}: FEM (blue) and homogenised DEM (orange)",
                   fontsize=9)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
