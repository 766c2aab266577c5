"""Eq. (19) kinematics: exact for affine fields on random polydisperse packings (2-d, 3-d),
zero strain under a rigid rotation, exact curvature for a linear rotation field."""

import numpy as np
import pytest
from homog_helpers import frame_dict, packing_with_walls, write_dem_h5

from homogenisation import homogenise, homogenise_frame

TOL = 1e-12  # round-off: sums of O(10) terms of O(1) in double precision


def _E(phi):
    """(E.phi)_ij = e_ijk phi_k (2-d: phi about e3)."""
    if np.ndim(phi) == 0:
        return np.array([[0.0, phi], [-phi, 0.0]])
    p = phi
    return np.array([[0, p[2], -p[1]], [-p[2], 0, p[0]], [p[1], -p[0], 0]])


@pytest.fixture(scope="module", params=[2, 3])
def packing(request):
    dim = request.param
    return (dim,) + packing_with_walls(300 if dim == 2 else 250, dim, seed=3, ratio=3.0)


def test_affine_displacement_and_uniform_rotation_exact(packing):
    dim, x, r, pair, point, kind = packing
    rng = np.random.default_rng(7)
    H = rng.normal(scale=1e-2, size=(dim, dim))          # non-symmetric
    phi = rng.normal(scale=1e-2, size=() if dim == 2 else 3)
    u = x @ H.T + rng.normal(size=dim)                    # + a translation
    ph = np.tile(phi, (len(x), 1))
    out = homogenise(x, r, ph, pair, kind, np.zeros((len(pair), dim)), point, u=u, d=1.0)
    ok = out["valid"]
    assert ok.mean() > 0.9
    # REVs cut by a wall (a member with a wall row) are among those checked
    wall_touch = set(pair[kind == 1, 0])
    m = out["_members"]
    at_wall = [any(i in wall_touch for i in m["idx"][s:s + c])
               for s, c in zip(m["start"][:-1], m["count"], strict=True)]
    assert np.sum(np.asarray(at_wall) & ok) > 10
    err = np.abs(out["eps"][ok] - (H + _E(phi))).max()
    assert err < TOL, err
    assert np.abs(out["kappa"][ok]).max() < TOL
    assert np.abs(out["phi"][ok] - phi).max() < TOL
    # the clipped Laguerre weights partition the polygon
    vsum = np.add.reduceat(m["weight"], m["start"][:-1])
    assert np.allclose(vsum[ok], out["volume_polygon"][ok], rtol=1e-12)  # thickness 1
    assert np.all(m["weight"] >= -1e-14)


def test_rigid_rotation_gives_zero_strain(packing):
    dim, x, r, pair, point, kind = packing
    th = 3e-3 if dim == 2 else np.array([1e-3, -2e-3, 2.5e-3])
    W = -_E(th)                                            # u = theta x x
    ph = np.tile(th, (len(x), 1))
    out = homogenise(x, r, ph, pair, kind, np.zeros((len(pair), dim)), point, u=x @ W.T,
                     d=1.5)
    ok = out["valid"]
    assert np.abs(out["eps"][ok]).max() < TOL
    # and a mismatched particle rotation is seen as a skew strain of exactly that size
    out2 = homogenise(x, r, 0 * ph, pair, kind, np.zeros((len(pair), dim)), point,
                      u=x @ W.T, d=1.5)
    assert np.abs(out2["eps"][ok] - W).max() < TOL


def test_linear_rotation_field_gives_exact_curvature(packing):
    dim, x, r, pair, point, kind = packing
    rng = np.random.default_rng(11)
    if dim == 2:
        g = rng.normal(size=2)
        ph = 0.01 + x @ g
    else:
        G = rng.normal(size=(3, 3))
        ph = 0.01 + x @ G.T
    out = homogenise(x, r, ph, pair, kind, np.zeros((len(pair), dim)), point,
                     u=np.zeros_like(x), d=1.0)
    ok = out["valid"]
    exp = g if dim == 2 else G
    assert np.abs(out["kappa"][ok] - exp).max() < 1e-11


def test_file_level_total_and_incremental_kinematics(tmp_path):
    """Positions move: x_k = (I + k H) x_0; eq. (19) is evaluated on the current boundary,
    so the total displacement gradient is k H (I + k H)^-1 and the increment from frame 1
    to 2 is H (I + 2H)^-1 (closed forms); a finite rigid rotation R(th) with phi = th gives
    eps = I - R^T + E th (geometric nonlinearity, O(th^2))."""
    x, r, pair, point, kind = packing_with_walls(250, 2, seed=5, ratio=2.5)
    H = np.array([[0.02, 0.013], [-0.004, -0.01]])
    frames = []
    for k in range(3):
        F = np.eye(2) + k * H
        frames.append(frame_dict(x @ F.T, np.full(len(x), 0.002 * k), pair,
                                 np.zeros((len(pair), 2)), point @ F.T, kind, t=k))
    th = 0.05
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    frames.append(frame_dict(x @ R.T, np.full(len(x), th), pair, np.zeros((len(pair), 2)),
                             point @ R.T, kind, t=3))
    path = write_dem_h5(tmp_path / "dem.h5", r, frames, 2)
    I = np.eye(2)
    tot = homogenise_frame(path, 2, reference="first")
    ok = tot["valid"]
    exp = 2 * H @ np.linalg.inv(I + 2 * H) + _E(0.004)
    assert np.abs(tot["eps"][ok] - exp).max() < TOL
    inc = homogenise_frame(path, 2, reference="previous")
    exp = H @ np.linalg.inv(I + 2 * H) + _E(0.002)
    assert np.abs(inc["eps"][inc["valid"]] - exp).max() < TOL
    rot = homogenise_frame(path, 3, reference=0)
    exp = I - R.T + _E(th)
    assert np.abs(rot["eps"][rot["valid"]] - exp).max() < TOL
    assert np.abs(exp).max() > 1e-3   # the closed form is not trivially zero
