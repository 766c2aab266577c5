"""A plate with a hole on your own gmsh mesh: the micropolar stress concentration.

A micropolar (Cosserat) solid with an internal length l comparable to the hole radius a
concentrates stress less than a classical one: Kaloni & Ariman (1967) give

    SCF = (3 + F) / (1 + F),   F = 8 (1 - nu) N^2 / [4 + x^2 + 2 x K0(x) / K1(x)],  x = a N / l,

2.14 for a/l = 1, N = 0.9, nu = 0.3 (the classical Kirsch value is 3). The mesh comes
from a gmsh .geo file with named physical groups; the problem (material, loads, the probes
that record the stress where it matters) is a TOML config, run by
`python -m micropolar_fem run --mesh ... --config ...`.

Run:  python examples/cosserat_hole.py [OUT_DIR]
"""

import sys
from pathlib import Path

import dolfinx_solver  # noqa: F401  (loads the MPI library before dolfinx)
import h5py

from micropolar_fem.__main__ import main as fem_cli
from micropolar_fem.closed_forms import hole_scf
from micropolar_fem.config import load_config

HERE = Path(__file__).resolve().parent / "cosserat_hole"


def make_mesh(geo: Path, msh: Path) -> Path:
    """gmsh .geo -> .msh (the same as `gmsh -2 GEO -o MSH` on the command line)."""
    import gmsh

    started = not gmsh.isInitialized()
    if started:
        gmsh.initialize(["-noenv"])
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.open(str(geo))
    gmsh.model.mesh.generate(2)
    gmsh.write(str(msh))
    gmsh.model.remove()
    if started:
        gmsh.finalize()
    return msh


def main(out_dir: str | Path = "results/examples/hole") -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    msh = make_mesh(HERE / "plate_with_hole.geo", out_dir / "plate_with_hole.msh")
    # python -m micropolar_fem run --mesh MSH --config hole.toml --out OUT/run
    status = fem_cli(["run", "--mesh", str(msh), "--config", str(HERE / "hole.toml"),
                      "--out", str(out_dir / "run"), "--quiet"])
    # the hoop stress at the top of the hole (0, a), where the concentration peaks: the
    # `edge` probe of hole.toml, T11 of the last step
    with h5py.File(out_dir / "run" / "fem.h5") as f:
        n_dofs = int(f.attrs["n_dofs"])
        t11 = float(f["probes/edge/T"][-1, 0, 0, 0])
        ligament = f["probes/ligament/T"][-1][:, 0, 0]
    cfg = load_config(HERE / "hole.toml", mesh_file=msh)
    m, a, S = cfg["material"], 1.0, cfg["bc"]["traction"][0]
    N = (m["mu_c"] / (m["mu"] + m["mu_c"])) ** 0.5
    nu = m["lam"] / (2 * (m["lam"] + m["mu"]))
    scf, exact = t11 / S, hole_scf(a, m["l"], N, nu)
    print(f"{n_dofs} dofs: SCF {scf:.4f}, Kaloni-Ariman {exact:.4f} "
          f"({100 * (scf / exact - 1):+.2f} %); classical (Kirsch) 3; T11 along the "
          f"ligament {ligament.round(3).tolist()}")
    return {"scf": scf, "exact": exact, "n_dofs": n_dofs, "completed": status == 0}


if __name__ == "__main__":
    main(*sys.argv[1:])
