"""Compare a homog.h5 with a fem.h5: band angles, widths and profiles along a cut.

`comparison` reads two files only (docs/file-formats.md), so the fields of any particle
or continuum code can be compared once written in those layouts. This example writes the
minimal files itself: a 40 x 80 mm specimen crossed by one straight shear band, inclined
at 60° in the "DEM" file (rotation phi at jittered REV centres) and at 55° in the "FEM"
file (accumulated plastic strain on a 0.5 mm grid), both of FWHM 4 mm through the same
point. The comparison must find both bands and report their angle difference, 5°.

Run:  python examples/compare_two_files.py [OUT_DIR]
Then: python -m comparison run OUT_DIR/homog.h5 OUT_DIR/fem.h5 --cut normal
"""

import json
import math
import sys
from pathlib import Path

import h5py
import numpy as np

from comparison.cli import main as compare_cli

W, H, CENTRE, FWHM = 40.0, 80.0, (20.0, 40.0), 4.0   # mm
STRAIN = 0.10                                        # the axial strain of both states


def band(x: np.ndarray, angle_deg: float) -> dict:
    """Fields of a band of slip Gamma and rotation Phi with a Gaussian profile g across it."""
    t = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    n = np.array([t[1], -t[0]])
    sigma = FWHM / (2 * math.sqrt(2 * math.log(2)))
    d = (x - CENTRE) @ n                              # distance from the centre line
    g = np.exp(-0.5 * (d / sigma) ** 2)
    eps = 0.05 * g[:, None, None] * np.outer(t, n)    # eps_ij = u_i,j (+ e_ij3 phi)
    phi = 0.02 * g
    eps[:, 0, 1] += phi
    eps[:, 1, 0] -= phi
    kappa = (phi * -d / sigma**2)[:, None] * n        # grad phi
    sym, skw = 0.5 * (eps + eps.transpose(0, 2, 1)), 0.5 * (eps - eps.transpose(0, 2, 1))
    T = 160.0 * sym + 40.0 * skw                      # 2 mu sym + 2 mu_c skw (lam = 0)
    return {"phi": phi, "eps": eps, "kappa": kappa, "T": T, "M": 5.0 * kappa,
            "eps_p_eq": 0.1 * g}


def write_homog_h5(path: Path, angle_deg: float) -> Path:
    """One frame of REVs at jittered lattice points (what homogenisation writes, minimal)."""
    rng = np.random.default_rng(0)
    X, Y = np.meshgrid(np.arange(0.5, W, 1.0), np.arange(0.5, H, 0.866))
    x = np.column_stack([X.ravel(), Y.ravel()]) + 0.1 * rng.uniform(-1, 1, (X.size, 2))
    f = band(x, angle_deg)
    with h5py.File(path, "w") as h:
        h.attrs.update(format_version="homog-1.0", dim=2, rev_size=1.0, rev_radius=1.0)
        g = h.create_group("frames/000001")
        g.attrs["axial_strain"] = STRAIN
        g["x"] = x                                    # REV centroids (R, 2)
        g["valid"] = np.ones(len(x), bool)
        g["phi"] = f["phi"][:, None]
        for key in ("T", "eps", "kappa"):
            g[key] = f[key]
        g["Mbar"] = f["M"]                            # the couple stress of eq. (17)
        g["M"] = f["M"]
    return path


def write_fem_h5(path: Path, angle_deg: float, spacing: float = 0.5) -> Path:
    """One step of fields on a regular grid of points (what micropolar_fem writes, minimal)."""
    X, Y = np.meshgrid(np.arange(0.0, W + 1e-9, spacing), np.arange(0.0, H + 1e-9, spacing))
    x = np.column_stack([X.ravel(), Y.ravel()])
    f = band(x, angle_deg)
    with h5py.File(path, "w") as h:
        h.attrs.update(format_version="1", dim=2, width=W, height=H)
        h["points"] = x
        h["points"].attrs["spacing"] = spacing
        g = h.create_group("steps/000001")
        g.attrs["axial_strain"] = STRAIN
        g["u"] = np.zeros_like(x)                     # no deformation: current = reference
        for key in ("phi", "T", "M", "eps", "kappa", "eps_p_eq"):
            g[key] = f[key]
    return path


def main(out_dir: str | Path = "results/examples/compare") -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    homog = write_homog_h5(out_dir / "homog.h5", 60.0)
    fem = write_fem_h5(out_dir / "fem.h5", 55.0)
    status = compare_cli(["run", str(homog), str(fem), "--out", str(out_dir / "comparison")])
    metrics = json.loads((out_dir / "comparison" / "metrics.json").read_text())
    agreement = metrics["band_agreement"]
    print(f"exit status {status}; DEM band {metrics['dem']['band']['angle_deg']:.2f}°, "
          f"FEM band {metrics['fem']['band']['angle_deg']:.2f}°, difference "
          f"{agreement['angle_difference_deg']:.2f}° (set: 5°); figures in {out_dir}")
    return {"status": status, "metrics": metrics}


if __name__ == "__main__":
    main(*sys.argv[1:])
