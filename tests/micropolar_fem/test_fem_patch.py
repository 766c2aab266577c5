"""Patch tests on an unstructured mesh: states the P2/P1 space contains are reproduced
exactly (to round-off), through Dirichlet data and through the .msh group convention."""

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI

from micropolar_fem import elastic
from micropolar_fem import mesh as meshes
from micropolar_fem.config import build_config
from micropolar_fem.material import Material
from micropolar_fem.problems import mesh_setup
from micropolar_fem.solver import CosseratSolver

LAM, MU, MUC, L = 1200.0, 800.0, 300.0, 0.7


def _mat():
    return Material(elastic.constitutive_update, elastic.pack_params(LAM, MU, MUC, L),
                    elastic.HISTORY_SIZE)


def test_affine_patch_reproduces_uniform_stress():
    """u affine, phi = macro-rotation: uniform symmetric stress, no couple stress."""
    data = meshes.rectangle_mesh(3.0, 2.0, 0.45, MPI.COMM_WORLD)
    msh = data.mesh
    s = CosseratSolver(msh, _mat(), data.facet_tags)
    G = np.array([[1.0e-3, -2.0e-3], [0.5e-3, -1.5e-3]])  # grad u
    phi0 = 0.5 * (G[1, 0] - G[0, 1])  # = macro rotation: skw(eps) = 0
    msh.topology.create_connectivity(1, 2)
    import dolfinx.mesh as dm

    facets = dm.exterior_facet_indices(msh.topology)
    for comp, fn in (("u1", lambda x: G[0, 0] * x[0] + G[0, 1] * x[1]),
                     ("u2", lambda x: G[1, 0] * x[0] + G[1, 1] * x[1])):
        i = 0 if comp == "u1" else 1
        Vc, _ = s.W.sub(0).sub(i).collapse()
        g = fem.Function(Vc)
        g.interpolate(fn)
        dofs = fem.locate_dofs_topological((s.W.sub(0).sub(i), Vc), 1, facets)
        s.bcs.append(fem.dirichletbc(g, dofs, s.W.sub(0).sub(i)))
    s.add_dirichlet(facets, "phi", phi0)
    s.finalize()
    r = s.newton()
    assert r.converged
    e_exact = np.array([G[0, 0], G[1, 1], G[0, 1] + phi0, G[1, 0] - phi0, 0, 0])
    assert np.allclose(s.strain(), e_exact, atol=1e-12)
    C = elastic.elastic_tangent(s.material.params)
    assert np.allclose(s.stress(), C @ e_exact, atol=1e-9)
    assert np.allclose(s.stress()[:, 2], s.stress()[:, 3], atol=1e-9)  # T symmetric


@pytest.fixture(scope="module")
def uniaxial_msh(tmp_path_factory):
    """Square with groups symmetry_x (x=0), symmetry_y (y=0), traction (x=1), domain."""
    import gmsh

    path = tmp_path_factory.mktemp("patch") / "square.msh"
    gmsh.initialize(["-noenv"])
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("sq")
    gmsh.model.occ.addRectangle(0, 0, 0, 1, 1)
    gmsh.model.occ.synchronize()
    names = {}
    for _, c in gmsh.model.getEntities(1):
        x = gmsh.model.occ.getCenterOfMass(1, c)
        key = ("symmetry_x" if abs(x[0]) < 1e-9 else "symmetry_y" if abs(x[1]) < 1e-9
               else "traction" if abs(x[0] - 1) < 1e-9 else "top")
        names.setdefault(key, []).append(c)
    for k, (n, ids) in enumerate(names.items(), start=1):
        gmsh.model.addPhysicalGroup(1, ids, k, name=n)
    gmsh.model.addPhysicalGroup(2, [1], 10, name="domain")
    gmsh.option.setNumber("Mesh.MeshSizeMax", 0.23)
    gmsh.model.mesh.generate(2)
    gmsh.write(str(path))
    gmsh.finalize()
    return path


def test_uniaxial_traction_patch_through_group_convention(uniaxial_msh):
    S = 3.0
    cfg = build_config({"problem": "mesh", "mesh": {"file": str(uniaxial_msh)},
                        "material": {"model": "elastic", "lam": LAM, "mu": MU, "mu_c": MUC,
                                     "l": L, "p0": 0.0},
                        "bc": {"traction": [S, 0.0]}})
    st = mesh_setup(cfg)
    st.set_load(1.0)
    r = st.solver.newton()
    assert r.converged
    s = st.solver.stress()
    assert np.allclose(s, [S, 0, 0, 0, 0, 0], atol=1e-9 * S)
    # plane strain: eps11 = S (lam + 2 mu) / (4 mu (lam + mu)), eps22 = -lam/(lam+2mu) eps11
    e11 = S * (LAM + 2 * MU) / (4 * MU * (LAM + MU))
    assert np.allclose(st.solver.strain()[:, 0], e11, rtol=1e-9)
    assert np.allclose(st.solver.strain()[:, 1], -LAM / (LAM + 2 * MU) * e11, rtol=1e-9)
    _, phi = ufl.split(st.solver.w)
    assert abs(fem.assemble_scalar(fem.form(phi**2 * ufl.dx))) < 1e-24


def test_mesh_sizes_do_not_leak_from_one_mesh_to_the_next():
    """gmsh options are global to its session: a hole mesh made after a coarse rectangle
    must be the mesh it is when made alone (the rectangle's size bounds once capped it)."""
    def cells(data):
        return data.mesh.topology.index_map(2).size_global

    alone = cells(meshes.plate_with_hole_mesh(1.0, 8.0, 0.1, 2.0))
    meshes.rectangle_mesh(3.0, 2.0, 1.5, MPI.COMM_WORLD)
    after = cells(meshes.plate_with_hole_mesh(1.0, 8.0, 0.1, 2.0))
    finer = cells(meshes.plate_with_hole_mesh(1.0, 8.0, 0.05, 2.0))
    assert after == alone and finer > 2 * alone
