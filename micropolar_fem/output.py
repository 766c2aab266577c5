"""Fields for ParaView (XDMF and/or VTX), the fem.h5 samples read by `comparison` and the
probes (fem_h5_contract.md).

Quadrature-point quantities (T, M, eps, kappa, accumulated plastic strain, plastic
dissipation, yield state) are written as cell averages (DG0); u and phi as Lagrange
functions of the mesh's geometry degree (P1 on a straight-sided mesh: the vertex values of
the P2 / P1 solution; P2 on a second-order mesh, where u is written exactly and phi, P1,
also), because XDMF takes point data only at the degree of the geometry.
`output.format = "vtx"` or `"both"` adds ADIOS2 (BP4) folders ParaView opens with its
ADIOS2VTXReader: `STEM.bp` holds the same fields as the XDMF file (a VTX writer takes point
functions of one element family and degree only, plus DG0 cell data), and `STEM_p2.bp` the
displacement at its full degree (P2 geometry and field, exact). The fem.h5 samples and the
probes take u and phi from the solution itself (`PointSampler`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from dolfinx import fem, geometry, io
from mpi4py import MPI

from common.h5meta import atomic_h5
from micropolar_fem.return_map import H_EQ, H_WP

# "1.1": adds /steps/*/dissipation and /probes to "1" (readers of "1" read it unchanged)
FORMAT_VERSION = "1.1"
FORMATS = {"xdmf": ("xdmf",), "vtx": ("vtx",), "both": ("xdmf", "vtx")}
# fields at the points (shape per point); "yield_state" only by the cell-mean rule
FIELD_SHAPES = {"u": (2,), "phi": (), "T": (2, 2), "M": (2,), "eps": (2, 2), "kappa": (2,),
                "eps_p_eq": (), "dissipation": (), "yield_state": ()}
PROBE_FIELDS = tuple(k for k in FIELD_SHAPES if k != "yield_state")


def quadrature_fields(solver) -> dict[str, np.ndarray]:
    """The output fields at the quadrature points, (n_q, components): tensors row-major
    [[X11, X12], [X21, X22]]. `dissipation` is the plastic dissipation per unit volume
    accumulated over the load path, the history slot of the plastic work (return_map:
    sum of sig : de_p over the reduced components, couple stress on plastic curvature
    included; N/mm^2 = mJ/mm^3)."""
    sig, e, hist = solver.stress(), solver.strain(), solver.hist_new
    return {"T": sig[:, [0, 2, 3, 1]], "M": sig[:, 4:6], "eps": e[:, [0, 2, 3, 1]],
            "kappa": e[:, 4:6], "eps_p_eq": hist[:, H_EQ:H_EQ + 1],
            "dissipation": hist[:, H_WP:H_WP + 1],
            "yield_state": (solver.status > 0).astype(float)[:, None]}


class FieldOutput:
    """DG0 and point output functions of a solver and their field files.

    `stem` is the path without suffix (None: no files); `fmt` one of FORMATS.
    """

    def __init__(self, solver, stem: Path | None, fmt: str = "xdmf"):
        self.s = solver
        msh = solver.msh
        self.u_p2, phi = solver.displacement_and_rotation()
        self.degree = msh.geometry.cmaps[0].degree
        self.u = fem.Function(fem.functionspace(msh, ("Lagrange", self.degree, (2,))),
                              name="u")
        self.phi = phi if self.degree == 1 else fem.Function(
            fem.functionspace(msh, ("Lagrange", self.degree)), name="phi")
        self.dg = {}
        # 3 x 3 tensors: ParaView reads a 2 x 2 one as the first four of nine components
        # (T22 shown as "YX"); the zz entry is 0, the plane-strain sigma33 is not written
        for name, shape in (("T", (3, 3)), ("M", (2,)), ("eps", (3, 3)), ("kappa", (2,)),
                            ("eps_p_eq", ()), ("dissipation", ()), ("yield_state", ())):
            V = fem.functionspace(msh, ("DG", 0, shape))
            self.dg[name] = fem.Function(V, name=name)
        self.writers = []  # objects with write(t) and close()
        if stem is None:
            return
        stem = Path(stem)
        fields = [self.u, self.phi, *self.dg.values()]
        if "xdmf" in FORMATS[fmt]:
            self.writers.append(_XDMFSeries(msh, stem.with_name(stem.name + ".xdmf"), fields))
        if "vtx" in FORMATS[fmt]:
            policy = io.VTXMeshPolicy.reuse  # the mesh does not move: written once
            for name, fs in ((".bp", fields), ("_p2.bp", [self.u_p2])):
                self.writers.append(io.VTXWriter(msh.comm, stem.with_name(stem.name + name),
                                                 fs, engine="BP4", mesh_policy=policy))

    def update(self) -> None:
        s = self.s
        u_p2, phi = s.displacement_and_rotation()
        self.u.interpolate(u_p2)
        if self.phi is not phi:
            self.phi.interpolate(phi)
        vals = {k: s.cell_average(v) for k, v in quadrature_fields(s).items()}
        for k in ("T", "eps"):
            vals[k] = _tensor3(vals[k])
        for name, f in self.dg.items():
            bs = f.function_space.dofmap.bs
            dofs = f.function_space.dofmap.list[:, 0]
            arr = f.x.array.reshape(-1, bs)
            arr[dofs] = vals[name].reshape(len(dofs), bs)

    def write(self, t: float) -> None:
        for w in self.writers:
            w.write(t)

    def close(self) -> None:
        for w in self.writers:
            w.close()
        self.writers = []


def _tensor3(v: np.ndarray) -> np.ndarray:
    """Row-major in-plane components (n, 4) -> (n, 3, 3) with a zero third row and column."""
    t = np.zeros((len(v), 3, 3))
    t[:, :2, :2] = v.reshape(-1, 2, 2)
    return t


class _XDMFSeries:
    """An XDMF file with the mesh and a time series of functions (the VTXWriter interface)."""

    def __init__(self, msh, path: Path, functions: list):
        self.functions = functions
        self.xdmf = io.XDMFFile(msh.comm, str(path), "w")
        self.xdmf.write_mesh(msh)

    def write(self, t: float) -> None:
        for f in self.functions:
            self.xdmf.write_function(f, t)

    def close(self) -> None:
        self.xdmf.close()


class PointSampler:
    """Values of the solution at fixed points, gathered on rank 0 in point order.

    u and phi: `Function.eval` of the P2 / P1 solution in the cell holding the point (exact).
    Quadrature-point fields by `rule`:
    - "cell_mean": the mean of the cell's quadrature-point values (the fem.h5 grid, the
      same numbers as the DG0 field files);
    - "linear" (probes): the linear polynomial in the cell's reference coordinates through
      (least squares over) its quadrature-point values, evaluated at the point. It is exact
      wherever the field is linear in the cell, as the strain of the P2 / P1 solution and
      the elastic stress are on straight-sided cells (on curved cells of a second-order
      mesh it is within the discretisation error). No yield state by this rule.
    A point on a cell edge or vertex lies in several cells, on one rank or several: its
    values are averaged over all of them, so the samples do not depend on the partition or
    the cell order. A point in no cell gets NaN (`found` is False there, on rank 0).
    """

    def __init__(self, solver, points: np.ndarray, rule: str = "cell_mean"):
        if rule not in ("cell_mean", "linear"):
            raise ValueError(f"rule {rule!r}; allowed: 'cell_mean', 'linear'")
        msh = solver.msh
        self.s, self.comm = solver, msh.comm
        self.names = [k for k in FIELD_SHAPES if rule == "cell_mean" or k != "yield_state"]
        self.idx, self.cells, X = _cells_at(msh, points, reference=rule == "linear")
        pts3 = np.zeros((len(points), 3))
        pts3[:, :2] = points
        self.pts3 = pts3[self.idx]
        self.qp = solver.Qs.dofmap.list[self.cells]  # (hits, n_qp) quadrature points
        n_qp = self.qp.shape[1]
        if rule == "cell_mean":
            self.weights = np.full(self.qp.shape, 1.0 / n_qp)
        else:
            Xq = solver.Qs.element.interpolation_points
            fit = np.linalg.pinv(np.column_stack([np.ones(len(Xq)), Xq]))  # (3, n_qp)
            # value(X) = sum_q w_q v_q of the linear least-squares fit c0 + c.X of the
            # values v_q at the reference quadrature points Xq
            self.weights = np.column_stack([np.ones(len(X)), X]) @ fit
        self.n = len(points)
        all_idx = self.comm.gather(self.idx, root=0)
        self.found = None
        if self.comm.rank == 0:
            self.all_idx = np.concatenate(all_idx)
            self.count = np.bincount(self.all_idx, minlength=self.n).astype(float)
            self.found = self.count > 0

    def sample(self) -> dict[str, np.ndarray] | None:
        """{field: (n_points, *FIELD_SHAPES[field])} on rank 0, None on the other ranks."""
        u, phi = self.s.displacement_and_rotation()
        n = len(self.cells)  # eval squeezes a single point's values: reshaped
        local = {"u": u.eval(self.pts3, self.cells).reshape(n, 2) if n else np.zeros((0, 2)),
                 "phi": phi.eval(self.pts3, self.cells).reshape(n) if n else np.zeros(0)}
        for name, v in quadrature_fields(self.s).items():
            if name in self.names:
                local[name] = np.einsum("hq,hqk->hk", self.weights, v[self.qp])
        gathered = {k: self.comm.gather(v, root=0) for k, v in local.items()}
        if self.comm.rank != 0:
            return None
        res = {}
        with np.errstate(invalid="ignore"):
            for k, parts in gathered.items():
                width = int(np.prod(FIELD_SHAPES[k]))  # also for a rank with no point
                cat = np.concatenate([p.reshape(len(p), width) for p in parts])
                acc = np.zeros((self.n, width))
                np.add.at(acc, self.all_idx, cat)
                acc /= self.count[:, None]  # points outside the mesh: NaN
                res[k] = acc.reshape((self.n,) + FIELD_SHAPES[k])
        if "yield_state" in res:
            res["yield_state"] = np.where(np.isnan(res["yield_state"]), 0,
                                          res["yield_state"] >= 0.5).astype(np.int8)
        return res


def _cells_at(msh, points: np.ndarray, reference: bool = True, rel_tol: float = 1e-9):
    """(point index, owned cell, reference coordinates of the point in the cell, or None
    where not `reference` on a straight-sided mesh) of every owned cell that holds a point,
    up to rel_tol x the mesh size: the tolerance takes the round-off of gmsh's vertex
    coordinates (a hole's vertex meant at x = 0 lies at 1e-14 and would miss the cells on
    one side of it). On a curved (second-order) mesh a cell holds the point when its
    pull-back lies in the reference cell."""
    n_owned = msh.topology.index_map(2).size_local
    x, dofmap, cmap = msh.geometry.x, msh.geometry.dofmaps[0], msh.geometry.cmaps[0]
    extent = float(np.ptp(x[:, :2], axis=0).max()) if len(x) else 0.0
    tol = rel_tol * msh.comm.allreduce(extent, op=MPI.MAX)
    pts3 = np.zeros((len(points), 3))
    pts3[:, :2] = points
    cand = geometry.compute_collisions_points(geometry.bb_tree(msh, 2, padding=tol), pts3)
    idx = np.repeat(np.arange(len(points)), np.diff(cand.offsets))
    cells = cand.array
    owned = cells < n_owned
    idx, cells = idx[owned].astype(np.int64), cells[owned].astype(np.int32)
    if len(cells) and cmap.degree == 1:  # straight-sided: the distance to the triangle
        near = geometry.squared_distance(msh, 2, cells, pts3[idx]) <= tol**2
        idx, cells = idx[near], cells[near]
    if not reference and cmap.degree == 1:
        return idx, cells, None
    X = np.array([cmap.pull_back(pts3[i][None, :], x[dofmap[c]])[0, :2]
                  for i, c in zip(idx, cells, strict=True)]).reshape(-1, 2)
    if cmap.degree > 1:
        eps = rel_tol * 10
        bound = X.sum(axis=1) if msh.basix_cell().name == "triangle" else X.max(axis=1)
        inside = (X >= -eps).all(axis=1) & (bound <= 1 + eps)
        idx, cells, X = idx[inside], cells[inside], X[inside]
    return idx, cells, X


def probe_key(name: str, field: str) -> str:
    """Key of a probe's values in a snapshot's field dict (flat, as the checkpoint stores
    snapshots); write_fem_h5 moves them to /probes/NAME/FIELD."""
    return f"probe:{name}:{field}"


def write_fem_h5(path: Path, cfg: dict, attrs: dict, points: np.ndarray, spacing: float,
                 curve: dict[str, list], snapshots: list[tuple[dict, dict]],
                 diagnosis: dict | None = None, complete: bool | None = None,
                 probes: dict[str, dict] | None = None) -> None:
    """fem.h5 per fem_h5_contract.md (rank 0 only; atomic). `complete` defaults to "no
    diagnosis"; a checkpoint or a stopped run writes False. `probes`: {name: {"kind",
    "points"}} (config.probe_points); their values are the `probe_key` entries of the
    snapshots."""
    extra = dict(attrs)
    extra["grid_shape"] = np.asarray(extra.get("grid_shape", (0, 0)), dtype=np.int64)
    extra["complete"] = diagnosis is None if complete is None else complete
    if diagnosis is not None:
        extra["diagnosis"] = json.dumps(diagnosis, default=str)
    # gzip saves ~30 % on these fields at 5x the write time: only for the final file, not
    # for the rewrites at every checkpoint
    packing = {"compression": "gzip", "compression_opts": 4} if extra["complete"] else {}
    with atomic_h5(path, FORMAT_VERSION, config=cfg, **extra) as f:
        g = f.create_group("load_curve")
        for k, v in curve.items():
            g[k] = np.asarray(v)
        d = f.create_dataset("points", data=points)
        d.attrs["spacing"] = spacing
        steps = f.create_group("steps")
        for meta, fields in snapshots:
            sg = steps.create_group(f"{meta['step']:06d}")
            for k, v in meta.items():
                sg.attrs[k] = v
            for k, v in fields.items():
                if not k.startswith("probe:"):
                    sg.create_dataset(k, data=v, **packing)
        if probes:
            _write_probes(f.create_group("probes"), probes, snapshots)


def _write_probes(group, probes: dict[str, dict], snapshots) -> None:
    """/probes/NAME: `points` (n, 2), attr `kind`, the output steps (`step`,
    `load_factor`, `axial_strain` where the load curve has it) and per field an array
    (steps, n, *shape)."""
    for name, spec in probes.items():
        g = group.create_group(name)
        g.attrs["kind"] = spec["kind"]
        g["points"] = spec["points"]
        n = len(spec["points"])
        for key in ("step", "load_factor", "axial_strain"):
            if all(key in meta for meta, _ in snapshots):
                g[key] = np.array([meta[key] for meta, _ in snapshots])
        for field in PROBE_FIELDS:
            vals = [fields[probe_key(name, field)] for _, fields in snapshots]
            g[field] = (np.stack(vals) if vals
                        else np.zeros((0, n) + FIELD_SHAPES[field]))
