"""Samplers reproduce analytic fields: linear fields exactly, smooth fields at their order."""

import numpy as np
import pytest
from cmp_helpers import band_fields, fem_points, rev_centres, write_fem_h5, write_homog_h5

from comparison.fields import read_fem, read_homog
from comparison.sampling import GridSampler, KernelSampler, regular_grid_axes

RNG = np.random.default_rng(7)


def linear(p):
    return 1.5 - 0.3 * p[:, 0] + 0.7 * p[:, 1]


def test_regular_grid_detected_in_any_point_order():
    pts = fem_points(10.0, 20.0, 0.5, shuffle_seed=3)
    xs, ys, order = regular_grid_axes(pts)
    assert xs.size == 21 and ys.size == 41
    assert np.allclose(pts[order][:, :, 0], xs[None, :])
    assert regular_grid_axes(pts[:-1]) is None


@pytest.mark.parametrize("order", [1, 3])
def test_grid_sampler_exact_for_linear_fields(order):
    xs, ys = np.linspace(0, 10, 21), np.linspace(0, 20, 41)
    X, Y = np.meshgrid(xs, ys)
    vals = linear(np.column_stack([X.ravel(), Y.ravel()])).reshape(X.shape)
    tgt = RNG.uniform([0, 0], [10, 20], (500, 2))
    assert np.allclose(GridSampler(xs, ys, order)(vals, tgt), linear(tgt), atol=1e-11)
    assert np.isnan(GridSampler(xs, ys, order)(vals, np.array([[11.0, 1.0]]))).all()


@pytest.mark.parametrize("order,rate", [(1, 2.0), (3, 4.0)])
def test_grid_sampler_convergence_order_on_smooth_field(order, rate):
    def f(p):
        return np.sin(0.7 * p[:, 0]) * np.cos(0.4 * p[:, 1])

    tgt = RNG.uniform([1, 1], [9, 9], (400, 2))
    errs = []
    for h in (0.4, 0.2, 0.1):
        xs = ys = np.arange(0, 10 + 1e-9, h)
        X, Y = np.meshgrid(xs, ys)
        v = f(np.column_stack([X.ravel(), Y.ravel()])).reshape(X.shape)
        errs.append(np.abs(GridSampler(xs, ys, order)(v, tgt) - f(tgt)).max())
    observed = np.log2(errs[1] / errs[2])
    assert observed == pytest.approx(rate, abs=0.5), errs


def test_kernel_sampler_exact_for_linear_fields_on_jittered_packing():
    c = rev_centres(20.0, 20.0, d=1.0, jitter=0.15, seed=2)
    ks = KernelSampler(c, length=0.5)
    lo, hi = c.min(axis=0), c.max(axis=0)   # inside the hull of the centres, up to its edge
    tgt = RNG.uniform(lo + 0.1, hi - 0.1, (300, 2))
    tgt = np.vstack([tgt, [lo + 0.1, [hi[0] - 0.1, 10.0]]])  # corner/edge: one-sided fits
    assert np.allclose(ks(linear(c), tgt), linear(tgt), atol=1e-9)
    # tensor-valued fields sample component-wise
    vals = np.stack([linear(c), 2 * linear(c)], axis=1)
    assert np.allclose(ks(vals, tgt)[:, 1], 2 * linear(tgt), atol=2e-9)


def test_kernel_sampler_smoothing_of_a_quadratic_is_ell_squared():
    # dense uniform centres: MLS (linear basis, Gaussian weight ℓ cut off at r = cℓ) of
    # f = x² gives x² + <x²>_w, the weight's second moment: ℓ² (2 − (c²+2)e^{−c²/2}) /
    # (2 (1 − e^{−c²/2})) = 0.9494 ℓ² for c = 3, the closed form of its O(ℓ²) smoothing error
    g = np.arange(0.0, 20.0 + 1e-9, 0.05)
    X, Y = np.meshgrid(g, g)
    c = np.column_stack([X.ravel(), Y.ravel()])
    ell = 0.4
    ks = KernelSampler(c, length=ell)
    tgt = RNG.uniform(5, 15, (50, 2))
    err = ks(c[:, 0] ** 2, tgt) - tgt[:, 0] ** 2
    c2 = ks.cutoff**2
    moment = ell**2 * (2 - (c2 + 2) * np.exp(-c2 / 2)) / (2 * (1 - np.exp(-c2 / 2)))
    assert np.allclose(err, moment, rtol=2e-3)


def test_kernel_sampler_far_from_data_is_nan_and_ignores_nan_samples():
    c = rev_centres(10.0, 10.0)
    v = linear(c)
    v[::5] = np.nan
    ks = KernelSampler(c, 0.5)
    out = ks(v, np.array([[5.0, 5.0], [50.0, 50.0]]))
    assert np.isfinite(out[0]) and np.isnan(out[1])
    assert out[0] == pytest.approx(linear(np.array([[5.0, 5.0]]))[0], rel=0.05)


def test_fem_and_homog_files_sample_same_analytic_field(tmp_path):
    """Both readers give the analytic value at the same points, same signs and units."""
    kw = dict(angle_deg=60.0, centre=(20.0, 40.0), width=6.0)
    fem = read_fem(write_fem_h5(tmp_path / "fem.h5", spacing=0.25, shuffle_seed=1, **kw))
    homog = read_homog(write_homog_h5(tmp_path / "homog.h5", invalid_every=13, **kw))
    tgt = np.column_stack([np.linspace(5, 35, 61), np.full(61, 40.0)])
    exact = band_fields(tgt, **kw)
    sig = 6.0 / 2.3548
    # FEM, bilinear with h = 0.25: |err| <= h²/4 max|f''| ~ h²/4 · Φ/σ²
    assert np.allclose(fem.sample("phi", tgt), exact["phi"], atol=0.25**2 / 4 * 0.02 / sig**2 * 2)
    # DEM, MLS ℓ = rev_size/2 = 0.5: smoothing error ≤ ℓ² max|f''| / 2 ... (ℓ²/σ²)·Φ
    ell = homog.meta["kernel_length"]
    assert ell == pytest.approx(0.5)
    assert np.allclose(homog.sample("phi", tgt), exact["phi"], atol=ell**2 / sig**2 * 0.02)
    # the couple stress is ⟨M̄⟩ (= B κ here), not the stress moment M
    assert np.allclose(homog.sample("m1", tgt), exact["M"][:, 0], atol=0.05 * np.abs(exact["M"]).max())
    skew = 0.5 * (exact["T"][:, 0, 1] - exact["T"][:, 1, 0])
    assert np.allclose(fem.sample("skew_stress", tgt), skew, atol=0.01 * np.abs(skew).max())


def test_homog_grid_sampling_with_empty_nodes(tmp_path):
    """The optional homog.h5 grid (nodes (G, 2)): bilinear between nodes, exact at the nodes
    and for linear fields; a NaN node spoils only the cells around it."""
    kw = dict(angle_deg=60.0, centre=(20.0, 40.0), width=6.0)
    path = write_homog_h5(tmp_path / "h.h5", with_grid_spacing=0.5, **kw)
    st = read_homog(path, use_grid=True)
    assert st.meta["sampling"] == "homog.h5 grid"
    tgt = np.column_stack([np.linspace(5, 35, 61), np.full(61, 40.0)])  # on grid nodes in y
    exact = band_fields(tgt, **kw)
    sig = 6.0 / 2.3548
    assert np.allclose(st.sample("phi", tgt), exact["phi"], atol=0.5**2 / 8 * 0.02 / sig**2 * 2)
    near_nan = st.sample("phi", np.array([[0.6, 0.6], [1.2, 1.2]]))
    assert np.isnan(near_nan[0]) and np.isfinite(near_nan[1])


def test_default_kernel_is_half_the_rev_radius_in_mm_not_in_diameters(tmp_path):
    """rev_size is in mean diameters, rev_radius in mm: with d̄ = 2 mm and rev_size = 1 the
    REV radius is 2 mm and the default MLS width 1 mm (not 0.5, the rev_size read as mm)."""
    c = rev_centres(40.0, 80.0, d=2.0)
    homog = read_homog(write_homog_h5(tmp_path / "homog.h5", centres=c, rev_size=1.0,
                                      mean_diameter=2.0, angle_deg=60.0, centre=(20.0, 40.0),
                                      width=12.0))
    assert homog.meta["rev_radius"] == pytest.approx(2.0)
    assert homog.meta["kernel_length"] == pytest.approx(1.0)
    # the smoothing error of a band of σ = 12/2.355 mm stays O(ℓ² Φ/σ²) with that ℓ
    tgt = np.column_stack([np.linspace(8, 32, 25), np.full(25, 40.0)])
    exact = band_fields(tgt, angle_deg=60.0, centre=(20.0, 40.0), width=12.0)
    sig = 12.0 / 2.3548
    assert np.allclose(homog.sample("phi", tgt), exact["phi"], atol=1.0**2 / sig**2 * 0.02)


def test_deformed_grid_sampler_inverts_the_displacement():
    """Fields and displacement linear in X (a homogeneous deformation with shear): the
    fixed-point inverse map finds the material point of each current point, so the sampled
    field is exact (the bilinear interpolant of linear data is the data)."""
    from comparison.sampling import DeformedGridSampler, GridSampler

    xs, ys = np.linspace(0.0, 20.0, 41), np.linspace(0.0, 40.0, 81)
    X, Y = np.meshgrid(xs, ys)
    A = np.array([[0.08, 0.05], [0.02, -0.12]])
    u = np.stack([A[0, 0] * X + A[0, 1] * Y + 0.3, A[1, 0] * X + A[1, 1] * Y - 0.2], axis=-1)
    f = 2.0 * X - 0.5 * Y + 1.0
    Xt = np.random.default_rng(0).uniform([1.0, 1.0], [19.0, 39.0], (200, 2))
    xt = Xt + Xt @ A.T + np.array([0.3, -0.2])
    s = DeformedGridSampler(GridSampler(xs, ys, 1), u)
    assert np.allclose(s.material_points(xt), Xt, atol=1e-8)
    assert np.allclose(s(f, xt), 2.0 * Xt[:, 0] - 0.5 * Xt[:, 1] + 1.0, atol=1e-8)
    # a current point outside the deformed specimen has no material point in the grid
    assert np.isnan(s(f, np.array([[-5.0, 20.0]]))).all()
