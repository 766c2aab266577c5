"""Derived fields of the REV averages and their interpolation onto a regular grid.

Invariants (tension positive, as T): pressure p = -tr sym<T> / D (2-d: the in-plane mean),
q = sqrt(3/2 s:s) with s the D-dimensional deviator of sym<T>; skew stress = (T12 - T21)/2
in 2-d (signed, as the maps of the paper's Fig. 5), the magnitude of the axial vector of
skw<T> in 3-d; couple stress = |<M̄>| (Euclidean norm of its components); volumetric strain
tr<eps>, deviatoric strain sqrt(2/3 e:e) with e the deviator of sym<eps>; skew strain
(eps12 - eps21)/2 (2-d, signed, as comparison/) or the axial-vector magnitude (3-d); curvature = |<kappa>|.

Grid kernel: a normalised (Shepard) Gaussian, w = exp(-|x - x_R|^2 / (2 s^2)) cut at
3 s, s = `width` (default: the grid spacing), over the valid REVs at their centroids; a
node whose total weight is below 1e-3 (no REV within about 3.7 s) is NaN.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

FIELDS = ("T", "M", "Mbar", "eps", "kappa", "phi", "residual_force", "residual_moment")
SCALARS = ("pressure", "q", "skew_stress", "couple_stress", "eps_vol", "eps_dev",
           "skew_strain", "curvature", "phi", "residual_force", "residual_moment",
           "volume", "n_particles", "n_boundary")


def _skew_scalar(A):
    D = A.shape[-1]
    if D == 2:
        return 0.5 * (A[:, 0, 1] - A[:, 1, 0])
    w = 0.5 * np.stack([A[:, 2, 1] - A[:, 1, 2], A[:, 0, 2] - A[:, 2, 0],
                        A[:, 1, 0] - A[:, 0, 1]], 1)
    return np.linalg.norm(w, axis=1)


def derived_fields(out: dict) -> dict[str, np.ndarray]:
    T, eps = out["T"], out["eps"]
    D = T.shape[-1]
    I = np.eye(D)
    Ts = 0.5 * (T + np.swapaxes(T, 1, 2))
    tr = np.trace(Ts, axis1=1, axis2=2)
    s = Ts - tr[:, None, None] / D * I
    es = 0.5 * (eps + np.swapaxes(eps, 1, 2))
    etr = np.trace(es, axis1=1, axis2=2)
    e = es - etr[:, None, None] / D * I
    R = T.shape[0]
    return {
        "T_sym": Ts,
        "T_skew": T - Ts,
        "pressure": -tr / D,
        "q": np.sqrt(1.5 * np.einsum("rij,rij->r", s, s)),
        "skew_stress": _skew_scalar(T),
        "couple_stress": np.linalg.norm(out["Mbar"].reshape(R, -1), axis=1),
        "eps_vol": etr,
        "eps_dev": np.sqrt(2.0 / 3.0 * np.einsum("rij,rij->r", e, e)),
        "skew_strain": _skew_scalar(eps),
        "curvature": np.linalg.norm(out["kappa"].reshape(R, -1), axis=1),
    }


def scalar_field(out: dict, name: str) -> np.ndarray:
    """A scalar per REV: a derived field, `phi` (2-d) or a component such as `T[0,1]`,
    `Mbar[1]`, `kappa[2,0]`."""
    if "[" in name:
        base, idx = name.split("[", 1)
        idx = tuple(int(t) for t in idx.rstrip("]").split(","))
        return np.asarray(out[base])[(slice(None),) + idx]
    if name not in out and name in ("pressure", "q", "skew_stress", "couple_stress",
                                    "eps_vol", "eps_dev", "skew_strain", "curvature"):
        out = {**out, **derived_fields(out)}
    val = np.asarray(out[name])
    if val.ndim == 2 and val.shape[1] == 1:
        val = val[:, 0]
    if val.ndim != 1:
        raise KeyError(f"{name} is not a scalar field; give a component, e.g. {name}[0,1]")
    return val


def grid_nodes(x: np.ndarray, spacing: float):
    lo, hi = np.nanmin(x, 0), np.nanmax(x, 0)
    axes = [np.arange(lo[k], hi[k] + 0.5 * spacing, spacing) for k in range(x.shape[1])]
    shape = tuple(a.size for a in axes)
    nodes = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], 1)
    return nodes, shape


def interpolate_to_grid(out: dict, spacing: float, width: float | None = None,
                        names=None) -> dict[str, np.ndarray]:
    """Fields of `out` (REV rows) on a regular grid: {'x': nodes G x D, 'shape': ..., name:
    G x ...}; kernel in the module docstring."""
    s = float(width or spacing)
    valid = np.asarray(out["valid"], bool)
    xr = out["x"][valid]
    nodes, shape = grid_nodes(out["x"][valid] if valid.any() else out["x"], spacing)
    res = {"x": nodes, "shape": np.array(shape)}
    names = names or [k for k in out if not k.startswith("_") and k not in
                      ("centre", "x", "x_centre", "valid", "volume_polygon",
                       "volume_tessellation")]
    if not valid.any():
        for k in names:
            res[k] = np.full((nodes.shape[0],) + np.shape(out[k])[1:], np.nan)
        return res
    dm = cKDTree(nodes).sparse_distance_matrix(cKDTree(xr), 3.0 * s, output_type="coo_matrix")
    w = np.exp(-dm.data ** 2 / (2.0 * s * s))
    wsum = np.bincount(dm.row, w, minlength=nodes.shape[0])
    empty = wsum < 1e-3
    for k in names:
        v = np.asarray(out[k], dtype=np.float64)[valid]
        flat = v.reshape(v.shape[0], -1)
        acc = np.zeros((nodes.shape[0], flat.shape[1]))
        np.add.at(acc, dm.row, w[:, None] * flat[dm.col])
        acc /= np.where(empty, 1.0, wsum)[:, None]
        acc[empty] = np.nan
        res[k] = acc.reshape((nodes.shape[0],) + v.shape[1:])
    return res
