"""Accuracy of the REV stresses against the exact answer: the mean of eq. (17) over
particle-centred REVs of an equilibrated periodic DEM packing, with the polygon and the
tessellation volume, against the virial stress of the whole box, for REV radii d = 1..6
mean diameters (2-d and 3-d); and how exactly the Laguerre cells of loose packings with
rattlers tile their domain. Writes benchmarks/results/homog_rev_accuracy.json and .md.

Packings: tests/homogenisation/homog_helpers.periodic_dem_h5 (the slow test's: 800 discs
at solid fraction 0.86 / 2600 spheres at 0.66, relaxed by `python -m dem` for 6 ms) and
random_packing at fraction 0.55 / 0.35 for the tiling.

    .venv/bin/python benchmarks/homog_rev_accuracy.py [--work DIR] [--sizes 1 2 3 4 5 6]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "homogenisation"))

from homog_helpers import PERIODIC_CASES, periodic_dem_h5, random_packing  # noqa: E402

from benchmarks.dem_common import sample_load, write_results  # noqa: E402
from common.periodic import minimum_image  # noqa: E402
from homogenisation import homogenise_frame, open_dem  # noqa: E402
from homogenisation.tessellation import laguerre_cells  # noqa: E402


def virial(dem, fr):
    lo, hi, per = dem.box
    pp = fr.kind == 0
    a, b = fr.pair[pp, 0], fr.pair[pp, 1]
    branch = minimum_image(fr.x[a] - fr.x[b], np.where(per, hi - lo, 0.0))
    V = np.prod(hi - lo) * (dem.thickness if dem.dim == 2 else 1.0)
    return -np.einsum("ci,cj->ij", fr.force[pp], branch) / V


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=str(Path(tempfile.gettempdir()) / "homog-rev-accuracy"))
    ap.add_argument("--sizes", type=float, nargs="+", default=[1, 2, 3, 4, 5, 6])
    a = ap.parse_args(argv)
    rows, payload = [], {"args": vars(a), "revs": [], "tiling": []}
    for dim in (2, 3):
        path, res = periodic_dem_h5(dim, Path(a.work) / f"periodic{dim}d",
                                    *PERIODIC_CASES[dim])
        if res.returncode != 0:
            print(res.stderr[-2000:], file=sys.stderr)
            return 1
        dem = open_dem(path)
        num = dem.frame_numbers[-1]
        fr = dem.read_frame(num)
        sigma = virial(dem, fr)
        p = -np.trace(sigma) / dim
        pp = fr.pair[fr.kind == 0]
        z = np.bincount(pp.ravel(), minlength=len(fr.x))
        payload["packing"] = payload.get("packing", []) + [dict(
            dim=dim, n=len(fr.x), Z=2.0 * len(pp) / len(fr.x),
            rattlers=float(np.mean(z < dim + 1)), p=p)]
        print(payload["packing"][-1], flush=True)
        for s in a.sizes:
            sample_load()
            r = {}
            for volume in ("polygon", "tessellation"):
                o = homogenise_frame(dem, num, rev_size=s, volume=volume, derived=False,
                                     centres="all" if dim == 2 else "every:20")
                T = o["T"][o["valid"]].mean(0)
                r[volume] = (-np.trace(T) / dim / p, np.abs(T - sigma).max() / p)
            res_f = float(np.median(o["residual_force"][o["valid"]]))
            rows.append([dim, len(fr.x), s, f"{r['polygon'][0]:.4f}",
                         f"{r['tessellation'][0]:.4f}", f"{r['tessellation'][1]:.4f}",
                         f"{res_f:.1e}"])
            payload["revs"].append(dict(dim=dim, rev_size=s, p=p, sigma=sigma.tolist(),
                                        ratio=r, residual=res_f))
            print(rows[-1], flush=True)
        x, rad = random_packing(400 if dim == 2 else 500, dim, seed=3,
                                fraction=0.55 if dim == 2 else 0.35)
        cell = laguerre_cells(x, rad)[3]
        domain = np.prod((x + rad[:, None]).max(0) - (x - rad[:, None]).min(0))
        payload["tiling"].append(dict(dim=dim, n=len(x), sum_over_domain=cell.sum() / domain))
    md = write_results("homog_rev_accuracy", payload,
                       ["dim", "N", "d [mean diam.]", "polygon p_REV/p",
                        "tessellation p_REV/p", "tessellation max|T - sigma|/p",
                        "median eq. (9) residual"], rows)
    lines = [f"\n{q['dim']}-d periodic packing: {q['n']} particles, Z = {q['Z']:.2f}, "
             f"{100 * q['rattlers']:.0f} % with fewer than D + 1 contacts, p = {q['p']:.4g} "
             "N/mm²" for q in payload["packing"]]
    lines += [f"\n{t['dim']}-d loose packing ({t['n']} particles, rattlers): sum of the "
             f"Laguerre cells / domain - 1 = {t['sum_over_domain'] - 1:.1e}"
             for t in payload["tiling"]]
    with md.open("a") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
