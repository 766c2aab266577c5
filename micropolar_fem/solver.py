"""Plane-strain Cosserat FEM: mixed u (P2) + phi3 (P1), quadrature-point material, Newton.

Kinematics (paper eq. 18, docs/design.md §6): eps_ij = u_i,j + e_ij3 phi, i.e. eps = grad u - W(phi)
with W = [[0, -phi], [phi, 0]], kappa = grad phi. Generalised vectors (contract order)
e = [eps11, eps22, eps12, eps21, kappa1, kappa2], s = [T11, T22, T12, T21, m1, m2].

Weak form (virtual work): int T_ij dv_i,j + (T12 - T21) dpsi + m_i dpsi_,i dx = int t.v + mc psi ds
(the moment balance m_i,i = T12 - T21 follows from the work conjugacy of eps and T).

The stress s and consistent tangent C = ds/de live in quadrature spaces; the strain is
interpolated into a quadrature space by a `fem.Expression`, then the Numba kernel of the
material contract maps (e, history) -> (s, C, history) over flat arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import basix.ufl
import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fpetsc
from petsc4py import PETSc

from micropolar_fem.material import Material

COMPONENTS = {"u1": (0, 0), "u2": (0, 1), "phi": (1, None)}


def generalised_strain(u, phi):
    """e = [eps11, eps22, eps12, eps21, kappa1, kappa2], eps_ij = u_i,j + e_ij3 phi."""
    return ufl.as_vector([
        u[0].dx(0), u[1].dx(1), u[0].dx(1) + phi, u[1].dx(0) - phi, phi.dx(0), phi.dx(1),
    ])


@dataclass
class NewtonResult:
    converged: bool
    iterations: int
    residuals: list[float] = field(default_factory=list)  # out-of-balance norm per iteration
    reason: str = ""
    failed_points: np.ndarray | None = None  # coordinates where the return mapping failed
    line_search_failures: int = 0


class CosseratSolver:
    """Holds the discrete problem; boundary conditions are added before `finalize()`.

    Loads are `fem.Constant`s owned by the caller, who changes them between load steps.
    """

    def __init__(self, msh, material: Material, facet_tags=None, quadrature_degree: int = 2,
                 linear_solver: str = "mumps"):
        self.msh, self.material, self.facet_tags = msh, material, facet_tags
        self.comm = msh.comm
        cell = msh.basix_cell()
        self.W = fem.functionspace(msh, basix.ufl.mixed_element([
            basix.ufl.element("Lagrange", cell, 2, shape=(2,)),
            basix.ufl.element("Lagrange", cell, 1),
        ]))
        self.w = fem.Function(self.W, name="w")
        self.w_old = fem.Function(self.W)
        self.w_rate = None   # dw/dt of the last converged step (the predictor of the next)
        qd = quadrature_degree
        self.Qs = fem.functionspace(msh, basix.ufl.quadrature_element(cell, value_shape=(6,),
                                                                      degree=qd))
        self.QC = fem.functionspace(msh, basix.ufl.quadrature_element(cell, value_shape=(6, 6),
                                                                      degree=qd))
        self.q_e, self.q_s, self.q_C = (fem.Function(self.Qs), fem.Function(self.Qs),
                                        fem.Function(self.QC))
        self.dx = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": qd,
                                                          "quadrature_scheme": "default"})
        self.ds = ufl.Measure("ds", domain=msh, subdomain_data=facet_tags)
        u, phi = ufl.split(self.w)
        self.strain_expr = fem.Expression(generalised_strain(u, phi),
                                          self.Qs.element.interpolation_points)
        n_q = self.q_s.x.array.size // 6
        H = material.history_size
        self.hist_old = np.zeros((n_q, H))
        self.hist_new = np.zeros((n_q, H))
        self.status = np.zeros(n_q, dtype=np.int32)
        self.qpoints = self._quadrature_point_coordinates()
        material.bind(self.qpoints)
        self.bcs: list[fem.DirichletBC] = []
        self.bc_groups: dict[str, list[fem.DirichletBC]] = {}
        self.ext_terms = []
        self.linear_solver = linear_solver
        self._compiled = False

    # ---------------------------------------------------------------- set-up
    def subspace(self, component: str):
        i, j = COMPONENTS[component]
        return self.W.sub(i) if j is None else self.W.sub(i).sub(j)

    def add_dirichlet(self, facets: np.ndarray, component: str, value, group: str = ""):
        """Prescribe u1, u2 or phi on facets (local facet indices) to a Constant/float."""
        fdim = self.msh.topology.dim - 1
        V = self.subspace(component)
        dofs = fem.locate_dofs_topological(V, fdim, facets)
        if not isinstance(value, fem.Constant):
            value = fem.Constant(self.msh, PETSc.ScalarType(value))
        bc = fem.dirichletbc(value, dofs, V)
        self.bcs.append(bc)
        self.bc_groups.setdefault(group or component, []).append((component, bc))
        return bc

    def add_traction(self, tag: int | None, t):
        """Traction vector t (ufl, N/mm) on facets with tag (None: whole boundary)."""
        v, _ = ufl.TestFunctions(self.W)
        ds = self.ds if tag is None else self.ds(tag)
        self.ext_terms.append(ufl.inner(t, v) * ds)

    def add_couple_traction(self, tag: int | None, mc):
        """Couple traction mc = m_i n_i (ufl scalar, N mm/mm) on facets with tag."""
        _, psi = ufl.TestFunctions(self.W)
        ds = self.ds if tag is None else self.ds(tag)
        self.ext_terms.append(mc * psi * ds)

    def finalize(self):
        v, psi = ufl.TestFunctions(self.W)
        du, dphi = ufl.TrialFunctions(self.W)
        e_v = generalised_strain(v, psi)
        e_du = generalised_strain(du, dphi)
        F = ufl.inner(self.q_s, e_v) * self.dx
        for term in self.ext_terms:
            F = F - term
        J = ufl.inner(ufl.dot(self.q_C, e_du), e_v) * self.dx
        self.F_form, self.J_form = fem.form(F), fem.form(J)
        self.A = fpetsc.create_matrix(self.J_form)
        self.b = fpetsc.create_vector(self.W)
        self.dw = fem.Function(self.W)
        self.ksp = PETSc.KSP().create(self.comm)
        self.ksp.setOperators(self.A)
        self.ksp.setType("preonly")
        pc = self.ksp.getPC()
        pc.setType("lu")
        if self.linear_solver == "mumps" or self.comm.size > 1:
            pc.setFactorSolverType("mumps")
        self._free_mask()
        self._compiled = True

    def _free_mask(self):
        n_owned = self.W.dofmap.index_map.size_local * self.W.dofmap.index_map_bs
        self.n_owned = n_owned
        mask = np.ones(n_owned, dtype=bool)
        for bc in self.bcs:
            idx, first_ghost = bc.dof_indices()
            mask[idx[:first_ghost]] = False
        self.free = mask

    def _quadrature_point_coordinates(self) -> np.ndarray:
        x = ufl.SpatialCoordinate(self.msh)
        qx = fem.Function(fem.functionspace(self.msh, basix.ufl.quadrature_element(
            self.msh.basix_cell(), value_shape=(2,), degree=self._qdeg())))
        qx.interpolate(fem.Expression(x, self.Qs.element.interpolation_points))
        return qx.x.array.reshape(-1, 2).copy()

    def _qdeg(self) -> int:
        return int(self.dx.metadata()["quadrature_degree"])

    # ---------------------------------------------------------------- material
    def update_material(self) -> int:
        """Strain at the quadrature points, kernel call; returns the number of failed points."""
        self.q_e.interpolate(self.strain_expr)
        e = self.q_e.x.array.reshape(-1, 6)
        s = self.q_s.x.array.reshape(-1, 6)
        C = self.q_C.x.array.reshape(-1, 6, 6)
        self.material.update(e, self.hist_old, s, C, self.hist_new, self.status)
        return int(self.comm.allreduce(np.count_nonzero(self.status < 0)))

    def commit(self, dt: float = 0.0):
        """Accept the converged step (of load increment dt): history, displacement, stress,
        tangent and yield status become the new reference, w's increment per unit load the
        next step's predictor."""
        if dt > 0.0:
            self.w_rate = (self.w.x.array - self.w_old.x.array) / dt
        self.hist_old[:] = self.hist_new
        self.w_old.x.array[:] = self.w.x.array
        self._converged = (self.q_s.x.array.copy(), self.q_C.x.array.copy(), self.status.copy())

    def predict(self, dt: float) -> None:
        """Start the next Newton from the last step's increment, extrapolated over dt. The
        iterate is arbitrary for the return map (history from the converged step) and for
        the lifting (it corrects the Dirichlet dofs to the new load); on a steady post-peak
        path it saves about a third of the iterations."""
        if self.w_rate is not None:
            self.w.x.array[:] = self.w_old.x.array + dt * self.w_rate

    def restore(self):
        """Reject the step: back to the last converged state, stress and tangent included
        (a snapshot after a failure must not mix the rejected iterate's stress with the
        converged displacement). The stored copies, not a new material call: with viscosity
        a call at the converged strain would relax the overstress further."""
        self.w.x.array[:] = self.w_old.x.array
        self.hist_new[:] = self.hist_old
        if getattr(self, "_converged", None) is None:
            self.update_material()
            return
        s, C, status = self._converged
        self.q_s.x.array[:], self.q_C.x.array[:], self.status[:] = s, C, status

    # ---------------------------------------------------------------- assembly
    def _assemble_residual(self) -> tuple[float, float]:
        """b = F(w) (no lifting); returns (norm over free dofs, norm of all internal forces)."""
        with self.b.localForm() as loc:
            loc.set(0.0)
        fpetsc.assemble_vector(self.b, self.F_form)
        self.b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        with self.b.localForm() as loc:  # ghosts were added to their owners: clear them so
            loc.array[self.n_owned:] = 0.0  # the lifting's reverse scatter adds only its own
        r = self.b.array_r[: self.n_owned]
        sq = np.array([np.dot(r[self.free], r[self.free]), np.dot(r, r)])
        if self.comm.size > 1:  # one reduction for both: a sync point fewer per evaluation
            sq = self.comm.allreduce(sq)
        return float(np.sqrt(sq[0])), float(np.sqrt(sq[1]))

    def reaction(self, group: str) -> dict[str, float]:
        """Sum of the internal force over the Dirichlet dofs of a group, per component.

        Call after `_assemble_residual` (i.e. after `newton`): the residual at a constrained dof
        is the reaction the support exerts on the body.
        """
        out = {}
        r = self.b.array_r[: self.n_owned]
        for comp, bc in self.bc_groups[group]:
            idx, first_ghost = bc.dof_indices()
            out[comp] = out.get(comp, 0.0) + self.comm.allreduce(
                float(np.sum(r[idx[:first_ghost]])))
        return out

    def newton(self, max_it: int = 25, rtol: float = 1e-9, atol: float = 1e-10,
               stagnation: float = 1e3, line_search: bool = True) -> NewtonResult:
        """Full Newton with the consistent tangent; the Dirichlet increment enters by lifting.

        Convergence: out-of-balance force at the free dofs below rtol times the internal force
        scale (reactions included) or below atol, after at least one correction.
        """
        res = NewtonResult(False, 0)
        x = self.w.x.petsc_vec
        state = None  # (failures, r_free, r_all) of the current w, if the line search has it
        for it in range(max_it + 1):
            if state is None:
                n_fail = self.update_material()
                r_free, r_all = self._assemble_residual() if not n_fail else (0.0, 0.0)
            else:
                n_fail, r_free, r_all = state
            if n_fail:
                res.reason = f"return mapping failed at {n_fail} quadrature points"
                res.failed_points = self._gather_failed()
                return res
            res.residuals.append(r_free)
            if not np.isfinite(r_free):
                res.reason = "residual is not finite"
                return res
            scale = max(r_all, 1e-300)
            if it > 0 and (r_free <= rtol * scale or r_free <= atol):
                res.converged, res.iterations = True, it
                return res
            if it > 2 and r_free > stagnation * max(res.residuals[1], atol):
                res.reason = "residual diverges"
                res.iterations = it
                return res
            if it == max_it:
                break
            self.A.zeroEntries()
            fpetsc.assemble_matrix(self.A, self.J_form, bcs=self.bcs, diag=1.0)
            self.A.assemble()
            fpetsc.apply_lifting(self.b, [self.J_form], bcs=[self.bcs], x0=[x], alpha=-1.0)
            self.b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            fpetsc.set_bc(self.b, self.bcs, x0=x, alpha=-1.0)
            self.ksp.setOperators(self.A)
            self.ksp.solve(self.b, self.dw.x.petsc_vec)
            if self.ksp.getConvergedReason() < 0:
                res.reason = f"linear solver failed (reason {self.ksp.getConvergedReason()})"
                res.iterations = it
                return res
            self.dw.x.scatter_forward()
            self.w.x.array[:] -= self.dw.x.array
            self.w.x.scatter_forward()
            state = self._line_search(r_free, res) if it > 0 and line_search else None
        res.iterations = max_it
        res.reason = f"no convergence in {max_it} iterations"
        return res

    def _line_search(self, r_prev: float, res: NewtonResult, n_max: int = 5):
        """w was updated by -dw; backtrack to w + (1 - alpha) dw while the residual grows.

        Returns (failed points, r_free, r_all) at the final w, which the material state and
        the assembled residual then belong to (the next iteration starts from them instead of
        repeating the same evaluation), or None where the last material call failed."""
        n_fail = self.update_material()
        r_new, r_all = self._assemble_residual()  # failed points included: they fail Newton
        alpha = 1.0
        for _ in range(n_max):
            if np.isfinite(r_new) and r_new < r_prev:
                return n_fail, r_new, r_all
            alpha *= 0.5
            self.w.x.array[:] += alpha * self.dw.x.array
            self.w.x.scatter_forward()
            n_fail = self.update_material()
            if n_fail:
                continue
            r_new, r_all = self._assemble_residual()
        res.line_search_failures += 1
        return None if n_fail else (n_fail, r_new, r_all)

    def _gather_failed(self) -> np.ndarray:
        pts = self.qpoints[self.status < 0]
        allpts = self.comm.allgather(pts)
        return np.concatenate(allpts) if allpts else np.zeros((0, 2))

    # ---------------------------------------------------------------- post-processing
    def displacement_and_rotation(self):
        """u (P2) and phi (P1) as functions of their own spaces, copied from w: the output
        files and `Function.eval` (which does not take the mixed element) use them. The same
        two functions on every call, updated in place (local dofs, ghosts included)."""
        if getattr(self, "_split", None) is None:
            self._split = []
            for i, name in ((0, "u"), (1, "phi")):
                V, dofs = self.W.sub(i).collapse()
                self._split.append((fem.Function(V, name=name),
                                    np.asarray(dofs, dtype=np.int64).reshape(-1)))
        for f, dofs in self._split:
            f.x.array[:] = self.w.x.array[dofs]
        return self._split[0][0], self._split[1][0]

    def cell_average(self, values: np.ndarray) -> np.ndarray:
        """Mean of quadrature-point values per local cell (owned + ghost), cell order."""
        dofs = self.Qs.dofmap.list
        return values[dofs].mean(axis=1)

    def stress(self) -> np.ndarray:
        return self.q_s.x.array.reshape(-1, 6)

    def strain(self) -> np.ndarray:
        return self.q_e.x.array.reshape(-1, 6)

