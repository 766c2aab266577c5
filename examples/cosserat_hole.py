"""A plate with a hole on your own gmsh mesh: the micropolar stress concentration.

A micropolar (Cosserat) solid with an internal length l comparable to the hole radius a
concentrates stress less than a classical one: Kaloni & Ariman (1967) give

    SCF = (3 + F) / (1 + F),   F = 8 (1 - nu) N^2 / [4 + x^2 + 2 x K0(x) / K1(x)],  x = a N / l,

2.14 for a/l = 1, N = 0.9, nu = 0.3 (the classical Kirsch value is 3). The mesh comes
from a gmsh .geo file with named physical groups; the problem (material, loads) is a TOML
config, exactly as `python -m micropolar_fem run --mesh ... --config ...` takes them.

Run:  python examples/cosserat_hole.py [OUT_DIR]
"""

import sys
from pathlib import Path

import dolfinx_solver  # noqa: F401  (loads the MPI library before dolfinx)

from micropolar_fem.closed_forms import hole_scf
from micropolar_fem.config import load_config
from micropolar_fem.run import run
from micropolar_fem.verification import stress_at_vertex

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
    cfg = load_config(HERE / "hole.toml", mesh_file=msh)   # validated: exit 2 if wrong
    res = run(cfg, out_dir, verbose=False)                 # writes fem.h5 and fields.xdmf
    # the hoop stress at the top of the hole (0, a), where the concentration peaks: the
    # cell-wise stress evaluated at that mesh vertex, averaged over the cells that share it
    m, a, S = cfg["material"], 1.0, cfg["bc"]["traction"][0]
    scf = stress_at_vertex(res.setup.solver, (0.0, a), component=0) / S
    N = (m["mu_c"] / (m["mu"] + m["mu_c"])) ** 0.5
    nu = m["lam"] / (2 * (m["lam"] + m["mu"]))
    exact = hole_scf(a, m["l"], N, nu)
    print(f"{res.n_dofs} dofs: SCF {scf:.4f}, Kaloni-Ariman {exact:.4f} "
          f"({100 * (scf / exact - 1):+.2f} %); classical (Kirsch) 3")
    return {"scf": scf, "exact": exact, "n_dofs": res.n_dofs, "completed": res.completed}


if __name__ == "__main__":
    main(*sys.argv[1:])
