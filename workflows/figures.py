"""Figures and numbers of the report beyond the modules' own plots: the stress-strain curves
of both models, the band onset, the dissipation maps and the band angles against the
classical predictions.

Band angle predictions from a model's friction angle φ and dilatancy angle ψ, as the
inclination of the band to the σ3 direction (horizontal in the biaxial test):
Mohr-Coulomb θ = 45° + φ/2, Roscoe θ = 45° + ψ/2, Arthur θ = 45° + (φ + ψ)/4.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from common.demh5 import shearing_curves  # noqa: E402


def band_predictions(phi_deg: float, psi_deg: float) -> dict:
    return {"mohr_coulomb": 45.0 + phi_deg / 2, "roscoe": 45.0 + psi_deg / 2,
            "arthur": 45.0 + (phi_deg + psi_deg) / 4}


def dem_summary(dem_h5) -> dict:
    """Numbers the workflow records for one DEM run."""
    from micropolar_fem.calibration import dilatancy_angle, peak_friction_angle
    out = {}
    with h5py.File(dem_h5, "r") as f:
        out["n_particles"] = int(f["particles/radius"].shape[0])
        out["dim"] = int(f.attrs.get("dim", 2))
        out["status"] = str(f.attrs.get("status", ""))
        out["n_frames"] = len(f["frames"])
    c = shearing_curves(dem_h5)
    out["final_axial_strain"] = float(c["axial_strain"][-1])
    q = c["axial_stress"] - c["lateral_stress"]
    out["peak_deviator"] = float(np.max(q))
    out["phi_peak_deg"] = peak_friction_angle(c["axial_stress"] / c["lateral_stress"])
    out["psi_end_deg"] = dilatancy_angle(c["axial_strain"], c["volumetric_strain"])
    return out


def fem_curves(fem_h5) -> dict:
    """Load curve of fem.h5, compression positive (the contract's volumetric strain is
    compression negative: flipped)."""
    with h5py.File(fem_h5, "r") as f:
        lc = f["load_curve"]
        p = float(f.attrs.get("pressure", np.nan))
        return {"axial_strain": lc["axial_strain"][()], "axial_stress": lc["axial_stress"][()],
                "lateral_stress": np.full(lc["axial_strain"].shape, p),
                "volumetric_strain": -lc["volumetric_strain"][()]}


def plot_stress_strain(out, dem_runs: dict, fem_runs: dict, dpi=100) -> Path:
    """Axial stress against axial strain (compression positive) of every model on one plot,
    with the volumetric strain below; each FEM dashed in its DEM run's colour."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.5, 6.4), sharex=True)
    colours = {}
    for k, (label, path) in enumerate(dem_runs.items()):
        c = shearing_curves(path)
        colours[label.split()[-1]] = f"C{k}"
        a1.plot(100 * c["axial_strain"], c["axial_stress"], f"C{k}-", lw=1, label=f"DEM {label}")
        a2.plot(100 * c["axial_strain"], 100 * c["volumetric_strain"], f"C{k}-", lw=1)
    for k, (label, path) in enumerate(fem_runs.items()):
        c = fem_curves(path)
        col = next((v for key, v in colours.items() if key == label), f"C{k + 5}")
        a1.plot(100 * c["axial_strain"], c["axial_stress"], "--", color=col, lw=1.5,
                label=f"FEM calibrated on {label}")
        a2.plot(100 * c["axial_strain"], 100 * c["volumetric_strain"], "--", color=col, lw=1.5)
    a1.set_ylabel("axial stress σ_ax [N/mm²]")
    a2.set_ylabel("volumetric strain [%] (contraction +)")
    a2.set_xlabel("axial strain [%]")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    a1.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return Path(out)


def plot_onset(out, runs: dict, dpi=100) -> Path:
    """Per run: the windowed strain concentration C (calibration.onset) with its half
    level, the onset, the collapse and the compared strain, over the stress ratio."""
    fig, axes = plt.subplots(1, len(runs), figsize=(5.5 * len(runs), 3.6), squeeze=False)
    for ax, (name, (dem_h5, located)) in zip(axes[0], runs.items(), strict=True):
        loc = json.loads(Path(located).read_text())
        c = loc["concentration"]
        ax.plot(100 * np.asarray(c["strain"]), c["concentration"], "ko-", ms=3,
                label="C = top 10 % / mean of Δε_dev")
        on = loc["onset"]
        ax.axhline(on["level"], color="0.5", ls=":", lw=1, label="half level")
        for x, style, lab in ((on["strain"], "g-", "onset"),
                              (loc["collapse_strain"], "r-", "collapse"),
                              (loc["compared_strain"], "b--", "compared frame")):
            if x is not None:
                ax.axvline(100 * x, color=style[0], ls=style[1:], lw=1, label=lab)
        ax.set_xlabel("axial strain [%]")
        ax.set_ylabel("concentration C [-]")
        tw = ax.twinx()
        cu = shearing_curves(dem_h5)
        tw.plot(100 * cu["axial_strain"], cu["axial_stress"] / cu["lateral_stress"], "C1-",
                lw=0.8)
        tw.set_ylabel("σ_ax/σ_lat [-]", color="C1")
        ax.set_title(name, fontsize=9)
        ax.legend(fontsize=6, loc="upper left")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return Path(out)


def plot_dissipation_maps(out, homog_h5, fem_h5, dpi=100) -> Path:
    """DEM frictional work density of the REVs (homog.h5 `dissipation`, since the
    consolidated frame) beside the FEM's plastic dissipation density (fem.h5
    `plastic_dissipation`) at the strain of the homogenised frame."""
    from comparison.fields import read_fem, read_homog

    dem = read_homog(homog_h5)
    if "dissipation" not in dem.fields:
        raise KeyError("homog.h5 has no dissipation field")
    fem = read_fem(fem_h5, ("strain", dem.axial_strain))
    name = next((k for k in ("plastic_dissipation", "dissipation") if k in fem.fields), None)
    if name is None:
        raise KeyError("fem.h5 has no plastic dissipation field")
    fig, ax = plt.subplots(1, 2, figsize=(8, 6))
    vol = dem.fields.get("volume")
    dd = dem.fields["dissipation"]
    sc = ax[0].scatter(dem.points[:, 0], dem.points[:, 1], c=dd, s=6, cmap="magma")
    fig.colorbar(sc, ax=ax[0], shrink=0.8, label="N mm/mm³" if vol is not None else "N mm")
    ax[0].set_title(f"DEM (homogenised), {dem.label}", fontsize=9)
    xs, ys, order = fem.grid
    im = ax[1].pcolormesh(xs, ys, np.asarray(fem.fields[name])[order], shading="auto",
                          cmap="magma")
    fig.colorbar(im, ax=ax[1], shrink=0.8, label="N mm/mm³")
    ax[1].set_title(f"FEM plastic dissipation, {fem.label}", fontsize=9)
    for a in ax:
        a.set_aspect("equal")
        a.set_xlabel("x1 [mm]")
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return Path(out)


def plot_band_angles(out, rows: list[dict], dpi=100) -> Path:
    """Measured band angles (with 2σ bars) per model against 60°/45° and the Mohr-Coulomb,
    Roscoe and Arthur predictions from that model's own φ and ψ."""
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    labelled = False
    for k, r in enumerate(rows):
        if r.get("angle") is not None:
            ax.errorbar(k, r["angle"], yerr=2 * (r.get("sigma") or 0), fmt="ko", capsize=4,
                        label=None if labelled else "measured (±2σ)")
            labelled = True
        pred = r.get("pred") or {}
        for name, mk in (("mohr_coulomb", "v"), ("roscoe", "^"), ("arthur", "s")):
            if name in pred:
                ax.plot(k + 0.15, pred[name], mk, color={"v": "C0", "^": "C1", "s": "C2"}[mk],
                        label=name.replace("_", "-") if k == 0 else None)
    ax.axhline(60, color="0.5", ls=":", lw=1)
    ax.axhline(45, color="0.5", ls="--", lw=1)
    ax.text(len(rows) - 0.5, 60.5, "60° (mono, paper)", fontsize=7, ha="right")
    ax.text(len(rows) - 0.5, 45.5, "45° (poly, paper)", fontsize=7, ha="right")
    ax.set_xticks(range(len(rows)), [r["model"] for r in rows], fontsize=7, rotation=10)
    ax.set_ylabel("band angle to horizontal [°]")
    ax.set_xlim(-0.5, len(rows) - 0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return Path(out)
