"""gmsh meshes: the biaxial specimen, the plate with a hole, and user .msh files.

Physical-group convention for user meshes (names, not numbers, are the contract):

| group            | dim | condition                                                        |
|------------------|-----|------------------------------------------------------------------|
| `domain`         | 2   | the body (any name works; all 2-d groups form the body)          |
| `fixed`          | 1   | u1 = u2 = 0 (phi free unless `bc.fixed_phi` is a number)         |
| `load`           | 1   | prescribed displacement `bc.load_u` (u1, u2; "free" components)  |
| `traction`       | 1   | traction vector `bc.traction` plus normal pressure `bc.pressure` |
| `couple_traction`| 1   | couple traction m_i n_i = `bc.couple_traction`                   |
| `symmetry_x`     | 1   | mirror plane x = const: u1 = 0, phi = 0                          |
| `symmetry_y`     | 1   | mirror plane y = const: u2 = 0, phi = 0                          |

phi vanishes on a mirror plane because the micro-rotation is a pseudo-scalar: reflection
maps phi to -phi.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mpi4py import MPI

from common.config import ConfigError

BOUNDARY_GROUPS = ("fixed", "load", "traction", "couple_traction", "symmetry_x", "symmetry_y")
BIAXIAL_GROUPS = {"bottom": 1, "top": 2, "left": 3, "right": 4}


def _gmsh():
    import gmsh

    if not gmsh.isInitialized():
        gmsh.initialize(["-noenv"])
    # options are global to the gmsh session: the sizes of an earlier mesh (rectangle_mesh
    # sets Mesh.MeshSizeMin/Max) would bound the next one; a hole mesh made after a biaxial
    # one came out the same for every h_hole
    gmsh.option.restoreDefaults()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("m")
    return gmsh


def _to_dolfinx(gmsh, comm):
    from dolfinx.io import gmsh as gmshio

    data = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=2)
    if comm.rank == 0:
        gmsh.model.remove()
    return data


def rectangle_mesh(width: float, height: float, h: float, comm=MPI.COMM_WORLD,
                   structured: bool = False):
    """Biaxial specimen [0, W] x [0, H], triangles of size h; facet groups of BIAXIAL_GROUPS.

    `structured` gives a regular mesh with alternating diagonals; its element edges are a
    preferred band direction, so the unstructured (Frontal-Delaunay) mesh is the default.
    """
    gmsh = _gmsh()
    if comm.rank == 0:
        occ = gmsh.model.occ
        occ.addRectangle(0, 0, 0, width, height)
        occ.synchronize()
        curves = gmsh.model.getEntities(1)
        for name, tag in BIAXIAL_GROUPS.items():
            ids = []
            for _, c in curves:
                x = gmsh.model.occ.getCenterOfMass(1, c)
                if ((name == "bottom" and abs(x[1]) < 1e-9 * height)
                        or (name == "top" and abs(x[1] - height) < 1e-9 * height)
                        or (name == "left" and abs(x[0]) < 1e-9 * width)
                        or (name == "right" and abs(x[0] - width) < 1e-9 * width)):
                    ids.append(c)
            gmsh.model.addPhysicalGroup(1, ids, tag, name=name)
        gmsh.model.addPhysicalGroup(2, [1], 10, name="domain")
        if structured:
            for _, c in curves:
                bb = gmsh.model.getBoundingBox(1, c)  # xmin, ymin, zmin, xmax, ymax, zmax
                length = max(bb[3] - bb[0], bb[4] - bb[1])
                gmsh.model.mesh.setTransfiniteCurve(c, max(2, round(length / h) + 1))
            gmsh.model.mesh.setTransfiniteSurface(1, arrangement="Alternate")
        gmsh.option.setNumber("Mesh.MeshSizeMin", h)
        gmsh.option.setNumber("Mesh.MeshSizeMax", h)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.model.mesh.generate(2)
    return _to_dolfinx(gmsh, comm)


def plate_with_hole_mesh(a: float, R: float, h_hole: float, h_far: float, grading: float = 1.0,
                         comm=MPI.COMM_WORLD, order: int = 1,
                         msh_file: str | Path | None = None):
    """Quarter plate [0, R]^2 minus the disc r < a, graded from h_hole at the hole to h_far.

    Groups: `symmetry_x` (x = 0), `symmetry_y` (y = 0), `traction` (x = R, loaded),
    `free` (y = R and the hole). Mesh size h(r) = h_hole (1 + grading (r - a)/a), capped.
    `order` 2 gives curved (6-node) triangles on the hole; `msh_file` also writes the gmsh
    mesh there (input for `python -m micropolar_fem run --mesh`).
    """
    gmsh = _gmsh()
    if comm.rank == 0:
        occ = gmsh.model.occ
        sq = occ.addRectangle(0, 0, 0, R, R)
        disc = occ.addDisk(0, 0, 0, a, a)
        occ.cut([(2, sq)], [(2, disc)])
        occ.synchronize()
        groups = {"symmetry_x": [], "symmetry_y": [], "traction": [], "free": []}
        hole = []
        for _, c in gmsh.model.getEntities(1):
            x = occ.getCenterOfMass(1, c)
            if abs(x[0]) < 1e-9 * R:
                groups["symmetry_x"].append(c)
            elif abs(x[1]) < 1e-9 * R:
                groups["symmetry_y"].append(c)
            elif abs(x[0] - R) < 1e-9 * R:
                groups["traction"].append(c)
            else:
                groups["free"].append(c)
                if np.hypot(x[0], x[1]) < 2 * a:
                    hole.append(c)
        for k, (name, ids) in enumerate(groups.items(), start=1):
            gmsh.model.addPhysicalGroup(1, ids, k, name=name)
        gmsh.model.addPhysicalGroup(2, [s for _, s in gmsh.model.getEntities(2)], 10,
                                    name="domain")
        fd = gmsh.model.mesh.field.add("Distance")
        gmsh.model.mesh.field.setNumbers(fd, "CurvesList", hole)
        gmsh.model.mesh.field.setNumber(fd, "Sampling", 400)
        fm = gmsh.model.mesh.field.add("MathEval")
        gmsh.model.mesh.field.setString(
            fm, "F", f"Min({h_hole} * (1 + {grading} * F{fd} / {a}), {h_far})")
        gmsh.model.mesh.field.setAsBackgroundMesh(fm)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
        gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.model.mesh.generate(2)
        if order > 1:
            gmsh.model.mesh.setOrder(order)
        if msh_file is not None:
            gmsh.write(str(msh_file))
    return _to_dolfinx(gmsh, comm)


MAX_ORDER = 2  # XDMF output and the P2 displacement take geometry up to second order


def msh_physical_names(path: str | Path) -> dict[str, tuple[int, int]]:
    """Physical groups of a .msh file {name: (dim, tag)}, read without building a mesh; a
    mesh whose 2-d elements are of an order above MAX_ORDER is refused."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("mesh", str(path), "an existing gmsh .msh file")
    import gmsh

    init = not gmsh.isInitialized()
    if init:
        gmsh.initialize(["-noenv"])
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        gmsh.open(str(path))
        out = {gmsh.model.getPhysicalName(d, t): (d, t) for d, t in gmsh.model.getPhysicalGroups()}
        order = max((gmsh.model.mesh.getElementProperties(t)[2]
                     for t in gmsh.model.mesh.getElementTypes(2)), default=1)
        gmsh.model.remove()
    except Exception as err:  # gmsh raises bare Exceptions on unreadable files
        raise ConfigError("mesh", str(path), f"a readable gmsh .msh file ({err})") from err
    finally:
        if init:
            gmsh.finalize()
    if order > MAX_ORDER:
        raise ConfigError("mesh", str(path), f"a mesh of order 1 or {MAX_ORDER} (its triangles "
                          f"have order {order})")
    return out


def check_user_groups(names: dict[str, tuple[int, int]], path: str) -> None:
    """A user mesh needs a 2-d group and at least one support among the named 1-d groups."""
    if not any(d == 2 for d, _ in names.values()):
        raise ConfigError("mesh", path, "a mesh with a 2-d physical group (the body)")
    bnames = {n for n, (d, _) in names.items() if d == 1}
    supports = {"fixed", "load", "symmetry_x", "symmetry_y"}
    if not bnames & supports:
        raise ConfigError("mesh", path, "1-d physical groups including at least one of "
                          + ", ".join(sorted(supports)) + f" (found: {sorted(bnames) or 'none'})")


def bounding_box(msh) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) corner of the mesh over all ranks (the same on every rank)."""
    x = msh.geometry.x[:, :2]
    lo, hi = np.empty(2), np.empty(2)
    # the buffer reductions: the pickled allreduce compares whole arrays with MIN / MAX
    msh.comm.Allreduce(np.ascontiguousarray(x.min(axis=0)), lo, op=MPI.MIN)
    msh.comm.Allreduce(np.ascontiguousarray(x.max(axis=0)), hi, op=MPI.MAX)
    return lo, hi


def read_msh(path: str | Path, comm=MPI.COMM_WORLD):
    from dolfinx.io import gmsh as gmshio

    return gmshio.read_from_msh(str(path), comm, 0, gdim=2)
