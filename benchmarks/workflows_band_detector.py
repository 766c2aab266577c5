"""Accuracy and cost of the shear-band detector (common.band) on synthetic Gaussian bands.

Grid h = 0.5 mm over 40 x 80 mm (the FEM sampling grid of the quick run). Three tables:
- single bands at several angles and widths, noise-free and with 5 % i.i.d. noise;
- conjugate (X) pairs: symmetric, off-centre and wide overlapping (FWHM 20 % of W), the two
  bands combined by max or by sum (where the bands cross, an accumulated indicator such as
  plastic strain adds), noise-free and with 5 % noise: per band the errors of inclination,
  width and centre, and the bootstrap sigmas;
- single bands with 5/10/15 % noise: how often a second (false) band is reported.
Writes benchmarks/results/workflows_band_detector.{json,md}; times are min and median of 3
on the shared 2-core machine.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from common.band import detect_bands

H = 0.5
XS = np.arange(0.0, 40.0 + 1e-9, H)
YS = np.arange(0.0, 80.0 + 1e-9, H)


def gaussian(angle, width, centre, amp=1.0):
    X, Y = np.meshgrid(XS, YS)
    th = math.radians(angle)
    n = np.array([math.sin(th), -math.cos(th)])
    d = (X - centre[0]) * n[0] + (Y - centre[1]) * n[1]
    return amp * np.exp(-0.5 * d**2 / (width / 2.3548200450309493) ** 2), n


def timed(f, n_boot=200):
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        p = detect_bands(XS, YS, f, n_boot=n_boot, seed=1)
        times.append(time.perf_counter() - t0)
    return p, min(times), float(np.median(times))


def errors(b, angle, width, centre, n):
    return {"err_inclination_deg": ((b.inclination_deg - angle + 90) % 180) - 90,
            "sigma_inclination_deg": b.sigma_inclination_deg,
            "err_width_mm": b.width - width, "sigma_width_mm": b.sigma_width,
            "err_centre_mm": float((np.asarray(b.centre) - np.asarray(centre)) @ n),
            "sigma_centre_mm": b.sigma_centre}


def single_case(angle, width, noise, seed):
    c = (20.3, 40.1)
    f, n = gaussian(angle, width, c)
    f = f + noise * np.random.default_rng(seed).standard_normal(f.shape)
    p, tmin, tmed = timed(f)
    return {"angle": angle, "width": width, "noise": noise, "pattern": p.kind,
            **errors(p.dominant, angle, width, c, n),
            "time_min_s": tmin, "time_median_s": tmed, "us_per_grid_point": 1e6 * tmin / f.size}


X_CASES = {   # name: ((angle, FWHM, centre, amplitude) x 2)
    "symmetric": ((60.0, 4.0, (20.0, 40.0), 1.0), (120.0, 4.0, (20.0, 40.0), 0.9)),
    "off-centre": ((58.0, 3.0, (18.0, 36.0), 1.0), (124.0, 5.0, (23.0, 46.0), 0.5)),
    "wide": ((55.0, 8.0, (20.0, 40.0), 1.0), (125.0, 8.0, (20.0, 40.0), 1.0)),
}


def pair_case(name, combine, noise, seed=0):
    b1, b2 = X_CASES[name]
    f1, n1 = gaussian(b1[0], b1[1], b1[2], b1[3])
    f2, n2 = gaussian(b2[0], b2[1], b2[2], b2[3])
    f = np.maximum(f1, f2) if combine == "max" else f1 + f2
    f = f + noise * np.random.default_rng(seed).standard_normal(f.shape)
    p, tmin, tmed = timed(f)
    rows = []
    for k, (truth, n) in enumerate(((b1, n1), (b2, n2))):
        b = min(p.bands, key=lambda b, a=truth[0]: abs(((b.inclination_deg - a + 90) % 180) - 90))
        rows.append({"case": name, "combine": combine, "noise": noise, "pattern": p.kind,
                     "band": k + 1, "angle": truth[0], "width": truth[1],
                     "dominant": b is p.dominant, **errors(b, truth[0], truth[1], truth[2], n),
                     "time_min_s": tmin, "time_median_s": tmed})
    return rows


def false_pairs(noise, n_seeds=3):
    calls = 0
    total = 0
    for angle in (30.0, 45.0, 60.0, 75.0, 120.0, 150.0):
        for width in (3.0, 6.0):
            for seed in range(n_seeds):
                f, _ = gaussian(angle, width, (20.3, 40.1))
                f = f + noise * np.random.default_rng(seed).standard_normal(f.shape)
                calls += detect_bands(XS, YS, f, n_boot=0).kind == "pair"
                total += 1
    return {"noise": noise, "cases": total, "reported_pair": calls}


def _md(rows, title):
    cols = list(rows[0])
    out = [f"## {title}", "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append("| " + " | ".join(f"{r[c]:.3g}" if isinstance(r[c], float) else str(r[c])
                                     for c in cols) + " |")
    return out + [""]


def main():
    single = [single_case(a, w, nz, k) for k, (a, w, nz) in enumerate(
        (a, w, nz) for a in (30.0, 45.0, 60.0, 120.0) for w in (3.0, 6.0) for nz in (0.0, 0.05))]
    pairs = [r for name in X_CASES for comb in ("max", "sum") for nz in (0.0, 0.05)
             for r in pair_case(name, comb, nz)]
    false = [false_pairs(nz) for nz in (0.05, 0.10, 0.15)]
    out = Path(__file__).resolve().parent / "results"
    out.mkdir(exist_ok=True)
    (out / "workflows_band_detector.json").write_text(
        json.dumps({"single": single, "pairs": pairs, "false_pairs": false}, indent=1))
    md = ["# Band detector on synthetic bands (h = 0.5 mm, 81 x 161 grid, 200 bootstrap "
          "resamples; shared 2-core machine, min and median of 3)", ""]
    md += _md(single, "Single bands")
    md += _md(pairs, "Conjugate pairs (X): errors per band")
    md += _md(false, "Single bands with noise: false pairs")
    (out / "workflows_band_detector.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
