"""Straight cuts along which both models are sampled (paper Fig. 6 (b)).

A cut is a segment p0 -> p1 with `n` equally spaced points and the arc length s measured from
the band crossing (s = 0 where the cut meets the band's centre line, when a band is given),
so profiles of both models share one abscissa.

Spec strings (CLI `--cut`):
- `horizontal` (through the band at the height of its centre) or `horizontal:y=Y` (mm);
- `normal` (normal to the band through its centre) or `normal:y=Y` (through x_c(Y), Y);
- `line:X0,Y0,X1,Y1` (any segment, mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.config import ConfigError


@dataclass
class Cut:
    kind: str
    p0: np.ndarray
    p1: np.ndarray
    n: int
    origin: np.ndarray          # point where s = 0

    @property
    def points(self) -> np.ndarray:
        t = np.linspace(0.0, 1.0, self.n)[:, None]
        return self.p0[None, :] * (1 - t) + self.p1[None, :] * t

    @property
    def direction(self) -> np.ndarray:
        d = self.p1 - self.p0
        return d / np.linalg.norm(d)

    @property
    def s(self) -> np.ndarray:
        return (self.points - self.origin) @ self.direction

    def to_json(self) -> dict:
        return {"kind": self.kind, "p0": self.p0.tolist(), "p1": self.p1.tolist(),
                "n": self.n, "origin": self.origin.tolist()}


def _segment_in_box(point, direction, box):
    """Intersection of the line point + t·direction with the box ((x0, y0), (x1, y1))."""
    (x0, y0), (x1, y1) = box
    lo, hi = -np.inf, np.inf
    for k, (a, b) in enumerate(((x0, x1), (y0, y1))):
        if abs(direction[k]) < 1e-14:
            if not a <= point[k] <= b:
                raise ValueError("cut line misses the specimen")
            continue
        t1, t2 = (a - point[k]) / direction[k], (b - point[k]) / direction[k]
        lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
    if not hi > lo:
        raise ValueError("cut line misses the specimen")
    return point + lo * direction, point + hi * direction


def horizontal_cut(y: float, box, n: int = 201, band=None) -> Cut:
    (x0, _), (x1, _) = box
    p0, p1 = np.array([x0, y]), np.array([x1, y])
    origin = np.array([band.x_at(y), y]) if band is not None else p0.copy()
    return Cut("horizontal", p0, p1, n, origin)


def normal_cut(band, box, n: int = 201, y: float | None = None) -> Cut:
    c = np.asarray(band.centre, float) if y is None else np.array([band.x_at(y), y])
    nrm = band.normal
    if nrm[0] < 0:  # left to right
        nrm = -nrm
    p0, p1 = _segment_in_box(c, nrm, box)
    return Cut("normal", p0, p1, n, c)


def line_cut(p0, p1, n: int = 201, band=None) -> Cut:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    origin = p0.copy()
    if band is not None:  # s = 0 at the crossing with the centre line, if there is one
        d, c, e = p1 - p0, np.asarray(band.centre), np.asarray(band.direction)
        A = np.column_stack([d, -e])
        if abs(np.linalg.det(A)) > 1e-12:
            t, _ = np.linalg.solve(A, c - p0)
            origin = p0 + t * d
    return Cut("line", p0, p1, n, origin)


def cut_point(pattern, box, which: int = 0) -> np.ndarray:
    """Where a cut crosses band `which` (0: the dominant one) of a BandPattern: its centre
    for a single band; for a conjugate pair the middle of that band's longer arm (crossing
    to specimen edge), so that a cut there meets one band and not the crossing of both."""
    b = pattern.bands[which]
    c = np.asarray(b.centre, float)
    if pattern.kind != "pair" or pattern.crossing is None:
        return c
    x = np.asarray(pattern.crossing, float)
    try:
        p0, p1 = _segment_in_box(x, np.asarray(b.direction, float), box)
    except ValueError:        # the lines cross outside the specimen: two separate bands
        return c
    end = p0 if np.linalg.norm(p0 - x) >= np.linalg.norm(p1 - x) else p1
    return 0.5 * (x + end)


def symmetric_normal_cut(band, point, box, n: int = 201, half_length=None) -> Cut:
    """Normal to `band` through `point` (on its centre line), s in [−L, L] (L: the shorter
    side inside the box, or `half_length`), s = 0 on the centre line, s increasing to +x."""
    nrm = band.normal
    if nrm[0] < 0:
        nrm = -nrm
    c = np.asarray(point, float)
    p0, p1 = _segment_in_box(c, nrm, box)
    L = min(np.linalg.norm(p0 - c), np.linalg.norm(p1 - c))
    if half_length is not None:
        L = min(L, half_length)
    return Cut("normal", c - L * nrm, c + L * nrm, n, c)


def normal_half_length(band, point, box) -> float:
    c = np.asarray(point, float)
    nrm = band.normal
    p0, p1 = _segment_in_box(c, nrm, box)
    return float(min(np.linalg.norm(p0 - c), np.linalg.norm(p1 - c)))


def parse_cut(spec: str) -> dict:
    """Validate a `--cut` spec string; returns {'kind': ..., params}."""
    kind, _, rest = spec.partition(":")
    try:
        if kind == "horizontal":
            if not rest:
                return {"kind": "horizontal", "y": None}
            key, _, val = rest.partition("=")
            if key != "y":
                raise ValueError
            return {"kind": "horizontal", "y": float(val)}
        if kind == "normal":
            if not rest:
                return {"kind": "normal", "y": None}
            key, _, val = rest.partition("=")
            if key != "y":
                raise ValueError
            return {"kind": "normal", "y": float(val)}
        if kind == "line":
            v = [float(t) for t in rest.split(",")]
            if len(v) != 4 or (v[0], v[1]) == (v[2], v[3]):
                raise ValueError
            return {"kind": "line", "p0": v[:2], "p1": v[2:]}
    except ValueError:
        pass
    raise ConfigError("cut", spec, "horizontal, horizontal:y=Y, normal, normal:y=Y, "
                      "line:X0,Y0,X1,Y1 (mm, two distinct points)")


def make_cut(spec: dict, box, band=None, n: int = 201, point=None) -> Cut:
    """`point`: where a cut without y crosses the band (default the band's centre)."""
    kind = spec["kind"]
    if kind in ("horizontal", "normal") and band is None and spec.get("y") is None:
        raise ValueError(f"a '{kind}' cut without y needs a detected band")
    if kind == "horizontal":
        y = spec["y"] if spec.get("y") is not None else \
            (point[1] if point is not None else band.centre[1])
        return horizontal_cut(y, box, n, band)
    if kind == "normal":
        if band is None:
            raise ValueError("a 'normal' cut needs a detected band")
        y = spec.get("y") if spec.get("y") is not None else \
            (point[1] if point is not None else None)
        return normal_cut(band, box, n, y)
    return line_cut(spec["p0"], spec["p1"], n, band)


def band_lines(band, box, half_length: float, n_lines: int = 15, trim: float = 0.15):
    """Points (n_lines, n, 2) of normal cuts spread along `band` for a mean profile across
    it: n_lines positions over the band's centre line inside the box, its `trim` fraction
    dropped at each end (the band meets the platens and membranes there); returns the
    (points builder, direction along the band, normal, [t0, t1])."""
    c = np.asarray(band.centre, float)
    d = np.asarray(band.direction, float)
    nrm = band.normal
    if nrm[0] < 0:
        nrm = -nrm
    p0, p1 = _segment_in_box(c, d, box)
    t0, t1 = float((p0 - c) @ d), float((p1 - c) @ d)
    t0, t1 = t0 + trim * (t1 - t0), t1 - trim * (t1 - t0)
    ts = np.linspace(t0, t1, n_lines)

    def points(s: np.ndarray) -> np.ndarray:
        return c[None, None, :] + ts[:, None, None] * d + np.asarray(s)[None, :, None] * nrm
    return points, d, nrm, (t0, t1)
