"""How the fitted Cosserat moduli and the DEM/FEM agreement depend on the REV size.

The paper (§3.2) notes that the micropolar character is smeared out as the REV grows. For
each REV size d (in mean diameters) the compared frame is homogenised again; on it

- μc and B are fitted as in the calibration (moduli.py: slope, r, significance, sign);
- the calibrated FEM, seen through the same REV window (comparison.fields.as_homogenised),
  is compared along the cut normal to each model's own band (comparison.compare): the
  correlation of every compared quantity and the band-width ratio.

Small REVs resolve the band but their couple stress and skew stress are dominated by
single contacts; large REVs average them into a continuum field and blur the band. The
study shows where the two meet (docs/verification.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from common.h5meta import atomic_write_text, jsonable

from .moduli import band_mask, fit_cosserat_moduli


def rev_study(dem_h5, frame: int, reference: int, fem_dir, out, sizes=(1, 2, 3, 4, 5),
              mu: float = 560.0) -> dict:
    """Run the study into `out` (rev_study.json, rev_study.png, one homog.h5 per size)."""
    from comparison import compare
    from homogenisation import run as homogenise

    from .api import _rev_fields, read_band_pattern

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for d in sizes:
        h5 = out / f"homog_rev{d:g}.h5"
        homogenise(dem_h5, h5, rev_size=float(d), frames=str(frame), reference=str(reference))
        rev = _rev_fields(h5, frame)
        bands = read_band_pattern(h5, frame)
        fit = fit_cosserat_moduli(rev, mu, in_band=band_mask(rev["x"], bands) if bands
                                  else None)
        row = {"rev_size": float(d), "n_valid": int(np.sum(rev["valid"])),
               "mu_c": _fit_row(fit["mu_c"]), "couple_modulus": _fit_row(fit["couple_modulus"])}
        try:
            res = compare(h5, fem_dir, out=None, plot=False)
            nrm = res.get("normal") or {}
            row["correlation"] = {q: m.get("correlation")
                                  for q, m in (nrm.get("quantities") or {}).items()}
            ba = nrm.get("band_agreement") or {}
            row["width_ratio"] = ba.get("width_ratio")
            row["dem_band_width"] = (res["dem"]["band"] or {}).get("width")
        except (ValueError, KeyError) as err:
            row["compare_error"] = f"{type(err).__name__}: {err}"
        rows.append(row)
    result = {"frame": frame, "reference": reference, "mu": mu, "rows": rows,
              "sizes": [float(d) for d in sizes]}
    atomic_write_text(out / "rev_study.json", json.dumps(jsonable(result), indent=1))
    plot_rev_study(result, out / "rev_study.png")
    return result


def _fit_row(f: dict) -> dict:
    return {k: f.get(k) for k in ("fit_value", "r", "p", "n", "significant", "sign")}


def plot_rev_study(result: dict, path) -> Path:
    """One figure: the fitted μc and B (filled: significant), their r, and the profile
    correlations against the REV size."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    d = np.array([r["rev_size"] for r in rows])
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    for k, (name, label, unit) in enumerate((("mu_c", "μc (skew stress vs φ − ω)", "N/mm²"),
                                             ("couple_modulus", "B (M̄ vs κ in the band)",
                                              "N"))):
        v = np.array([r[name]["fit_value"] if r[name]["fit_value"] is not None else np.nan
                      for r in rows], float)
        sig = np.array([bool(r[name]["significant"]) for r in rows])
        ax[k].plot(d, v, "k-", lw=0.8)
        ax[k].plot(d[sig], v[sig], "ko", label="significant (p < 0.01)")
        ax[k].plot(d[~sig], v[~sig], "o", mfc="white", mec="k", label="not significant")
        ax[k].axhline(0, color="0.6", lw=0.8)
        for x, r in zip(d, rows, strict=True):
            if r[name]["r"] is not None:
                ax[k].annotate(f"r={r[name]['r']:.2f}", (x, v[list(d).index(x)]), fontsize=7,
                               textcoords="offset points", xytext=(3, 4))
        ax[k].set_title(f"fitted {label}", fontsize=9)
        ax[k].set_ylabel(f"[{unit}]")
        ax[k].set_xlabel("REV size d [mean diameters]")
        ax[k].legend(fontsize=7)
        ax[k].grid(alpha=0.3)
    qs = sorted({q for r in rows for q in (r.get("correlation") or {})})
    for q in qs:
        c = [((r.get("correlation") or {}).get(q) or np.nan) for r in rows]
        ax[2].plot(d, c, "o-", ms=3, label=q)
    ax[2].axhline(0.9, color="0.5", ls=":", lw=1)
    ax[2].set_ylim(-1, 1)
    ax[2].set_title("DEM/FEM correlation along the band normals", fontsize=9)
    ax[2].set_xlabel("REV size d [mean diameters]")
    ax[2].set_ylabel("r [-]")
    if qs:
        ax[2].legend(fontsize=6, ncol=2)
    ax[2].grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
