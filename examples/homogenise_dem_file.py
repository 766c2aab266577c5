"""Homogenise a dem.h5 written by your own DEM code: the minimal file, then the stresses.

`homogenisation` reads DEM output only through the dem.h5 contract (docs/file-formats.md),
so any DEM code can feed it. This example writes the smallest file it accepts: a hexagonal
lattice of 1 mm discs carrying the contact forces of a uniform stress sigma, then
homogenises one REV of k rings around the centre grain (REV radius d = k diameters).

Closed forms (docs/homogenisation.md): the paper's REV volume (the polygon through the
boundary centres, eq. 17) overestimates the stress of a hexagonal lattice by a shell
effect, <T> = (1 + 1/(3k)) sigma exactly; the contact-associated tessellation volume
gives <T> = sigma.

Run:  python examples/homogenise_dem_file.py [OUT_DIR]      (units: mm, N, s, tonne)
Then: python -m homogenisation run OUT_DIR/lattice.h5 --rev-size 2
"""

import sys
from pathlib import Path

import h5py
import numpy as np

from homogenisation import homogenise_frame

D = 1.0                                      # grain diameter, mm
H = 1.0                                      # 2-d out-of-plane thickness, mm
SIGMA = np.array([[-2.0, 0.4], [0.4, -1.0]])  # N/mm², tension positive


def lattice(n: int = 25) -> np.ndarray:
    """Centres of an n x n hexagonal lattice of touching discs, centred on the origin."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x = np.stack([(i + 0.5 * (j % 2)) * D, j * D * np.sqrt(3) / 2], -1).reshape(-1, 2)
    return x - x.mean(0)


def uniform_stress_contacts(x: np.ndarray):
    """Contact rows (pair, force on the first grain, contact point) of the stress SIGMA.

    With the cell area A = sqrt(3)/2 D^2 per grain and three contacts per grain,
    f_ab = -(2 A H / (3 D)) SIGMA n_ab (n_ab the unit branch vector from b to a) gives the
    Love-Weber stress -(1/V) sum f_ab (x) (x_a - x_b) = SIGMA, and every grain away from
    the lattice's edge is in force and moment equilibrium."""
    dist = np.linalg.norm(x[:, None] - x[None], axis=2)
    a, b = np.nonzero(np.triu(np.abs(dist - D) < 1e-9))
    n = (x[a] - x[b]) / D
    area = np.sqrt(3) / 2 * D**2
    force = -(2 * area * H / (3 * D)) * n @ SIGMA.T
    return np.stack([a, b], 1), force, 0.5 * (x[a] + x[b])


def write_dem_h5(path: Path, x: np.ndarray, pair, force, point) -> Path:
    """The minimum the dem.h5 reader needs (a full file has more: docs/file-formats.md)."""
    with h5py.File(path, "w") as f:
        f.attrs["format_version"] = "dem-1.0"
        f.attrs["dim"] = 2
        f.attrs["thickness"] = H
        f["particles/radius"] = np.full(len(x), 0.5 * D)
        frame = f.create_group("frames/000000")
        frame["x"] = x
        frame["phi"] = np.zeros((len(x), 1))            # accumulated rotation
        frame["pair"] = pair                           # (C, 2): grain ids; < 0: a wall
        frame["force"] = force                         # (C, 2): on the first grain
        frame["point"] = point                         # (C, 2): contact point
        frame["kind"] = np.zeros(len(pair), np.uint8)  # 0: grain-grain contact
    return path


def main(out_dir: str | Path = "results/examples") -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    x = lattice()
    path = write_dem_h5(out_dir / "lattice.h5", x, *uniform_stress_contacts(x))
    centre = int(np.argmin(np.linalg.norm(x, axis=1)))
    rows = []
    for k in (1, 2, 3):
        res = {vol: homogenise_frame(path, 0, rev_size=k, centres=[centre], volume=vol)
               for vol in ("polygon", "tessellation")}
        ratio = {vol: float(r["T"][0, 0, 0] / SIGMA[0, 0]) for vol, r in res.items()}
        rows.append({"k": k, "n_particles": int(res["polygon"]["n_particles"][0]),
                     "T_polygon": res["polygon"]["T"][0], "T_tessellation":
                     res["tessellation"]["T"][0], "ratio_polygon": ratio["polygon"],
                     "closed_form": 1 + 1 / (3 * k), "ratio_tessellation": ratio["tessellation"]})
        print(f"k = {k}: {rows[-1]['n_particles']:3d} grains, <T>/sigma polygon "
              f"{ratio['polygon']:.12f} (closed form {1 + 1 / (3 * k):.12f}), tessellation "
              f"{ratio['tessellation']:.12f}")
    return {"rows": rows, "sigma": SIGMA, "path": path}


if __name__ == "__main__":
    main(*sys.argv[1:])
