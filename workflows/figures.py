"""Figures and numbers of the report: the paper's Figs. 1, 2, 3, 5, 6, the 3-d check, the
stress-strain curves of both models and the band angles against the classical predictions.

Band angle predictions from a model's peak friction angle φ and dilatancy angle ψ, as the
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


def band_predictions(phi_deg: float, psi_deg: float) -> dict:
    return {"mohr_coulomb": 45.0 + phi_deg / 2, "roscoe": 45.0 + psi_deg / 2,
            "arthur": 45.0 + (phi_deg + psi_deg) / 4}


def particle_band(dem_h5, frame: int = -1, field: str = "rotation"):
    """Band of the DEM particles: |rotation about e3 since shearing began| (minus its median)
    sampled by the MLS kernel (ℓ = mean diameter) on a grid of half a diameter."""
    from comparison.band import NoBandError, detect_band
    from comparison.sampling import KernelSampler, grid_over, mesh_points
    from dem.plot import particle_field

    with h5py.File(dem_h5, "r") as f:
        names = sorted(f["frames"], key=int)
        x = f["frames"][names[frame]]["x"][()][:, :2]
        r = f["particles/radius"][()]
        val, _ = particle_field(f, frame if frame >= 0 else len(names) + frame, field)
    d = float(2 * r.mean())
    ind = np.abs(val - np.median(val))
    ks = KernelSampler(x, d)
    xs, ys = grid_over(x, 0.5 * d, margin=d)
    grid = ks(ind, mesh_points(xs, ys)).reshape(ys.size, xs.size)
    try:
        return detect_band(xs, ys, grid, n_boot=100)
    except (NoBandError, np.linalg.LinAlgError, ValueError):
        return None


def dem_summary(dem_h5) -> dict:
    """Numbers the report shows for one DEM run."""
    from .calibrate import dem_curves, friction_dilatancy
    out = {}
    with h5py.File(dem_h5, "r") as f:
        out["n_particles"] = int(f["particles/radius"].shape[0])
        out["dim"] = int(f.attrs.get("dim", 2))
        out["status"] = str(f.attrs.get("status", ""))
        out["n_frames"] = len(f["frames"])
    c = dem_curves(dem_h5)
    out["final_axial_strain"] = float(c["axial_strain"][-1])
    q = c["axial_stress"] - c["lateral_stress"]
    out["peak_deviator"] = float(np.max(q))
    try:
        out["phi_peak_deg"], out["psi_deg"] = friction_dilatancy(
            c["axial_strain"], c["axial_stress"], c["lateral_stress"], c["volumetric_strain"])
    except (ValueError, ImportError) as err:
        out["angles_error"] = str(err)
    out["band"] = band_json(particle_band(dem_h5))
    return out


def band_json(b) -> dict | None:
    return None if b is None else {
        "angle_deg": b.angle_deg, "sigma_deg": b.sigma_inclination_deg, "width": b.width,
        "sigma_width": b.sigma_width, "inclination_deg": b.inclination_deg}


def fem_curves(fem_h5) -> dict:
    """Load curve of fem.h5, compression positive (the contract's volumetric strain is
    compression negative: flipped)."""
    with h5py.File(fem_h5, "r") as f:
        lc = f["load_curve"]
        p = float(f.attrs.get("pressure", np.nan))
        return {"axial_strain": lc["axial_strain"][()], "axial_stress": lc["axial_stress"][()],
                "lateral_stress": np.full(lc["axial_strain"].shape, p),
                "volumetric_strain": -lc["volumetric_strain"][()]}


def fem_summary(fem_h5, metrics_json=None) -> dict:
    from micropolar_fem.calibration import dilatancy_angle, peak_friction_angle
    c = fem_curves(fem_h5)
    out = {"final_axial_strain": float(c["axial_strain"][-1]),
           "peak_axial_stress": float(np.max(c["axial_stress"]))}
    R = c["axial_stress"] / c["lateral_stress"]
    out["phi_peak_deg"] = peak_friction_angle(R)
    out["psi_deg"] = dilatancy_angle(c["axial_strain"], c["volumetric_strain"], "biaxial")
    if metrics_json and Path(metrics_json).is_file():
        b = json.loads(Path(metrics_json).read_text())["fem"]["band"]
        out["band"] = None if b is None else {
            "angle_deg": b["angle_deg"], "sigma_deg": b["sigma_inclination_deg"],
            "width": b["width"], "sigma_width": b["sigma_width"]}
    return out


def plot_stress_strain(out, dem_runs: dict, fem_h5=None, dpi=100) -> Path:
    """Axial stress against axial strain (compression positive) of every model on one plot,
    with the volumetric strain below."""
    from .calibrate import dem_curves
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 6.2), sharex=True)
    for label, path in dem_runs.items():
        c = dem_curves(path)
        a1.plot(100 * c["axial_strain"], c["axial_stress"], label=f"DEM {label}")
        a2.plot(100 * c["axial_strain"], 100 * c["volumetric_strain"], label=f"DEM {label}")
    if fem_h5 is not None and Path(fem_h5).is_file():
        c = fem_curves(fem_h5)
        a1.plot(100 * c["axial_strain"], c["axial_stress"], "k--", label="FEM (micropolar)")
        a2.plot(100 * c["axial_strain"], 100 * c["volumetric_strain"], "k--", label="FEM")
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
