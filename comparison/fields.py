"""Reading one state of each model through the file contracts, and the compared quantities.

homog.h5 (docs/design.md §4): `/frames/NNNNNN` rows per REV (`x`, `T`, `M`, `Mbar`, `eps`, `kappa`,
`phi`, `valid`) and optionally a regular grid. fem.h5 (docs/file-formats.md 'fem.h5'):
`/points` and `/steps/NNNNNN` datasets `u`, `phi`, `T`, `M`, `eps`, `kappa`, `eps_p_eq`.

Both sides use tension-positive stresses and ε_ij = u_i,j + e_ij3 φ, so the scalar quantities
below are taken the same way from both and need no sign flips. The couple stress of the DEM
side is the homogenised couple-stress tensor ⟨M̄⟩ of eq. (17) (m̄ ⊗ x, one vector in 2-d),
the counterpart of the continuum's m = B κ̄ (traction couple m·n); `couple_source="M"` takes
the stress-moment tensor ⟨M⟩ instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from common.config import ConfigError
from common.h5meta import input_h5

from .sampling import GridSampler, KernelSampler, ScatteredLinearSampler, regular_grid_axes

# scalar quantity name -> (description, unit) ; values from `scalar_quantity`
QUANTITIES = {
    "m1": ("couple stress m_31 (= m_1)", "N/mm"),
    "m2": ("couple stress m_32 (= m_2)", "N/mm"),
    "kappa1": ("curvature κ_31 = φ,1", "1/mm"),
    "kappa2": ("curvature κ_32 = φ,2", "1/mm"),
    "skew_stress": ("skew stress ½(T_12 − T_21)", "N/mm²"),
    "eps11": ("strain ε_11", "-"),
    "eps22": ("strain ε_22", "-"),
    "eps12": ("shear strain ½(ε_12 + ε_21)", "-"),
    "eps_skew": ("skew strain ½(ε_12 − ε_21)", "-"),
    "shear_strain": ("max. shear strain √(((ε11−ε22)/2)² + ε12²)", "-"),
    "phi": ("rotation φ_3", "rad"),
}
# Sign of each quantity under the mirror x1 -> -x1 (the biaxial test's symmetry about its
# vertical axis, which a conjugate band choice breaks): u1, T12, T21, ε12, ε21 change sign,
# the rotation φ is a pseudo-scalar (φ -> -φ), so κ1 = φ,1 and m1 keep theirs, κ2, m2 flip.
MIRROR_SIGN = {"m1": 1.0, "m2": -1.0, "kappa1": 1.0, "kappa2": -1.0, "skew_stress": -1.0,
               "eps11": 1.0, "eps22": 1.0, "eps12": -1.0, "eps_skew": -1.0,
               "shear_strain": 1.0, "phi": -1.0}
DEFAULT_QUANTITIES = ("m1", "m2", "kappa1", "kappa2", "skew_stress", "eps11", "eps22", "eps12",
                      "phi")
INDICATORS = {
    "dem": ("rotation", "shear_strain", "dissipation"),
    "fem": ("plastic_strain", "rotation", "shear_strain"),
}


@dataclass
class ModelState:
    """One state of one model: raw fields at its own points and a sampler for them."""

    model: str                       # "dem" or "fem"
    points: np.ndarray               # (P, 2), mm, aligned coordinates
    fields: dict[str, np.ndarray]    # T (P,2,2), M (P,2), eps (P,2,2), kappa (P,2), phi (P,), ...
    sampler: object                  # callable(values (P,...), targets (K,2)) -> (K,...)
    spacing: float                   # typical point spacing (mm)
    axial_strain: float
    label: str                       # frame / step identifier
    meta: dict = field(default_factory=dict)
    grid: tuple | None = None        # (xs, ys, order) when the points are a regular grid

    def sample(self, name: str, targets: np.ndarray) -> np.ndarray:
        """A named scalar quantity at `targets` (K, 2)."""
        return self.sampler(self.scalar(name), targets)

    def scalar(self, name: str) -> np.ndarray:
        return scalar_quantity(self.fields, name)

    def sample_mirrored(self, name: str, targets: np.ndarray, x_axis: float) -> np.ndarray:
        """The quantity of the state mirrored about the vertical line x = x_axis."""
        t = np.asarray(targets, float).copy()
        t[:, 0] = 2.0 * x_axis - t[:, 0]
        return MIRROR_SIGN[name] * self.sample(name, t)

    def shifted(self, offset) -> ModelState:
        """The same state with its coordinates translated by `offset` (mm)."""
        pts = self.points + np.asarray(offset, float)
        return _with_points(self, pts)


def scalar_quantity(f: dict[str, np.ndarray], name: str) -> np.ndarray:
    T, eps = f.get("T"), f.get("eps")
    if name == "m1":
        return f["M"][:, 0]
    if name == "m2":
        return f["M"][:, 1]
    if name == "kappa1":
        return f["kappa"][:, 0]
    if name == "kappa2":
        return f["kappa"][:, 1]
    if name == "skew_stress":
        return 0.5 * (T[:, 0, 1] - T[:, 1, 0])
    if name == "eps11":
        return eps[:, 0, 0]
    if name == "eps22":
        return eps[:, 1, 1]
    if name == "eps12":
        return 0.5 * (eps[:, 0, 1] + eps[:, 1, 0])
    if name == "eps_skew":
        return 0.5 * (eps[:, 0, 1] - eps[:, 1, 0])
    if name == "shear_strain":
        e12 = 0.5 * (eps[:, 0, 1] + eps[:, 1, 0])
        return np.hypot(0.5 * (eps[:, 0, 0] - eps[:, 1, 1]), e12)
    if name == "phi":
        return f["phi"]
    if name in f and np.ndim(f[name]) == 1:
        return f[name]
    raise KeyError(f"quantity {name!r}; allowed: {', '.join(QUANTITIES)}")


def indicator(state: ModelState, name: str) -> np.ndarray:
    """Localisation indicator at the state's points (large inside the band)."""
    if name == "rotation":
        phi = state.fields["phi"]
        return np.abs(phi - np.nanmedian(phi))  # rigid-body part of the rotation removed
    if name == "shear_strain":
        return scalar_quantity(state.fields, "shear_strain")
    if name == "plastic_strain":
        return state.fields["eps_p_eq"]
    if name == "dissipation":
        if "dissipation" not in state.fields:
            raise KeyError("indicator 'dissipation' needs a `dissipation` field in homog.h5; "
                           "allowed here: rotation, shear_strain")
        return state.fields["dissipation"]
    raise KeyError(f"indicator {name!r}; allowed: {', '.join(sorted(set(sum(INDICATORS.values(), ()))))}")


def _with_points(state: ModelState, pts: np.ndarray) -> ModelState:
    if state.grid is not None:
        xs, ys, order = state.grid
        off = pts[0] - state.points[0]
        grid = (xs + off[0], ys + off[1], order)
        sampler = _grid_sampler(grid, state.sampler.order)
    elif isinstance(state.sampler, KernelSampler):
        grid = None
        sampler = KernelSampler(pts, state.sampler.length, state.sampler.cutoff)
    else:
        grid = None
        sampler = ScatteredLinearSampler(pts)
    return ModelState(state.model, pts, state.fields, sampler, state.spacing, state.axial_strain,
                      state.label, {k: v for k, v in state.meta.items() if k != "_cache"}, grid)


def _grid_sampler(grid, order):
    xs, ys, index = grid
    return GridSampler(xs, ys, order, index=index)


def _frame_names(group: h5py.Group) -> list[str]:
    return sorted(group.keys(), key=lambda k: int(k))


def _pick(names: list[str], group: h5py.Group, which, strain_attr="axial_strain") -> str:
    """`which`: None (last), an int (frame/step number) or ('strain', value) (nearest)."""
    if which is None:
        return names[-1]
    if isinstance(which, tuple):
        target = float(which[1])
        strains = np.asarray([float(group[n].attrs.get(strain_attr, np.nan)) for n in names])
        if not np.any(np.isfinite(strains)):   # e.g. mesh runs store no axial strain
            return names[-1]
        return names[int(np.nanargmin(np.abs(strains - target)))]
    for n in names:
        if int(n) == int(which):
            return n
    raise KeyError(f"frame/step {which!r}; available: {', '.join(names[:3])} ... {names[-1]}")


# The file formats this reader understands (major versions) and the dimension it compares.
KNOWN_FORMATS = {"homog": ("homog-1",), "fem": ("1", "fem-1")}


def check_format(f: h5py.File, path, kind: str) -> None:
    """Refuse a file that is not a 2-d homog.h5 / fem.h5 of a known format_version."""
    fv = str(f.attrs.get("format_version", ""))
    if fv.split(".")[0] not in KNOWN_FORMATS[kind]:
        raise ConfigError(f"{path}:format_version", fv,
                          f"a {kind} file of format " + " or ".join(KNOWN_FORMATS[kind]))
    dim = int(f.attrs.get("dim", 2))
    if dim != 2:
        raise ConfigError(f"{path}:dim", dim, "2 (the comparison is plane strain)")


def read_fem(path: str | Path, step=None, order: int = 1) -> ModelState:
    """One step of fem.h5 (`path` is the file or the directory holding fem.h5)."""
    path = Path(path)
    if path.is_dir():
        path = path / "fem.h5"
    with input_h5(path, "fem_out", "fem.h5") as f:
        check_format(f, path, "fem")
        pts = f["points"][()][:, :2].astype(float)
        names = _frame_names(f["steps"])
        if not names:
            raise ValueError(f"{path}: /steps is empty")
        name = _pick(names, f["steps"], step)
        g = f["steps"][name]
        fields = {k: g[k][()].astype(float) for k in g.keys()
                  if isinstance(g[k], h5py.Dataset)}
        meta = {k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()
                if k in ("width", "height", "pressure", "internal_length", "dim")}
        meta["file"] = str(path)
        strain = float(g.attrs.get("axial_strain", np.nan))
        spacing_attr = f["points"].attrs.get("spacing")
    if "phi" in fields:
        fields["phi"] = fields["phi"].reshape(len(pts), -1)[:, 0]
    grid = regular_grid_axes(pts)
    if grid is not None:
        sampler = _grid_sampler(grid, order)
        spacing = sampler.spacing
    else:
        sampler = ScatteredLinearSampler(pts)
        spacing = float(spacing_attr) if spacing_attr is not None else sampler.spacing
    return ModelState("fem", pts, fields, sampler, spacing, strain, f"step {name}", meta, grid)


def read_homog(path: str | Path, frame=None, kernel_length: float | None = None,
               couple_source: str = "Mbar", use_grid: bool = False, order: int = 1) -> ModelState:
    """One frame of homog.h5: by default the valid REVs sampled by the MLS kernel (length
    `kernel_length`, default rev_radius/2 in mm; exact for linear fields); with `use_grid` the file's
    own regular grid (homogenisation's Shepard-Gaussian grid, bilinear between its nodes)."""
    path = Path(path)
    if couple_source not in ("Mbar", "M"):
        raise ValueError(f"couple_source {couple_source!r}; allowed: 'Mbar', 'M'")
    with input_h5(path, "homog_h5", "homog.h5") as f:
        check_format(f, path, "homog")
        names = _frame_names(f["frames"])
        if not names:
            raise ValueError(f"{path}: /frames is empty")
        name = _pick(names, f["frames"], frame)
        g = f["frames"][name]
        strain = float(g.attrs.get("axial_strain", np.nan))
        rev_size = float(f.attrs.get("rev_size", np.nan))      # in mean diameters
        rev_radius = float(f.attrs.get("rev_radius", np.nan))  # the same in mm
        meta = {"file": str(path), "rev_size": rev_size, "rev_radius": rev_radius,
                "frame": int(name),
                "source": str(f.attrs.get("source", ""))}
        if use_grid and "grid" in g:
            pts, fields = _read_homog_grid(g["grid"], couple_source)
            meta["sampling"] = "homog.h5 grid"
        else:
            pts, fields = _read_homog_revs(g, couple_source)
            meta["sampling"] = "MLS kernel over REV centres"
    if "grid" in meta["sampling"]:
        grid = regular_grid_axes(pts)
        if grid is None:
            raise ValueError(f"{path}: frame {name} grid/ points are not a regular grid")
        sampler = _grid_sampler(grid, order)
        spacing = sampler.spacing
    else:
        grid = None
        if kernel_length is None:   # half the REV radius in mm (rev_size is in diameters)
            kernel_length = (0.5 * rev_radius if np.isfinite(rev_radius) and rev_radius > 0
                             else None)
        if kernel_length is None:  # no rev_radius attribute: two REV spacings
            kernel_length = 2.0 * KernelSampler(pts, 1.0).spacing
        sampler = KernelSampler(pts, kernel_length)
        spacing = sampler.spacing
        meta["kernel_length"] = float(kernel_length)
    return ModelState("dem", pts, fields, sampler, spacing, strain, f"frame {name}", meta, grid)


def _as2(phi: np.ndarray, n: int) -> np.ndarray:
    return np.asarray(phi, float).reshape(n, -1)[:, 0]


def _read_homog_revs(g: h5py.Group, couple_source: str):
    valid = g["valid"][()].astype(bool) if "valid" in g else None
    x = g["x"][()].astype(float)[:, :2]
    keep = valid if valid is not None else np.ones(len(x), bool)
    fields = {}
    for key in ("T", "eps", "kappa", "phi", "dissipation", "volume"):
        if key in g:
            fields[key] = g[key][()].astype(float)[keep]
    fields["M"] = g[couple_source][()].astype(float)[keep]
    if "phi" in fields:
        fields["phi"] = _as2(fields["phi"], int(keep.sum()))
    return x[keep], fields


def _read_homog_grid(gg: h5py.Group, couple_source: str):
    """Grid layout: `x` (ny, nx, 2) or (P, 2) points and fields shaped (ny, nx, ...) or (P, ...);
    NaN marks grid points outside the specimen."""
    x = gg["x"][()].astype(float)
    lead = x.shape[:-1]
    P = int(np.prod(lead))
    pts = x.reshape(P, -1)[:, :2]
    fields = {}
    for key in ("T", "eps", "kappa", "phi", "dissipation", couple_source):
        if key in gg:
            v = gg[key][()].astype(float)
            fields["M" if key == couple_source else key] = v.reshape((P,) + v.shape[len(lead):])
    if "phi" in fields:
        fields["phi"] = _as2(fields["phi"], P)
    return pts, fields


def disc_average_grid(state: ModelState, radius: float) -> dict[str, np.ndarray]:
    """Every field of a grid state averaged over a disc of `radius` (mm) around each node,
    normalised over the nodes that carry a value (the specimen's edge is not a zero)."""
    from scipy.ndimage import convolve

    if state.grid is None:
        raise ValueError("disc_average_grid needs a state on a regular grid (fem.h5)")
    xs, ys, order = state.grid
    hx, hy = float(np.diff(xs).mean()), float(np.diff(ys).mean())
    rx, ry = int(radius // hx), int(radius // hy)
    yy, xx = np.mgrid[-ry:ry + 1, -rx:rx + 1]
    disc = ((xx * hx) ** 2 + (yy * hy) ** 2 <= radius**2 * (1 + 1e-9)).astype(float)
    out = {}
    for name, v in state.fields.items():
        a = np.asarray(v, float)[order]
        flat = a.reshape(a.shape[0], a.shape[1], -1)
        res = np.empty_like(flat)
        for c in range(flat.shape[2]):
            comp = flat[:, :, c]
            ok = np.isfinite(comp)
            num = convolve(np.where(ok, comp, 0.0), disc, mode="constant")
            den = convolve(ok.astype(float), disc, mode="constant")
            res[:, :, c] = np.where(ok, num / np.where(den > 0, den, 1.0), np.nan)
        back = np.empty((len(state.points),) + a.shape[2:])
        back[order.ravel()] = res.reshape((-1,) + a.shape[2:])
        out[name] = back
    return out


def as_homogenised(fem: ModelState, dem: ModelState, configuration: str = "current"
                   ) -> ModelState:
    """The continuum as the homogeniser sees it: every field of the FEM state (on its
    reference grid, as read from fem.h5) averaged over the REV disc (radius = the homog.h5
    REV radius) and sampled at the DEM's REV centres, in the current configuration
    x = X + u(X) by default; with the DEM's own kernel sampler. From here on both models
    pass the same smoothing, sampling and detector (docs/design.md §7)."""
    from .sampling import DeformedGridSampler

    radius = float(dem.meta.get("rev_radius", np.nan))
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError("the DEM state has no rev_radius (homog.h5 attribute)")
    avg = disc_average_grid(fem, radius)
    sampler = fem.sampler
    if configuration == "current":
        sampler = DeformedGridSampler(fem.sampler, fem.fields["u"])
    fields = {k: sampler(v, dem.points) for k, v in avg.items()}
    inside = np.all(np.isfinite(fields["eps"].reshape(len(dem.points), -1)), axis=1)
    pts = dem.points[inside]
    fields = {k: v[inside] for k, v in fields.items()}
    meta = {k: v for k, v in fem.meta.items() if k != "_cache"}
    meta.update(window="REV disc", rev_radius=radius, deformed=configuration == "current",
                kernel_length=dem.meta.get("kernel_length"))
    length = (dem.sampler.length if isinstance(dem.sampler, KernelSampler)
              else dem.meta.get("kernel_length") or radius / 2)
    ks = KernelSampler(pts, length)
    return ModelState("fem", pts, fields, ks, ks.spacing, fem.axial_strain, fem.label, meta)
