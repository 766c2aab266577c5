"""Evaluating a model's fields at arbitrary points (docs/design.md §7).

Two samplers, both exact for fields linear in x:

- `GridSampler`: data on a regular (tensor-product) grid, e.g. fem.h5 `/points` or a
  homog.h5 grid. Piecewise bilinear (order 1, error O(h²)) or cubic spline (order 3,
  O(h⁴)) interpolation, NaN outside the grid.
- `KernelSampler`: data at scattered REV centres. A moving-least-squares fit of a linear
  polynomial with a Gaussian weight exp(-r²/2ℓ²), cut off at 3ℓ: f(x) = a + b·(y − x) fitted
  around each target x, f(x) ≈ a. Linear fields are reproduced exactly; a smooth field is
  smoothed by a Gaussian of width ℓ (error O(ℓ²) from its curvature). **Default ℓ is half
  the REV size**, so the kernel averages about as far as one REV reaches. With fewer than 3
  non-collinear neighbours it falls back to the weighted mean; with none it returns NaN.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import LinearNDInterpolator, RectBivariateSpline
from scipy.spatial import cKDTree


def regular_grid_axes(points: np.ndarray, rtol: float = 1e-6):
    """(xs, ys, order) if `points` (P, 2) form a full tensor grid, else None.

    `order` maps grid index (iy, ix) -> row of `points` (shape (ny, nx))."""
    pts = np.asarray(points, float)
    span = float(np.ptp(pts, axis=0).max()) or 1.0
    tol = rtol * span
    xs = _unique_sorted(pts[:, 0], tol)
    ys = _unique_sorted(pts[:, 1], tol)
    if xs.size * ys.size != pts.shape[0] or xs.size < 2 or ys.size < 2:
        return None
    ix = np.clip(np.searchsorted(xs, pts[:, 0] - tol), 0, xs.size - 1)
    iy = np.clip(np.searchsorted(ys, pts[:, 1] - tol), 0, ys.size - 1)
    if (np.abs(xs[ix] - pts[:, 0]).max() > tol) or (np.abs(ys[iy] - pts[:, 1]).max() > tol):
        return None
    order = -np.ones((ys.size, xs.size), dtype=np.int64)
    order[iy, ix] = np.arange(pts.shape[0])
    if (order < 0).any():
        return None
    return xs, ys, order


def _cell(axis: np.ndarray, v: np.ndarray):
    i = np.clip(np.searchsorted(axis, v, side="right") - 1, 0, axis.size - 2)
    return i, (v - axis[i]) / (axis[i + 1] - axis[i])


def _unique_sorted(v: np.ndarray, tol: float) -> np.ndarray:
    s = np.sort(v)
    keep = np.concatenate([[True], np.diff(s) > tol])
    return s[keep]


class GridSampler:
    """Interpolate fields given on a regular grid: values shaped (ny, nx, ...), or (P, ...)
    at scattered-order points when `index` (ny, nx) maps grid nodes to point rows."""

    def __init__(self, xs: np.ndarray, ys: np.ndarray, order: int = 1,
                 index: np.ndarray | None = None):
        if order not in (1, 3):
            raise ValueError(f"interpolation order {order!r}; allowed: 1, 3")
        self.xs, self.ys, self.order = np.asarray(xs, float), np.asarray(ys, float), order
        self.index = index
        self.spacing = float(min(np.diff(self.xs).min(), np.diff(self.ys).min()))

    def _bilinear(self, flat, tgt):
        return _bilinear_impl(self.xs, self.ys, flat, tgt)

    def __call__(self, values: np.ndarray, targets: np.ndarray) -> np.ndarray:
        values = np.asarray(values, float)
        if self.index is not None:
            values = values[self.index]
        trailing = values.shape[2:]
        flat = values.reshape(values.shape[0], values.shape[1], -1)
        tgt = np.asarray(targets, float)
        inside = ((tgt[:, 0] >= self.xs[0]) & (tgt[:, 0] <= self.xs[-1])
                  & (tgt[:, 1] >= self.ys[0]) & (tgt[:, 1] <= self.ys[-1]))
        out = np.full((tgt.shape[0], flat.shape[2]), np.nan)
        if self.order == 1:
            out[inside] = self._bilinear(flat, tgt[inside])
            return out.reshape((tgt.shape[0],) + trailing)
        for c in range(flat.shape[2]):
            comp = flat[:, :, c]
            if not np.isfinite(comp).all():
                raise ValueError("cubic interpolation needs a grid without NaN; use order 1")
            # tensor-product cubic spline through the nodes
            spl = RectBivariateSpline(self.ys, self.xs, comp, kx=3, ky=3, s=0)
            out[inside, c] = spl.ev(tgt[inside, 1], tgt[inside, 0])
        return out.reshape((tgt.shape[0],) + trailing)


def _bilinear_impl(xs, ys, flat, tgt):
    """Bilinear interpolation in the cell holding each target (a NaN node spoils only the
    four cells around it)."""
    i, tx = _cell(xs, tgt[:, 0])
    j, ty = _cell(ys, tgt[:, 1])
    tx, ty = tx[:, None], ty[:, None]
    return ((1 - tx) * (1 - ty) * flat[j, i] + tx * (1 - ty) * flat[j, i + 1]
            + (1 - tx) * ty * flat[j + 1, i] + tx * ty * flat[j + 1, i + 1])


class DeformedGridSampler:
    """Fields on a regular reference grid X, evaluated at current points x = X + u(X): for
    each target the material point X is found by the fixed-point iteration
    X <- x − u(X) (u bilinear on the grid; it contracts while |grad u| < 1, which holds for
    the strains of a biaxial test), then the grid sampler is evaluated at X. Exact for
    fields and displacements linear in X, as the bilinear grid itself."""

    def __init__(self, grid: GridSampler, u: np.ndarray, tol: float = 1e-10,
                 max_iter: int = 100):
        self.grid, self.tol, self.max_iter = grid, tol, max_iter
        u = np.asarray(u, float)
        if grid.index is not None:
            u = u[grid.index]
        self.u = u[..., :2]
        self.spacing = grid.spacing

    def material_points(self, targets: np.ndarray) -> np.ndarray:
        xs, ys = self.grid.xs, self.grid.ys
        x = np.asarray(targets, float)
        flat = self.u.reshape(self.u.shape[0], self.u.shape[1], 2)
        X = x.copy()
        scale = max(np.ptp(xs), np.ptp(ys))
        for _ in range(self.max_iter):
            Xc = np.column_stack([np.clip(X[:, 0], xs[0], xs[-1]),
                                  np.clip(X[:, 1], ys[0], ys[-1])])
            new = x - _bilinear_impl(xs, ys, flat, Xc)
            done = np.nanmax(np.abs(new - X)) <= self.tol * scale
            X = new
            if done:
                break
        return X

    def __call__(self, values: np.ndarray, targets: np.ndarray) -> np.ndarray:
        return self.grid(values, self.material_points(targets))


class ScatteredLinearSampler:
    """Piecewise-linear interpolation on the Delaunay triangulation (exact for linear fields)."""

    def __init__(self, points: np.ndarray):
        self.points = np.asarray(points, float)
        tree = cKDTree(self.points)
        d, _ = tree.query(self.points, k=2)
        self.spacing = float(np.median(d[:, 1]))
        self._tri = None

    def __call__(self, values: np.ndarray, targets: np.ndarray) -> np.ndarray:
        values = np.asarray(values, float)
        flat = values.reshape(values.shape[0], -1)
        interp = LinearNDInterpolator(self.points, flat, fill_value=np.nan)
        return interp(np.asarray(targets, float)).reshape((len(targets),) + values.shape[1:])


class KernelSampler:
    """Moving least squares (linear basis, Gaussian weight of width `length`) over REV centres."""

    def __init__(self, centres: np.ndarray, length: float, cutoff: float = 3.0):
        if not length > 0:
            raise ValueError(f"kernel length {length!r}; allowed: > 0")
        self.centres = np.asarray(centres, float)
        self.length, self.cutoff = float(length), float(cutoff)
        self.tree = cKDTree(self.centres)
        d, _ = self.tree.query(self.centres, k=2)
        self.spacing = float(np.median(d[:, 1]))

    def matrix(self, targets: np.ndarray):
        """Sparse (K, n_centres) matrix W with (W f)_k the MLS fit at target k."""
        from scipy.sparse import csr_matrix

        tg = np.asarray(targets, float)
        ell = self.length
        lists = self.tree.query_ball_point(tg, self.cutoff * ell)
        counts = np.fromiter((len(v) for v in lists), dtype=np.int64, count=len(lists))
        rows = np.repeat(np.arange(len(tg)), counts)
        cols = np.concatenate([np.asarray(v, dtype=np.int64) for v in lists]) if rows.size \
            else np.empty(0, np.int64)
        dx = (self.centres[cols] - tg[rows]) / ell          # scaled for conditioning
        g = np.exp(-0.5 * np.einsum("ij,ij->i", dx, dx))
        P = np.column_stack([np.ones(rows.size), dx])        # linear basis (1, dx, dy)
        A = np.zeros((len(tg), 3, 3))
        for a in range(3):
            for b in range(a, 3):
                A[:, a, b] = A[:, b, a] = np.bincount(rows, g * P[:, a] * P[:, b],
                                                      minlength=len(tg))
        # MLS needs >= 3 non-collinear neighbours; otherwise the Gaussian-weighted mean
        det = np.linalg.det(A)
        scale = A[:, 0, 0] ** 3
        good = (counts >= 3) & (det > 1e-8 * np.where(scale > 0, scale, 1.0))
        coef = np.zeros((len(tg), 3))
        coef[:, 0] = np.where(A[:, 0, 0] > 0, 1.0 / np.where(A[:, 0, 0] > 0, A[:, 0, 0], 1), 0)
        if good.any():
            rhs = np.zeros((int(good.sum()), 3, 1))
            rhs[:, 0, 0] = 1.0
            coef[good] = np.linalg.solve(A[good], rhs)[:, :, 0]
        w = g * np.einsum("ij,ij->i", P, np.where(good[rows, None], coef[rows], 0.0))
        w = np.where(good[rows], w, g * coef[rows, 0])
        return csr_matrix((w, (rows, cols)), shape=(len(tg), len(self.centres)))

    def __call__(self, values: np.ndarray, targets: np.ndarray) -> np.ndarray:
        values = np.asarray(values, float)
        flat = values.reshape(values.shape[0], -1)
        W = self.matrix(targets)
        finite = np.isfinite(flat).all(axis=1)
        if finite.all():
            res = W @ flat
        else:  # drop non-finite samples and renormalise the remaining weights
            Wf = W[:, finite]
            tot = np.asarray(Wf.sum(axis=1)).ravel()
            res = (Wf @ flat[finite]) / np.where(tot != 0, tot, np.nan)[:, None]
        res = np.asarray(res, float)
        res[np.diff(W.indptr) == 0] = np.nan
        return res.reshape((len(targets),) + values.shape[1:])


def grid_over(points: np.ndarray, spacing: float, margin: float = 0.0):
    """Axes (xs, ys) of a regular grid of about `spacing` covering the bounding box."""
    lo = points.min(axis=0) + margin
    hi = points.max(axis=0) - margin
    nx = max(int(round((hi[0] - lo[0]) / spacing)) + 1, 2)
    ny = max(int(round((hi[1] - lo[1]) / spacing)) + 1, 2)
    return np.linspace(lo[0], hi[0], nx), np.linspace(lo[1], hi[1], ny)


def mesh_points(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Grid points in row-major order (y slow, x fast), shape (ny·nx, 2)."""
    X, Y = np.meshgrid(xs, ys)
    return np.column_stack([X.ravel(), Y.ravel()])
