"""REV-size study (paper §3.2: the micropolar character is smeared out as the REV grows):
for each d, the mean magnitudes of skew stress, couple stress and curvature over the valid
REVs of interior centres (membrane particles excluded), with the mean pressure for scale."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from common.config import ConfigError
from common.h5meta import atomic_write_text

from .api import homogenise_frame
from .demfile import open_dem


def rev_size_study(dem_h5, frame, sizes=(1.0, 1.5, 2.0, 3.0, 4.0), reference="first",
                   volume="polygon") -> list[dict]:
    dem = open_dem(dem_h5)
    if isinstance(frame, int) and frame < 0 and -frame <= len(dem.frame_numbers):
        frame = dem.frame_numbers[frame]
    if frame not in dem.frame_numbers:
        raise ConfigError("--frame", frame, f"a stored frame ({dem.frame_numbers[0]}.."
                          f"{dem.frame_numbers[-1]})")
    rows = []
    for s in sizes:
        o = homogenise_frame(dem, frame, rev_size=float(s), centres="interior",
                             reference=reference, volume=volume)
        v = o["valid"]
        rows.append(dict(
            rev_size=float(s), n_valid=int(v.sum()), members=float(o["n_particles"][v].mean()),
            skew_stress=float(np.abs(o["skew_stress"][v]).mean()),
            couple_stress=float(o["couple_stress"][v].mean()),
            curvature=float(o["curvature"][v].mean()),
            skew_strain=float(np.abs(o["skew_strain"][v]).mean()),
            pressure=float(o["pressure"][v].mean()),
            mean_diameter=float(2 * dem.radius.mean()),
            residual_moment=float(np.median(o["residual_moment"][v]))))
    return rows


def write_study(rows, out_prefix, title="") -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_prefix = Path(out_prefix)
    out_prefix.parent.mkdir(parents=True, exist_ok=True)
    d = np.array([r["rev_size"] for r in rows])
    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    for key, lab in (("skew_stress", "|skew stress| / p"), ("couple_stress",
                     "|couple stress| / (p d̄)"), ("curvature", "|curvature| d̄ x 10")):
        y = np.array([r[key] for r in rows])
        p = np.array([abs(r["pressure"]) for r in rows])
        dm = rows[0]["mean_diameter"]
        scale = {"skew_stress": 1 / p, "couple_stress": 1 / (p * dm),
                 "curvature": 10.0 * dm}[key]
        ax.loglog(d, y * scale, "o-", label=lab)
    ax.loglog(d, 0.1 * d[0] / d, "k:", label="∝ 1/d")
    ax.set_xlabel("REV size d [mean diameters]")
    ax.set_ylabel("mean over interior REVs")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    png = out_prefix.with_suffix(".png")
    fig.savefig(png, dpi=100)
    plt.close(fig)
    head = "| d [d̄] | REVs | members | mean abs skew stress [MPa] | mean couple stress [N/mm] " \
           "| mean curvature [1/mm] | mean abs skew strain | mean pressure [MPa] |"
    lines = [head, "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['rev_size']:g} | {r['n_valid']} | {r['members']:.1f} | "
                     f"{r['skew_stress']:.3g} | {r['couple_stress']:.3g} | "
                     f"{r['curvature']:.3g} | {r['skew_strain']:.3g} | {r['pressure']:.3g} |")
    md = out_prefix.with_suffix(".md")
    atomic_write_text(md, "\n".join(lines) + "\n")
    js = out_prefix.with_suffix(".json")
    atomic_write_text(js, json.dumps(rows, indent=1))
    return [png, md, js]
