"""Shear-band detection from a localisation indicator on a regular grid (docs/design.md §7).

Method (one straight band; pairs below):
1. Seed line: a Hough-type search over directions (0.5° steps) for the strip of 2h holding
   the most of the indicator above half of its typical band peak (the median of the row or
   column maxima, capped at the 99th percentile: a hot trigger corner must not leave the
   rest of a band below the level). A band steeper than 45° is scanned along rows (x_c(y)),
   a shallower one along columns (the grid is transposed and the result rotated back).
2. Per scan line: background b = 25th percentile, peak = arg max within ±10 % of the
   specimen width of the seed line, with a three-point parabola for the sub-grid position;
   lines whose peak rises less than `min_prominence` of the reference peak (the median peak
   of the lines the seed line crosses) above b are skipped (no band there).
3. Centre line: least squares x_c = a + s (y − ȳ), refitted after dropping peaks further
   than 3 scaled MADs from the line, then a second pass searching each line only within
   ±2 widths of the fitted centre (so a secondary band elsewhere does not capture it).
4. Width: every grid value near the line is put at its signed normal distance
   d = (x − x_c(y)) sin θ, averaged in bins of h/4 (h grid spacing) into one mean profile
   across the band; the width is that profile's full width at half maximum above the
   background (mean of the far field |d| ≥ 1.5 w, or the outer 20 % of a shorter profile),
   the peak taken from a parabola fit over
   the top (noise-robust), half-level crossings interpolated linearly.
5. Uncertainty: bootstrap over scan lines (`n_boot` resamples with the given seed): the
   standard deviations of the inclination, the centre position and the width.

Conjugate pairs (`detect_bands`, the X of a biaxial specimen): after the first band A, its
strip |d_A| <= FWHM_A is removed from the indicator and the Hough search is repeated over the
conjugate directions only (the other side of the vertical, at least 20° away from A) with the
residual's own half level; the line found seeds band B. Each band is then re-fitted with the
grid points where the other band dominates (the larger of the two Gaussian models A exp(−4 ln2
(d/w)²) of amplitude A, FWHM w, distance d) masked out, and the
scan lines whose band core (±1 horizontal FWHM) touches the mask (the crossing) skipped, so
neither band pulls the other's centre or width. B counts only if its scan-line peaks rise
`min_prominence` of A's amplitude above the background on at least `min_lines_second` of the
scan lines and its amplitude is >= `min_second` of A's; else the pattern is "single". The
dominant band is the one with the larger amplitude x FWHM (the indicator integrated across
the band: e.g. the plastic slip it carries). A "band" narrower than two grid spacings (a
spot), wider than half the specimen's smaller side, or fitted on fewer than a quarter of the
scan lines it crosses (a diffuse zone) is no band: NoBandError.

Angles: `inclination_deg` is the band direction measured counter-clockwise from +x in
[0, 180); `angle_deg` the acute angle to the horizontal (σ3 direction of the biaxial test),
the quantity that the paper gives as 60° (mono) and 45° (poly).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class Band:
    centre: tuple[float, float]       # a point on the centre line (mid of the detected extent)
    direction: tuple[float, float]    # unit vector along the band, y component >= 0
    inclination_deg: float            # from +x, counter-clockwise, [0, 180)
    angle_deg: float                  # acute angle to the horizontal, [0, 90]
    width: float                      # FWHM normal to the band (mm)
    sigma_inclination_deg: float
    sigma_centre: float               # normal to the band (mm)
    sigma_width: float
    extent: tuple[float, float]       # range of the scan coordinate (y for steep bands) used
    n_lines: int
    amplitude: float                  # indicator peak above background
    background: float
    profile_offset: list[float]       # mean profile across the band: normal distance (mm)
    profile_value: list[float]

    @property
    def normal(self) -> np.ndarray:
        d = np.asarray(self.direction)
        return np.array([d[1], -d[0]])

    def x_at(self, y: float) -> float:
        """x of the centre line at height y (steep bands)."""
        c, d = np.asarray(self.centre), np.asarray(self.direction)
        if abs(d[1]) < 1e-12:
            return float("nan")
        return float(c[0] + (y - c[1]) * d[0] / d[1])

    def to_json(self) -> dict:
        out = asdict(self)
        out["normal"] = self.normal.tolist()
        return out








EDGE = 0.5


class NoBandError(RuntimeError):
    pass


@dataclass
class BandPattern:
    """One band ("single") or a conjugate pair ("pair"), the dominant band first."""

    kind: str                               # "single" | "pair"
    bands: list[Band]
    crossing: tuple[float, float] | None    # intersection of the two centre lines (pair)
    strength: list[float]                   # amplitude x FWHM per band
    note: str = ""                          # why a second band was not accepted

    @property
    def dominant(self) -> Band:
        return self.bands[0]

    def to_json(self) -> dict:
        return {"kind": self.kind, "bands": [b.to_json() for b in self.bands],
                "crossing": list(self.crossing) if self.crossing is not None else None,
                "strength": self.strength, "note": self.note}


def detect_band(xs: np.ndarray, ys: np.ndarray, ind: np.ndarray, *, min_prominence=0.3,
                scan_range: tuple[float, float] | None = None, n_boot: int = 200,
                seed: int = 0, pairs: bool = True) -> Band:
    """The dominant band in `ind` (ny, nx) on the grid axes xs (nx), ys (ny); with `pairs`,
    fitted with the conjugate band of an X masked out (see `detect_bands`)."""
    return detect_bands(xs, ys, ind, min_prominence=min_prominence, scan_range=scan_range,
                        n_boot=n_boot, seed=seed, max_bands=2 if pairs else 1).dominant


def detect_bands(xs: np.ndarray, ys: np.ndarray, ind: np.ndarray, *, max_bands: int = 2,
                 min_prominence=0.3, min_second=0.3, min_lines_second=0.15,
                 scan_range: tuple[float, float] | None = None, n_boot: int = 200,
                 seed: int = 0) -> BandPattern:
    """A single band or a conjugate pair in `ind` (module docstring)."""
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    ind = np.asarray(ind, float)
    if ind.shape != (ys.size, xs.size):
        raise ValueError(f"indicator shape {ind.shape}; expected {(ys.size, xs.size)}")
    finite = np.isfinite(ind)
    if finite.sum() < 9:
        raise NoBandError("indicator has fewer than 9 finite values")
    ind = np.where(finite, ind, np.nanmin(ind))
    X, Y = np.meshgrid(xs, ys)
    kw = dict(min_prominence=min_prominence, scan_range=scan_range, seed=seed)
    inc_a, p_a, _ = _hough_line(xs, ys, _hough_weights(ind))
    if max_bands < 2:
        a = _band_like(_detect_one(xs, ys, ind, inc_a, p_a, n_boot=n_boot, **kw), xs, ys)
        return BandPattern("single", [a], None, [_strength(a)])
    a = _band_like(_detect_one(xs, ys, ind, inc_a, p_a, n_boot=0, **kw), xs, ys)
    # the conjugate search: A's strip removed, directions beyond the vertical from A
    resid = np.where(np.abs(_distance(a, X, Y)) <= max(a.width, 2 * _spacing(xs, ys)),
                     np.nan, ind)
    th = np.arange(0.0, 180.0, 0.5)
    dth = ((th - a.inclination_deg + 90.0) % 180.0) - 90.0
    conj = th[((th - 90.0) * (a.inclination_deg - 90.0) <= 0) & (np.abs(dth) >= 20.0)]
    try:
        inc_b, p_b, _ = _hough_line(xs, ys, _hough_weights(resid), conj)
        probe = _line_band(inc_b, p_b, a.width, a.amplitude)
        ref = a.amplitude
        b = _detect_one(xs, ys, ind, inc_b, p_b, n_boot=0, mask=_nearer(a, probe, X, Y),
                        ref_amp=ref, **kw)
        a = _detect_one(xs, ys, ind, a.inclination_deg, a.centre, n_boot=n_boot,
                        mask=_nearer(b, a, X, Y), **kw)
        b = _detect_one(xs, ys, ind, b.inclination_deg, b.centre, n_boot=n_boot,
                        mask=_nearer(a, b, X, Y), ref_amp=ref, **kw)
    except NoBandError as err:
        return _single(xs, ys, ind, inc_a, p_a, n_boot, kw, f"no second band: {err}")
    n_scan = ys.size if _acute(b.inclination_deg) >= 45.0 else xs.size
    dinc = abs(((b.inclination_deg - a.inclination_deg + 90.0) % 180.0) - 90.0)
    why = ("" if b.amplitude >= min_second * a.amplitude else
           f"second band amplitude {b.amplitude:.3g} < {min_second} x {a.amplitude:.3g}")
    if not why and b.n_lines < max(5, min_lines_second * n_scan):
        why = f"second band on {b.n_lines} of {n_scan} scan lines"
    if not why and dinc < 15.0:
        why = f"second band drifted to {dinc:.1f}° from the first"
    if not why:
        try:
            _band_like(b, xs, ys)
        except NoBandError as err:
            why = f"second band: {err}"
    if why:
        return _single(xs, ys, ind, inc_a, p_a, n_boot, kw, why)
    bands = sorted([a, b], key=_strength, reverse=True)
    return BandPattern("pair", bands, _crossing(a, b), [_strength(x) for x in bands])


def mirror_band(b: Band, x_axis: float) -> Band:
    """The band mirrored about the vertical line x = x_axis."""
    inc = (180.0 - b.inclination_deg) % 180.0
    ext = b.extent if b.angle_deg >= 45.0 else (2 * x_axis - b.extent[1], 2 * x_axis - b.extent[0])
    return Band((2.0 * x_axis - b.centre[0], b.centre[1]), (-b.direction[0], b.direction[1]),
                inc, b.angle_deg, b.width, b.sigma_inclination_deg, b.sigma_centre,
                b.sigma_width, ext, b.n_lines, b.amplitude, b.background,
                b.profile_offset, b.profile_value)


def _band_like(b: Band, xs, ys, max_width=0.5, min_lines=0.25) -> Band:
    """A band, not a diffuse zone or a spot: FWHM of at least two grid spacings and at most
    `max_width` of the specimen's smaller side,
    found on at least `min_lines` of the scan lines its centre line crosses inside the
    specimen (rows for a steep band, columns for a shallow one); else NoBandError (e.g. a
    plastic zone spread over the specimen, whose "centre line" would be an artefact)."""
    side = min(np.ptp(xs), np.ptp(ys))
    (cx, cy), (dx, dy) = b.centre, b.direction
    if b.angle_deg >= 45.0:
        at = cx + (ys - cy) * dx / dy
        n_scan = int(((at >= xs[0]) & (at <= xs[-1])).sum())
    else:
        at = cy + (xs - cx) * dy / dx
        n_scan = int(((at >= ys[0]) & (at <= ys[-1])).sum())
    if not b.width >= 2.0 * _spacing(xs, ys):
        raise NoBandError(f"no band: FWHM {b.width:.3g} mm is below two grid spacings "
                          "(a peak, not a band)")
    if not b.width <= max_width * side:
        raise NoBandError(f"diffuse zone, not a band: FWHM {b.width:.3g} mm > {max_width} x "
                          f"the specimen's {side:.3g} mm")
    if b.n_lines < min_lines * n_scan:
        raise NoBandError(f"no straight band: a line fits on {b.n_lines} of the {n_scan} "
                          f"scan lines it crosses (< {min_lines:.0%})")
    return b


def _single(xs, ys, ind, inc, p, n_boot, kw, note) -> BandPattern:
    a = _band_like(_detect_one(xs, ys, ind, inc, p, n_boot=n_boot, **kw), xs, ys)
    return BandPattern("single", [a], None, [_strength(a)], note)


def _strength(b: Band) -> float:
    return float(b.amplitude * b.width) if np.isfinite(b.width) else 0.0


def _spacing(xs, ys) -> float:
    return float(min(np.diff(xs).min(), np.diff(ys).min()))


def _distance(b: Band, X, Y):
    """Signed normal distance of the grid points to the band's centre line."""
    n = b.normal
    return (X - b.centre[0]) * n[0] + (Y - b.centre[1]) * n[1]


def _nearer(other: Band, this: Band, X, Y):
    """Grid points where `other` dominates `this`: its Gaussian model A exp(−4 ln2 (d/w)²)
    (amplitude A, FWHM w, distance d to the centre line) is the larger of the two."""
    def log_model(b):
        return np.log(max(b.amplitude, 1e-300)) - 4 * np.log(2) * (_distance(b, X, Y) / b.width) ** 2
    return log_model(other) > log_model(this)


def _line_band(inc_deg, point, width, amplitude) -> Band:
    """A stand-in Band for a Hough line (for the distance helpers)."""
    t = np.radians(inc_deg)
    return Band(tuple(point), (float(np.cos(t)), float(np.sin(t))), inc_deg, _acute(inc_deg),
                float(width), *([np.nan] * 3), (0.0, 0.0), 0, float(amplitude), 0.0, [], [])


def _crossing(a: Band, b: Band):
    A = np.column_stack([a.direction, -np.asarray(b.direction)])
    if abs(np.linalg.det(A)) < 1e-9:
        return None
    t, _ = np.linalg.solve(A, np.asarray(b.centre) - np.asarray(a.centre))
    c = np.asarray(a.centre) + t * np.asarray(a.direction)
    return float(c[0]), float(c[1])


def _detect_one(xs, ys, ind, inc0, p0, *, min_prominence, scan_range, n_boot, seed,
                mask=None, ref_amp=None) -> Band:
    """Refine one band from a seed line (inclination, point); `mask`: grid points excluded
    (the other band of a pair); `ref_amp`: the amplitude the scan-line peaks are judged
    against (default: this band's own)."""
    if mask is not None:
        ind = np.where(mask, np.nan, ind)
    t0 = np.array([np.cos(np.radians(inc0)), np.sin(np.radians(inc0))])
    args = (min_prominence, scan_range, n_boot, seed)
    if _acute(inc0) >= 45.0:
        seed_line = (p0[0], t0[0] / t0[1], p0[1])           # x = a + s (y - y0)
        return _detect_rows(xs, ys, ind, *args, seed_line, ref_amp)
    # shallow band: swap axes, detect x_c(y) as y_c(x), mirror the geometry back
    seed_line = (p0[1], t0[1] / t0[0], p0[0])
    b = _detect_rows(ys, xs, ind.T, *args, seed_line, ref_amp)
    cx, cy = b.centre[1], b.centre[0]
    dx, dy = b.direction[1], b.direction[0]
    if dy < 0:
        dx, dy = -dx, -dy
    inc = float(np.degrees(np.arctan2(dy, dx)) % 180.0)
    return Band((cx, cy), (dx, dy), inc, _acute(inc), b.width, b.sigma_inclination_deg,
                b.sigma_centre, b.sigma_width, b.extent, b.n_lines, b.amplitude, b.background,
                b.profile_offset, b.profile_value)


def _hough_weights(ind):
    """The indicator above half of its typical band peak (NaN = excluded) as weights: the
    peak level is the median of the row maxima or of the column maxima, whichever is larger
    (every scan line across a band holds its peak), capped at the 99th percentile, so that a
    hot trigger corner, where the plastic strain of a band is several times its value further
    along, does not leave the rest of the band below the level."""
    fin = np.isfinite(ind)
    v = ind[fin]
    if v.size < 9:
        raise NoBandError("fewer than 9 grid points left")
    filled = np.where(fin, ind, -np.inf)
    rows, cols = filled.max(axis=1), filled.max(axis=0)
    typical = max(np.median(rows[np.isfinite(rows)]), np.median(cols[np.isfinite(cols)]))
    b = np.percentile(v, 25)
    top = min(typical, np.percentile(v, 99))
    half = b + 0.5 * (top - b)
    return np.clip(np.nan_to_num(ind, nan=half) - half, 0.0, max(top - half, 0.0))


def _hough_line(xs, ys, weights, thetas=None):
    """Strongest straight ridge of the weights (`_hough_weights`): for each direction θ of
    `thetas` (default 0°, 0.5°, ..., 179.5°) the weights are summed in strips of 2h across it;
    the (θ, strip) with the largest sum wins. Separates crossing (conjugate) bands, where a
    principal-axis estimate would average them.
    Returns (inclination in degrees, a point on the line, the strip sum)."""
    h = _spacing(xs, ys)
    w = weights.ravel()
    X, Y = np.meshgrid(xs, ys)
    sel = w > 0
    if not sel.any():
        raise NoBandError("indicator is flat: no band")
    px, py, w = X.ravel()[sel], Y.ravel()[sel], w[sel]
    cx, cy = 0.5 * (xs[0] + xs[-1]), 0.5 * (ys[0] + ys[-1])
    px, py = px - cx, py - cy
    best = (-1.0, 90.0, 0.0)
    width = 2.0 * h
    for th in (np.arange(0.0, 180.0, 0.5) if thetas is None else thetas):
        t = np.radians(th)
        sn = -px * np.sin(t) + py * np.cos(t)       # distance normal to direction θ
        k = np.floor(sn / width).astype(np.int64)
        k0 = k.min()
        sums = np.bincount(k - k0, weights=w)
        pair = sums[:-1] + sums[1:] if sums.size > 1 else sums
        j = int(np.argmax(pair))
        if pair[j] > best[0]:
            best = (float(pair[j]), float(th), (j + k0 + 1) * width)
    score, th, sn = best
    t = np.radians(th)
    return th, (cx - sn * np.sin(t), cy + sn * np.cos(t)), score


def _acute(inc_deg: float) -> float:
    a = inc_deg % 180.0
    return float(min(a, 180.0 - a))


def _row_peaks(xs, ind, lo_hi=None):
    """Per row: sub-grid peak position, peak value, background (row 25th percentile).
    NaN values are masked grid points (the other band of a pair)."""
    ny, nx = ind.shape
    pos = np.full(ny, np.nan)
    peak = np.full(ny, np.nan)
    bg = np.full(ny, np.nan)
    for j in range(ny):
        row = ind[j]
        fin = np.isfinite(row)
        if fin.sum() < 3:
            continue
        bg[j] = np.percentile(row[fin], 25)
        sel = np.nonzero(fin)[0]
        if lo_hi is not None:
            lo, hi = lo_hi[j]
            sel = sel[(xs[sel] >= lo) & (xs[sel] <= hi)]
            if sel.size < 3:
                continue
        k = int(sel[np.argmax(row[sel])])
        peak[j] = row[k]
        if 0 < k < nx - 1 and fin[k - 1] and fin[k + 1]:
            f0, f1, f2 = row[k - 1], row[k], row[k + 1]
            den = f0 - 2 * f1 + f2
            shift = 0.5 * (f0 - f2) / den if den < 0 else 0.0
            shift = float(np.clip(shift, -0.5, 0.5))
            pos[j] = xs[k] + shift * (xs[k + 1] - xs[k - 1]) / 2
            peak[j] = f1 - 0.25 * (f0 - f2) * shift
        else:
            pos[j] = xs[k]
    return pos, peak, bg


def _robust_line(y, x, floor):
    """x = a + s (y − ȳ): least squares, then again without peaks further than
    max(3 scaled MADs, `floor`) from the line (floor: the peak-position resolution)."""
    keep = np.ones(y.size, bool)
    for _ in range(3):
        ym = y[keep].mean()
        s, a = np.polyfit(y[keep] - ym, x[keep], 1)
        r = x - (a + s * (y - ym))
        mad = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep])))
        new = np.abs(r) <= max(3 * mad, floor)
        if (new == keep).all() or np.unique(y[new]).size < 3:
            break
        keep = new
    ym = y[keep].mean()
    s, a = np.polyfit(y[keep] - ym, x[keep], 1)
    return a, s, ym, keep


def _fwhm(offsets, values, background):
    """FWHM of a single-peaked profile above `background`; (width, amplitude)."""
    k = int(np.nanargmax(values))
    amp = values[k] - background
    if not amp > 0:
        return np.nan, amp
    half = background + 0.5 * amp
    left = right = np.nan
    for i in range(k, 0, -1):
        if values[i - 1] < half <= values[i]:
            t = (values[i] - half) / (values[i] - values[i - 1])
            left = offsets[i] - t * (offsets[i] - offsets[i - 1])
            break
    for i in range(k, len(values) - 1):
        if values[i + 1] < half <= values[i]:
            t = (values[i] - half) / (values[i] - values[i + 1])
            right = offsets[i] + t * (offsets[i + 1] - offsets[i])
            break
    return right - left, amp


def fwhm(offsets: np.ndarray, values: np.ndarray, background: float | None = None) -> float:
    """Full width at half maximum of a sampled single-peaked profile (NaN if not bracketed)."""
    v = np.asarray(values, float)
    b = float(np.nanpercentile(v, 25)) if background is None else background
    return float(_fwhm(np.asarray(offsets, float), v, b)[0])


def _mean_profile(xs, ys, ind, rows, a, s, ym, sin_t, h, half_window):
    """Pool values of `rows` at their normal distance to the line, averaged in h/4 bins."""
    X = xs[None, :] - (a + s * (ys[rows] - ym))[:, None]
    d = (X * sin_t).ravel()
    v = ind[rows].ravel()
    m = (np.abs(d) <= half_window) & np.isfinite(v)
    d, v = d[m], v[m]
    dbin = 0.25 * h * sin_t
    edges = np.arange(-half_window, half_window + dbin, dbin)
    idx = np.digitize(d, edges) - 1
    nb = edges.size - 1
    cnt = np.bincount(idx, minlength=nb)[:nb]
    tot = np.bincount(idx, weights=v, minlength=nb)[:nb]
    ok = cnt > 0
    centres = 0.5 * (edges[:-1] + edges[1:])
    return centres[ok], tot[ok] / cnt[ok]


def _profile_width(off, val, w0):
    """FWHM of the mean profile with noise-robust levels: background = mean of the far field
    (|d| ≥ 1.5 w0, or the outer 20 % of a shorter profile), peak = vertex of a least-squares parabola over the top ±w0/4 (biased by
    < 0.2 % for a Gaussian, where the plain maximum of noisy bins is biased upwards)."""
    # (a profile cut short by the specimen edge or the other band of a pair: its outer 20 %)
    far = np.abs(off) >= min(1.5 * w0, 0.8 * np.abs(off).max())
    bg = float(val[far].mean()) if far.sum() >= 3 else float(np.percentile(val, 25))
    k = int(np.argmax(val))
    top = np.abs(off - off[k]) <= 0.25 * w0
    peak = val[k]
    if top.sum() >= 5:
        c2, c1, c0 = np.polyfit(off[top] - off[k], val[top], 2)
        if c2 < 0:
            peak = c0 - 0.25 * c1**2 / c2
    amp = peak - bg
    if not amp > 0:
        return np.nan, amp, bg
    half = bg + 0.5 * amp
    # crossings outwards from the peak, linear between bins
    left = right = np.nan
    for i in range(k, 0, -1):
        if val[i - 1] < half <= val[i] or (i < k and val[i] < half):
            j = i if val[i - 1] < half <= val[i] else i + 1
            t = (val[j] - half) / (val[j] - val[j - 1])
            left = off[j] - t * (off[j] - off[j - 1])
            break
    for i in range(k, len(val) - 1):
        if val[i + 1] < half <= val[i] or (i > k and val[i] < half):
            j = i if val[i + 1] < half <= val[i] else i - 1
            t = (val[j] - half) / (val[j] - val[j + 1])
            right = off[j] + t * (off[j + 1] - off[j])
            break
    return right - left, amp, bg


def _estimate(xs, ys, ind, rows, pos, h, half_window, w0):
    a, s, ym, keep = _robust_line(ys[rows], pos[rows], 0.25 * h)
    rows_in = rows[keep]
    inc = float(np.degrees(np.arctan2(1.0, s)))        # direction (s, 1)
    sin_t = np.sin(np.radians(_acute(inc))) if _acute(inc) > 1e-9 else 1.0
    off, val = _mean_profile(xs, ys, ind, rows_in, a, s, ym, sin_t, h, half_window)
    width, amp, bg = _profile_width(off, val, w0)
    return a, s, ym, rows_in, inc, width, amp, bg, off, val


def _detect_rows(xs, ys, ind, min_prominence, scan_range, n_boot, seed, seed_line,
                 ref_amp=None) -> Band:
    h = _spacing(xs, ys)
    rows_all = np.arange(ys.size)
    if scan_range is not None:
        rows_all = rows_all[(ys >= scan_range[0]) & (ys <= scan_range[1])]
    # first pass: row maxima within a generous window around the seed line
    a0, s0, y0 = seed_line
    win = max(0.1 * (xs[-1] - xs[0]), 4 * h) * np.hypot(s0, 1.0)
    xc0 = a0 + s0 * (ys - y0)
    pos, peak, bg = _row_peaks(xs, ind, np.column_stack([xc0 - win, xc0 + win]))
    gb = float(np.nanpercentile(ind, 25))
    # reference amplitude: the median peak of the scan lines the seed line crosses inside the
    # grid (neither a few outlying grains nor a hot trigger corner, where a band's plastic
    # strain is several times its value further along, may make the other lines
    # insignificant), or the first band's of a pair
    on = (xc0[rows_all] >= xs[0]) & (xc0[rows_all] <= xs[-1]) & np.isfinite(peak[rows_all])
    pk = peak[rows_all][on] if on.sum() >= 3 else peak[rows_all][np.isfinite(peak[rows_all])]
    gamp = float(np.median(pk) - gb) if pk.size else 0.0
    if ref_amp is not None:
        gamp = float(ref_amp)
    if not gamp > 0:
        raise NoBandError("indicator is flat: no band")

    def significant(pk, b):
        with np.errstate(invalid="ignore"):
            return np.nan_to_num(pk - b, nan=-np.inf) >= min_prominence * gamp

    ok0 = np.isfinite(pos[rows_all])
    rows = rows_all[ok0][significant(peak[rows_all][ok0], bg[rows_all][ok0])]
    if rows.size < 3:
        raise NoBandError(f"only {rows.size} scan lines show a peak above "
                          f"{min_prominence:.2f} of the maximum")
    a, s, ym, keep = _robust_line(ys[rows], pos[rows], 0.25 * h)
    half_window = 0.5 * (xs[-1] - xs[0])
    inc = np.degrees(np.arctan2(1.0, s))
    sin_t = np.sin(np.radians(max(_acute(inc), 1e-6)))
    off, val = _mean_profile(xs, ys, ind, rows[keep], a, s, ym, sin_t, h, half_window)
    w0, _ = _fwhm(off, val, gb)
    if not np.isfinite(w0):
        w0 = 4 * h * sin_t
    # second pass: search near the fitted line only, within ±2 horizontal widths
    wh = max(w0 / sin_t, 2 * h)
    xc = a + s * (ys - ym)
    lo_hi = np.column_stack([xc - 2 * wh, xc + 2 * wh])
    pos, peak, bg = _row_peaks(xs, ind, lo_hi)
    # a line where the band leaves the grid has its peak cut off: keep whole crossings only
    inside = (xc[rows_all] >= xs[0] + EDGE * wh) & (xc[rows_all] <= xs[-1] - EDGE * wh)
    # ... and, in a pair, only lines whose band core (±1 width) is clear of the other band
    core = np.abs(xs[None, :] - xc[rows_all, None]) <= wh
    clear = ~(core & ~np.isfinite(ind[rows_all])).any(axis=1)
    ok = (np.isfinite(pos[rows_all]) & significant(peak[rows_all], bg[rows_all]) & inside
          & clear)
    rows = rows_all[ok]
    if np.unique(ys[rows]).size < 3:
        raise NoBandError("band lost in the second pass (fewer than 3 scan lines)")
    half_window = min(0.5 * (xs[-1] - xs[0]), max(3 * w0, 6 * h))
    a, s, ym, rows_in, inc, width, amp, bgv, off, val = _estimate(
        xs, ys, ind, rows, pos, h, half_window, w0)
    # bootstrap over scan lines
    rng = np.random.default_rng(seed)
    boots = []
    for _ in range(n_boot):
        pick = np.sort(rng.choice(rows_in, size=rows_in.size, replace=True))
        if np.unique(ys[pick]).size < 3:
            continue
        try:
            ab, sb, ymb, _, incb, wb, *_ = _estimate(xs, ys, ind, pick, pos, h, half_window, w0)
        except (np.linalg.LinAlgError, ValueError):
            continue
        xb = ab + sb * (ym - ymb)  # centre x at the main fit's mid-height
        boots.append((incb, xb, wb))
    boots = np.asarray(boots) if boots else np.full((1, 3), np.nan)   # n_boot = 0: no σ
    sin_t = np.sin(np.radians(_acute(inc)))
    sig_inc = float(np.nanstd(boots[:, 0], ddof=1)) if len(boots) > 1 else np.nan
    sig_c = float(np.nanstd(boots[:, 1], ddof=1)) * sin_t if len(boots) > 1 else np.nan
    sig_w = float(np.nanstd(boots[:, 2], ddof=1)) if len(boots) > 1 else np.nan
    d = np.array([s, 1.0]) / np.hypot(s, 1.0)
    y_used = ys[rows_in]
    return Band((float(a), float(ym)), (float(d[0]), float(d[1])), float(inc % 180.0),
                _acute(inc), float(width), sig_inc, sig_c, sig_w,
                (float(y_used.min()), float(y_used.max())), int(rows_in.size), float(amp),
                float(bgv), [float(o) for o in off], [float(v) for v in val])


def particle_band(x: np.ndarray, values: np.ndarray, length: float, *, n_boot: int = 100,
                  seed: int = 0) -> BandPattern | None:
    """The band pattern of a per-particle indicator (e.g. |rotation|): the values minus their
    median, averaged onto a grid of spacing length/2 by a normalised Gaussian of standard
    deviation `length` (cut at 3 length), then `detect_bands`; None without a band."""
    from scipy.spatial import cKDTree

    x = np.asarray(x, float)[:, :2]
    v = np.abs(np.asarray(values, float) - np.median(values))
    lo, hi = x.min(0) + length, x.max(0) - length
    xs = np.arange(lo[0], hi[0] + 1e-9, 0.5 * length)
    ys = np.arange(lo[1], hi[1] + 1e-9, 0.5 * length)
    X, Y = np.meshgrid(xs, ys)
    nodes = np.column_stack([X.ravel(), Y.ravel()])
    tree = cKDTree(x)
    num = np.zeros(len(nodes))
    den = np.zeros(len(nodes))
    for k, near in enumerate(tree.query_ball_point(nodes, 3.0 * length)):
        if near:
            w = np.exp(-0.5 * np.sum((x[near] - nodes[k]) ** 2, axis=1) / length**2)
            num[k], den[k] = w @ v[near], w.sum()
    grid = np.where(den > 1e-3, num / np.where(den > 0, den, 1.0), np.nan).reshape(X.shape)
    try:
        return detect_bands(xs, ys, grid, n_boot=n_boot, seed=seed)
    except (NoBandError, np.linalg.LinAlgError, ValueError):
        return None
