"""Elastic verification problems against closed forms (used by tests and benchmarks).

- `hole_problem`: quarter plate with a hole under uniaxial tension, the stress
  concentration at (0, a) against Mindlin / Kaloni-Ariman (`closed_forms.hole_scf`).
- `shear_layer_problem`: the layer with clamped rotation against `closed_forms.shear_layer`.
"""

from __future__ import annotations

import time

import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh
from mpi4py import MPI

from micropolar_fem import closed_forms, elastic
from micropolar_fem.material import Material
from micropolar_fem.mesh import plate_with_hole_mesh
from micropolar_fem.output import PointSampler
from micropolar_fem.solver import CosseratSolver


def elastic_material(mu: float, nu: float, N: float, l: float) -> Material:
    """Elastic kernel from engineering constants: nu (plane strain), N^2 = mu_c/(mu+mu_c)."""
    lam = 2 * mu * nu / (1 - 2 * nu)
    mu_c = mu * N**2 / (1 - N**2)
    return Material(elastic.constitutive_update, elastic.pack_params(lam, mu, mu_c, l),
                    elastic.HISTORY_SIZE, name="elastic")


def stress_at_point(solver: CosseratSolver, point) -> np.ndarray:
    """The stress T (2 x 2) at a point, as a probe reads it (`output.PointSampler`, rule
    "linear": exact for the elastic P2/P1 solution on straight-sided cells; on a vertex or
    edge the mean over the cells that hold it); the same array on every rank."""
    vals = PointSampler(solver, np.asarray([point], dtype=float), rule="linear").sample()
    return solver.comm.bcast(vals["T"][0] if vals is not None else None, root=0)


def hole_problem(a: float = 1.0, l: float = 1.0, N: float = 0.9, nu: float = 0.3,
                 mu: float = 1000.0, h_hole: float = 0.1, R: float = 60.0,
                 grading: float = 0.5, h_far: float = 6.0, comm=MPI.COMM_WORLD,
                 order: int = 1) -> dict:
    """SCF = T11(0, a) / S of a quarter model (symmetry: u1 = phi = 0 on x = 0, u2 = phi = 0
    on y = 0) of the plate [0, R]^2 with a hole of radius a, traction S e1 on x = R;
    `order` 2: a second-order (curved) mesh.

    R = 60 a: the finite plate shifts the SCF by O((a/R)^2); measured, the error levels off
    at +0.04 % (+0.036 to +0.048 % at h = 0.025 a, benchmarks/results/fem_hole_scf.md), far
    below the 0.5 % target.
    """
    t0 = time.perf_counter()
    data = plate_with_hole_mesh(a, R, h_hole, h_far, grading, comm, order=order)
    msh, ft, pg = data.mesh, data.facet_tags, data.physical_groups
    s = CosseratSolver(msh, elastic_material(mu, nu, N, l), ft)
    sx, sy = ft.find(pg["symmetry_x"].tag), ft.find(pg["symmetry_y"].tag)
    s.add_dirichlet(sx, "u1", 0.0)
    s.add_dirichlet(sx, "phi", 0.0)
    s.add_dirichlet(sy, "u2", 0.0)
    s.add_dirichlet(sy, "phi", 0.0)
    S = 1.0
    s.add_traction(pg["traction"].tag, fem.Constant(msh, np.array([S, 0.0])))
    s.finalize()
    t1 = time.perf_counter()
    r = s.newton()
    t_solve = time.perf_counter() - t1
    scf = stress_at_point(s, (0.0, a))[0, 0] / S
    exact = closed_forms.hole_scf(a, l, N, nu)
    return {"scf": scf, "exact": exact, "rel_error": scf / exact - 1.0,
            "dofs": s.W.dofmap.index_map.size_global,
            "cells": msh.topology.index_map(2).size_global, "h_hole": h_hole,
            "a_over_l": a / l, "N": N, "nu": nu, "converged": r.converged,
            "iterations": r.iterations, "solve_s": t_solve, "wall_s": time.perf_counter() - t0}


def shear_layer_problem(n: int, H: float = 1.0, U: float = 0.01, mu: float = 1000.0,
                        nu: float = 0.25, N: float = np.sqrt(1 / 3), l: float = 0.1,
                        width: float = 0.5, comm=MPI.COMM_WORLD) -> dict:
    """Layer [0, width] x [0, H], n elements across H (structured, crossed diagonals
    'right'): bottom u = 0, phi = 0; top u1 = U, u2 = 0, phi = 0; sides u2 = 0 with u1, phi
    free (their natural conditions T11 = 0 and m1 = 0 hold in the exact solution), so the
    2-d problem has the 1-d solution of `closed_forms.shear_layer`.

    Returns L2 errors of u1 and phi, the apparent modulus tau H / U (tau = top reaction /
    width) and its exact value.
    """
    nx = max(1, round(n * width / H))
    msh = dmesh.create_rectangle(comm, [[0.0, 0.0], [width, H]], [nx, n],
                                 dmesh.CellType.triangle)
    mat = elastic_material(mu, nu, N, l)
    s = CosseratSolver(msh, mat)
    fdim = 1
    bottom = dmesh.locate_entities_boundary(msh, fdim, lambda x: np.isclose(x[1], 0.0))
    top = dmesh.locate_entities_boundary(msh, fdim, lambda x: np.isclose(x[1], H))
    sides = dmesh.locate_entities_boundary(
        msh, fdim, lambda x: np.isclose(x[0], 0.0) | np.isclose(x[0], width))
    for f, u1, grp in ((bottom, 0.0, "bottom"), (top, U, "top")):
        s.add_dirichlet(f, "u1", u1, grp)
        s.add_dirichlet(f, "u2", 0.0, grp)
        s.add_dirichlet(f, "phi", 0.0, grp)
    s.add_dirichlet(sides, "u2", 0.0, "sides")
    s.finalize()
    r = s.newton()
    mu_c = mu * N**2 / (1 - N**2)
    x = ufl.SpatialCoordinate(msh)
    y = x[1]
    w = N / l
    tau_G = mu / (1.0 - N**2 * np.tanh(w * H / 2) / (w * H / 2))
    tau = tau_G * U / H
    cz = np.cosh(w * H / 2)
    phi_ex = -tau / (2 * mu) * (1.0 - ufl.cosh(w * (y - H / 2)) / cz)
    int_phi = -tau / (2 * mu) * (y - (ufl.sinh(w * (y - H / 2)) + np.sinh(w * H / 2)) / (w * cz))
    u1_ex = (tau * y - 2 * mu_c * int_phi) / (mu + mu_c)
    u, phi = ufl.split(s.w)
    dx = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": 8})

    def l2(expr):
        return np.sqrt(comm.allreduce(fem.assemble_scalar(fem.form(expr**2 * dx))))

    area = width * H
    e_u = l2(u[0] - u1_ex) / (U * np.sqrt(area))
    e_phi = l2(phi - phi_ex) / (abs(tau / (2 * mu)) * np.sqrt(area))
    e_u2 = l2(u[1]) / (U * np.sqrt(area))
    R = s.reaction("top")
    G_fem = R["u1"] / width * H / U
    return {"n": n, "h": H / n, "dofs": s.W.dofmap.index_map.size_global,
            "err_u1": e_u, "err_phi": e_phi, "err_u2": e_u2, "G_app": G_fem, "G_exact": tau_G,
            "err_G": G_fem / tau_G - 1.0, "converged": r.converged}


__all__ = ["hole_problem", "shear_layer_problem", "elastic_material", "stress_at_point"]
