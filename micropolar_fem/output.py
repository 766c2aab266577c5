"""Fields for ParaView (XDMF and/or VTX) and the fem.h5 samples read by `comparison`
(fem_h5_contract.md).

Quadrature-point quantities (T, M, eps, kappa, accumulated plastic strain, yield state) are
written as cell averages (DG0); u and phi are written as P1 (the vertex values of the P2 / P1
solution). `output.format = "vtx"` or `"both"` adds ADIOS2 (BP4) folders ParaView opens with
its ADIOS2VTXReader: `STEM.bp` holds the same fields as the XDMF file (a VTX writer takes
functions of one element family and degree only; P1 point data and DG0 cell data mix), and
`STEM_p2.bp` the displacement at its full degree (P2 geometry and field, exact). The samples
for fem.h5 take u from the P2 function itself.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from dolfinx import fem, geometry, io

from common.h5meta import atomic_h5

FORMAT_VERSION = "1"
FORMATS = {"xdmf": ("xdmf",), "vtx": ("vtx",), "both": ("xdmf", "vtx")}


class FieldOutput:
    """DG0/P1 output functions of a solver (plus u in P2) and their field files.

    `stem` is the path without suffix (None: no files, the functions are still updated for
    the samples); `fmt` one of FORMATS.
    """

    def __init__(self, solver, stem: Path | None, fmt: str = "xdmf"):
        self.s = solver
        msh = solver.msh
        (V2, u_map), (S1, phi_map) = solver.W.sub(0).collapse(), solver.W.sub(1).collapse()
        self._maps = [np.asarray(m, dtype=np.int64).reshape(-1) for m in (u_map, phi_map)]
        self.u_p2 = fem.Function(V2, name="u")
        self.phi = fem.Function(S1, name="phi")  # the P1 rotation itself
        self.V1 = fem.functionspace(msh, ("Lagrange", 1, (2,)))
        self.u = fem.Function(self.V1, name="u")
        self.dg = {}
        # 3 x 3 tensors: ParaView reads a 2 x 2 one as the first four of nine components
        # (T22 shown as "YX"); the zz entry is 0, the plane-strain sigma33 is not written
        for name, shape in (("T", (3, 3)), ("M", (2,)), ("eps", (3, 3)), ("kappa", (2,)),
                            ("eps_p_eq", ()), ("yield_state", ())):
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
        for f, dofs in zip((self.u_p2, self.phi), self._maps, strict=True):
            f.x.array[:] = s.w.x.array[dofs]  # local dofs, ghosts included: no scatter
        self.u.interpolate(self.u_p2)
        sig, eps = s.cell_average(s.stress()), s.cell_average(s.strain())
        vals = {"T": _tensor3(sig), "M": sig[:, 4:], "eps": _tensor3(eps),
                "kappa": eps[:, 4:],
                "eps_p_eq": s.cell_average(s.hist_new[:, 7]),
                "yield_state": s.cell_average((s.status > 0).astype(float))}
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
    """Contract order (11, 22, 12, 21) -> row-major 3 x 3 with a zero third row and column."""
    t = np.zeros((len(v), 3, 3))
    t[:, 0, 0], t[:, 1, 1], t[:, 0, 1], t[:, 1, 0] = v[:, 0], v[:, 1], v[:, 2], v[:, 3]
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
        local = {"u": (o.u_p2.eval(self.pts3, self.cells) if len(self.cells)
                       else np.zeros((0, 2))),
                 "phi": (o.phi.eval(self.pts3, self.cells)[:, 0] if len(self.cells)
                         else np.zeros(0))}
        for name, f in o.dg.items():
            bs = f.function_space.dofmap.bs
            dofs = f.function_space.dofmap.list[self.cells, 0]
            local[name] = f.x.array.reshape(-1, bs)[dofs]
            if bs == 9:  # the in-plane block of a 3 x 3 output tensor
                local[name] = local[name].reshape(-1, 3, 3)[:, :2, :2]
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
                 diagnosis: dict | None = None, complete: bool | None = None) -> None:
    """fem.h5 per fem_h5_contract.md (rank 0 only; atomic). `complete` defaults to "no
    diagnosis"; a checkpoint or a stopped run writes False."""
    extra = dict(attrs)
    extra["grid_shape"] = np.asarray(extra.get("grid_shape", (0, 0)), dtype=np.int64)
    extra["complete"] = diagnosis is None if complete is None else complete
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
