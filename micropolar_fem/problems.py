"""Boundary-value problems on top of `CosseratSolver`: the biaxial test and user meshes.

A `Setup` bundles the solver, `set_load(t)` for the load factor t in [0, 1], `measure()`
giving one load-curve row after a converged step, sampling points and the fem.h5 root
attributes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from common.config import ConfigError
from micropolar_fem import elastic
from micropolar_fem import mesh as meshes
from micropolar_fem.config import check_sampling_grid
from micropolar_fem.material import Material
from micropolar_fem.solver import CosseratSolver


@dataclass
class Setup:
    solver: CosseratSolver
    set_load: Callable[[float], None]
    measure: Callable[[], dict]
    points: np.ndarray
    spacing: float
    attrs: dict = field(default_factory=dict)
    time_scale: float = 1.0  # pseudo-time per unit load factor (biaxial: the axial strain)


def make_material(cfg: dict) -> Material:
    """The contract kernel with the config's parameters, plus the weak zone if any."""
    m = cfg["material"]
    if m["model"] == "elastic":
        params = elastic.pack_params(m["lam"], m["mu"], m["mu_c"], m["l"], m["p0"])
        return Material(elastic.constitutive_update, params, elastic.HISTORY_SIZE, name="elastic")
    from micropolar_fem import return_map
    from micropolar_fem.config import ehlers_params
    from micropolar_fem.ehlers import P_DTAU

    mat = Material(return_map.constitutive_update, ehlers_params(cfg).pack(),
                   return_map.HISTORY_SIZE, name="ehlers", time_slot=P_DTAU)
    return mat


def _weak_zone(cfg: dict, mat: Material) -> None:
    """Localisation trigger: friction parameters scaled by trigger.factor in the square of
    side trigger.size at the top-left corner, where the DEM band starts (paper §2.3)."""
    size = cfg["trigger"]["size"]
    if size <= 0 or mat.name != "ehlers":
        return
    from micropolar_fem.config import ehlers_params

    H = cfg["geometry"]["height"]

    def inside(x):
        return (x[:, 0] <= size) & (x[:, 1] >= H - size)

    mat.zones.append((inside, ehlers_params(cfg, weak=True).pack()))


def _phi_value(v):
    return None if v == "free" else float(v)


def biaxial_setup(cfg: dict, comm=MPI.COMM_WORLD) -> Setup:
    """docs/design.md §6: rough rigid platens (u1 = 0; u2 = 0 at the bottom, prescribed at the
    top; phi = bc.platen_phi or free), lateral traction -p n, initial isotropic state -p."""
    g = cfg["geometry"]
    W, H, h = g["width"], g["height"], g["h"]
    p = cfg["material"]["p0"]
    data = meshes.rectangle_mesh(W, H, h, comm, structured=g["structured"])
    msh, ft = data.mesh, data.facet_tags
    mat = make_material(cfg)
    _weak_zone(cfg, mat)
    s = CosseratSolver(msh, mat, ft, cfg["solver"]["quadrature_degree"],
                       cfg["solver"]["linear_solver"])
    tag = meshes.BIAXIAL_GROUPS
    bottom, top = ft.find(tag["bottom"]), ft.find(tag["top"])
    u_top = fem.Constant(msh, PETSc.ScalarType(0.0))
    for facets, grp in ((bottom, "bottom"), (top, "top")):
        if grp == "bottom" or cfg["bc"]["top_platen"] == "rough":
            s.add_dirichlet(facets, "u1", 0.0, grp)
        s.add_dirichlet(facets, "u2", u_top if grp == "top" else 0.0, grp)
        phi = _phi_value(cfg["bc"]["platen_phi"])
        if phi is not None:
            s.add_dirichlet(facets, "phi", phi, grp)
    n = ufl.FacetNormal(msh)
    for side in ("left", "right"):
        s.add_traction(tag[side], -p * n)
    s.finalize()
    d_end = cfg["loading"]["axial_strain"] * H

    def set_load(t):
        u_top.value = -t * d_end

    u, _ = ufl.split(s.w)
    lat = fem.form(u[0] * s.ds(tag["right"]) - u[0] * s.ds(tag["left"]))
    vol = fem.form(ufl.div(u) * s.dx)

    def measure():
        R = s.reaction("top")
        lateral = comm.allreduce(fem.assemble_scalar(lat)) / (H * W)
        volumetric = comm.allreduce(fem.assemble_scalar(vol)) / (W * H)
        return {"axial_strain": -float(u_top.value) / H, "axial_stress": -R["u2"] / W,
                "lateral_strain": lateral, "volumetric_strain": volumetric}

    sp = cfg["output"]["grid_spacing"]
    xs = np.arange(sp / 2, W, sp)
    ys = np.arange(sp / 2, H, sp)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    attrs = {"dim": 2, "width": W, "height": H, "pressure": p,
             "internal_length": cfg["material"]["l"], "problem": "biaxial",
             "grid_shape": (len(ys), len(xs))}
    return Setup(s, set_load, measure, pts, sp, attrs, time_scale=cfg["loading"]["axial_strain"])


def mesh_setup(cfg: dict, comm=MPI.COMM_WORLD) -> Setup:
    """A user .msh with the group convention of `micropolar_fem.mesh` (all loads ramp with t)."""
    path = cfg["mesh"]["file"]
    names = meshes.msh_physical_names(path) if comm.rank == 0 else None
    names = comm.bcast(names, root=0)
    meshes.check_user_groups(names, path)
    data = meshes.read_msh(path, comm)
    msh, ft = data.mesh, data.facet_tags
    groups = {k: v.tag for k, v in data.physical_groups.items() if v.dim == 1}
    mat = make_material(cfg)
    s = CosseratSolver(msh, mat, ft, cfg["solver"]["quadrature_degree"],
                       cfg["solver"]["linear_solver"])
    bc = cfg["bc"]
    load = fem.Constant(msh, PETSc.ScalarType(0.0))
    load_vals = []  # (Constant, final value) of the prescribed displacements
    if "fixed" in groups:
        f = ft.find(groups["fixed"])
        s.add_dirichlet(f, "u1", 0.0, "fixed")
        s.add_dirichlet(f, "u2", 0.0, "fixed")
        if _phi_value(bc["fixed_phi"]) is not None:
            s.add_dirichlet(f, "phi", _phi_value(bc["fixed_phi"]), "fixed")
    if "load" in groups:
        f = ft.find(groups["load"])
        for k, comp in enumerate(("u1", "u2")):
            if bc["load_u"][k] != "free":
                val = fem.Constant(msh, PETSc.ScalarType(0.0))
                s.add_dirichlet(f, comp, val, "load")
                load_vals.append((val, float(bc["load_u"][k])))
    for name, comp in (("symmetry_x", "u1"), ("symmetry_y", "u2")):
        if name in groups:
            f = ft.find(groups[name])
            s.add_dirichlet(f, comp, 0.0, name)
            s.add_dirichlet(f, "phi", 0.0, name)
    if "traction" in groups:
        n = ufl.FacetNormal(msh)
        t = ufl.as_vector(bc["traction"]) - bc["pressure"] * n
        s.add_traction(groups["traction"], load * t)
    if "couple_traction" in groups:
        s.add_couple_traction(groups["couple_traction"], load * bc["couple_traction"])
    if not s.bcs:
        raise ConfigError("mesh", path, "a support: groups fixed, load or symmetry_*")
    s.finalize()

    def set_load(t):
        load.value = t
        for c, v in load_vals:
            c.value = t * v

    grp = "load" if "load" in s.bc_groups else next(iter(s.bc_groups))

    def measure():
        R = s.reaction(grp)
        return {"reaction_x": R.get("u1", 0.0), "reaction_y": R.get("u2", 0.0)}

    lo, hi = meshes.bounding_box(msh)
    sp = cfg["output"]["grid_spacing"]
    check_sampling_grid(hi - lo, sp)
    xs, ys = np.arange(lo[0] + sp / 2, hi[0], sp), np.arange(lo[1] + sp / 2, hi[1], sp)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    attrs = {"dim": 2, "width": float(hi[0] - lo[0]), "height": float(hi[1] - lo[1]),
             "pressure": float(bc["pressure"]), "internal_length": cfg["material"]["l"],
             "problem": "mesh", "grid_shape": (len(ys), len(xs))}
    return Setup(s, set_load, measure, pts, sp, attrs)
