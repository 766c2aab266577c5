"""Fields for ParaView (XDMF) and the fem.h5 samples read by `comparison` (fem_h5_contract.md).

Quadrature-point quantities (T, M, eps, kappa, accumulated plastic strain, yield state) are
written as cell averages (DG0); u and phi are sampled from the FE functions themselves.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from dolfinx import fem, geometry, io

from common.h5meta import atomic_h5

FORMAT_VERSION = "1"


class FieldOutput:
    """DG0/P1 output functions of a solver and their XDMF file."""

    def __init__(self, solver, path: Path | None):
        self.s = solver
        msh = solver.msh
        self.V1 = fem.functionspace(msh, ("Lagrange", 1, (2,)))
        self.S1 = fem.functionspace(msh, ("Lagrange", 1))
        self.u = fem.Function(self.V1, name="u")
        self.phi = fem.Function(self.S1, name="phi")
        self.dg = {}
        for name, shape in (("T", (2, 2)), ("M", (2,)), ("eps", (2, 2)), ("kappa", (2,)),
                            ("eps_p_eq", ()), ("yield_state", ())):
            V = fem.functionspace(msh, ("DG", 0, shape))
            self.dg[name] = fem.Function(V, name=name)
        self.xdmf = None
        if path is not None:
            self.xdmf = io.XDMFFile(msh.comm, str(path), "w")
            self.xdmf.write_mesh(msh)

    def update(self) -> None:
        s = self.s
        u, phi = s.split()
        self.u.interpolate(u)
        self.phi.interpolate(phi)
        sig, eps = s.cell_average(s.stress()), s.cell_average(s.strain())
        rowmajor = [0, 2, 3, 1]  # contract order (11, 22, 12, 21) -> (11, 12, 21, 22)
        vals = {"T": sig[:, rowmajor], "M": sig[:, 4:], "eps": eps[:, rowmajor],
                "kappa": eps[:, 4:],
                "eps_p_eq": s.cell_average(s.hist_new[:, 7]),
                "yield_state": s.cell_average((s.status > 0).astype(float))}
        for name, f in self.dg.items():
            bs = f.function_space.dofmap.bs
            dofs = f.function_space.dofmap.list[:, 0]
            arr = f.x.array.reshape(-1, bs)
            arr[dofs] = vals[name].reshape(len(dofs), bs)

    def write(self, t: float) -> None:
        if self.xdmf is None:
            return
        for f in (self.u, self.phi, *self.dg.values()):
            self.xdmf.write_function(f, t)

    def close(self) -> None:
        if self.xdmf is not None:
            self.xdmf.close()


class PointSampler:
    """Values of the output functions at fixed points, gathered on rank 0 (point order).

    A point on a cell edge lies in several cells: cell fields are averaged over all of them
    (found on any rank), so the samples do not depend on the partition or the cell order.
    """

    SHAPES = {"u": (2,), "phi": (), "T": (2, 2), "M": (2,), "eps": (2, 2), "kappa": (2,),
              "eps_p_eq": (), "yield_state": ()}

    def __init__(self, out: FieldOutput, points: np.ndarray):
        msh = out.s.msh
        self.out, self.comm = out, msh.comm
        n_owned = msh.topology.index_map(2).size_local
        pts3 = np.zeros((len(points), 3))
        pts3[:, :2] = points
        tree = geometry.bb_tree(msh, 2)
        cand = geometry.compute_collisions_points(tree, pts3)
        hits = geometry.compute_colliding_cells(msh, cand, pts3)
        idx, cells = [], []
        for i in range(len(points)):
            c = hits.links(i)
            for cc in c[c < n_owned]:
                idx.append(i)
                cells.append(cc)
        self.idx = np.array(idx, dtype=np.int64)
        self.cells = np.array(cells, dtype=np.int32)
        self.pts3 = pts3[self.idx]
        self.n = len(points)
        all_idx = self.comm.gather(self.idx, root=0)
        if self.comm.rank == 0:
            self.all_idx = np.concatenate(all_idx)
            self.count = np.bincount(self.all_idx, minlength=self.n).astype(float)

    def sample(self) -> dict[str, np.ndarray] | None:
        o = self.out
        local = {"u": o.u.eval(self.pts3, self.cells) if len(self.cells) else np.zeros((0, 2)),
                 "phi": (o.phi.eval(self.pts3, self.cells)[:, 0] if len(self.cells)
                         else np.zeros(0))}
        for name, f in o.dg.items():
            bs = f.function_space.dofmap.bs
            dofs = f.function_space.dofmap.list[self.cells, 0]
            local[name] = f.x.array.reshape(-1, bs)[dofs]
        gathered = {k: self.comm.gather(v, root=0) for k, v in local.items()}
        if self.comm.rank != 0:
            return None
        res = {}
        with np.errstate(invalid="ignore"):
            for k, parts in gathered.items():
                shape = self.SHAPES[k]
                cat = np.concatenate([p.reshape(len(p), -1) for p in parts])
                acc = np.zeros((self.n, cat.shape[1]))
                np.add.at(acc, self.all_idx, cat)
                acc /= self.count[:, None]  # points outside the mesh: NaN
                res[k] = acc.reshape((self.n,) + shape)
        res["yield_state"] = np.where(np.isnan(res["yield_state"]), 0,
                                      res["yield_state"] >= 0.5).astype(np.int8)
        return res


def write_fem_h5(path: Path, cfg: dict, attrs: dict, points: np.ndarray, spacing: float,
                 curve: dict[str, list], snapshots: list[tuple[dict, dict]],
                 diagnosis: dict | None = None) -> None:
    """fem.h5 per fem_h5_contract.md (rank 0 only; atomic)."""
    extra = dict(attrs)
    extra["grid_shape"] = np.asarray(extra.get("grid_shape", (0, 0)), dtype=np.int64)
    extra["complete"] = diagnosis is None
    if diagnosis is not None:
        extra["diagnosis"] = json.dumps(diagnosis, default=str)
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
                sg.create_dataset(k, data=v, compression="gzip", compression_opts=4)
