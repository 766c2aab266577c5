"""Accuracy and cost of the shear-band detector (comparison.band) on synthetic Gaussian bands.

Grid h = 0.5 mm over 40 x 80 mm (the FEM sampling grid of the quick run); bands at several
angles and widths, noise-free and with 5 % i.i.d. noise. Writes
benchmarks/results/workflows_band_detector.{json,md}: errors of inclination, width and
centre, the bootstrap sigmas, and the detection time per grid point.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from comparison.band import detect_band

H = 0.5
XS = np.arange(0.0, 40.0 + 1e-9, H)
YS = np.arange(0.0, 80.0 + 1e-9, H)


def case(angle, width, noise, seed):
    X, Y = np.meshgrid(XS, YS)
    th = math.radians(angle)
    n = np.array([math.sin(th), -math.cos(th)])
    c = np.array([20.3, 40.1])
    d = (X - c[0]) * n[0] + (Y - c[1]) * n[1]
    f = np.exp(-0.5 * d**2 / (width / 2.3548200450309493) ** 2)
    f = f + noise * np.random.default_rng(seed).standard_normal(f.shape)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        b = detect_band(XS, YS, f, n_boot=200, seed=1)
        times.append(time.perf_counter() - t0)
    return {"angle": angle, "width": width, "noise": noise,
            "err_inclination_deg": ((b.inclination_deg - angle + 90) % 180) - 90,
            "sigma_inclination_deg": b.sigma_inclination_deg,
            "err_width_mm": b.width - width, "sigma_width_mm": b.sigma_width,
            "err_centre_mm": float((np.asarray(b.centre) - c) @ n),
            "sigma_centre_mm": b.sigma_centre,
            "time_min_s": min(times), "time_median_s": float(np.median(times)),
            "us_per_grid_point": 1e6 * min(times) / f.size}


def main():
    rows = [case(a, w, nz, k) for k, (a, w, nz) in enumerate(
        (a, w, nz) for a in (30.0, 45.0, 60.0, 120.0) for w in (3.0, 6.0) for nz in (0.0, 0.05))]
    out = Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    (out / "workflows_band_detector.json").write_text(json.dumps(rows, indent=1))
    cols = list(rows[0])
    md = ["# Band detector on synthetic bands (h = 0.5 mm, 81 x 161 grid, 200 bootstrap "
          "resamples; shared 2-core machine, min of 3)", "",
          "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    md += ["| " + " | ".join(f"{r[c]:.3g}" for c in cols) + " |" for r in rows]
    (out / "workflows_band_detector.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
