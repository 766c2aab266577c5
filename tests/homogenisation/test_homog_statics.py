"""Eq. (9)-(11), (17) statics on random polydisperse packings with statically admissible
contact forces (every particle in force and moment equilibrium), 2-d and 3-d, with walls,
membrane links and pressure loads."""

import numpy as np
import pytest
from homog_helpers import equilibrated_frame

from homogenisation import homogenise
from homogenisation.rev import D_TOL

EQ_TOL = 1e-10  # the equilibrium projection is solved to ~1e-13 relative


def _run(x, r, pair, point, kind, f, d=1.0, **kw):
    dim = x.shape[1]
    return homogenise(x, r, np.zeros((len(x), 1 if dim == 2 else 3)), pair, kind, f, point,
                      u=np.zeros_like(x), d=d, **kw)


def _love_weber_internal(x, r, pair, kind, f, c, d):
    """Reference, written independently of the module: members = within d of x_c or in
    particle contact with c; sum over the member-member particle contacts of
    f_c (x) (x_b - x_a)."""
    pp = (kind == 0) & (pair[:, 1] >= 0)
    mem = set(np.nonzero(np.linalg.norm(x - x[c], axis=1) <= d * (1 + D_TOL))[0])
    mem |= set(pair[pp & (pair[:, 0] == c), 1]) | set(pair[pp & (pair[:, 1] == c), 0])
    S = np.zeros((x.shape[1], x.shape[1]))
    for k in np.nonzero(pp)[0]:
        a, b = pair[k]
        if a in mem and b in mem:
            S += np.outer(f[k], x[b] - x[a])
    return S, len(mem)


@pytest.fixture(scope="module", params=[(2, False), (3, False), (2, True)],
                ids=["2d", "3d", "2d-membrane"])
def frame(request):
    dim, membrane = request.param
    return equilibrated_frame(220 if dim == 2 else 160, dim, seed=2, membrane=membrane)


def test_residuals_vanish_in_equilibrium_and_detect_imbalance(frame):
    x, r, pair, point, kind, f = frame
    out = _run(x, r, pair, point, kind, f)
    ok = out["valid"]
    assert ok.mean() > 0.85
    assert np.nanmax(out["residual_force"][ok]) < EQ_TOL
    assert np.nanmax(out["residual_moment"][ok]) < EQ_TOL
    # the same geometry with forces perturbed by 10 %: residuals of that order
    rng = np.random.default_rng(0)
    bad = f * (1 + 0.1 * rng.normal(size=f.shape))
    out2 = _run(x, r, pair, point, kind, bad)
    assert np.median(out2["residual_force"][ok]) > 1e-3
    assert np.median(out2["residual_moment"][ok]) > 1e-3


def test_boundary_formula_equals_love_weber_contact_sum(frame):
    x, r, pair, point, kind, f = frame
    rng = np.random.default_rng(1)
    centres = rng.choice(len(x), 25, replace=False)
    out = _run(x, r, pair, point, kind, f, d=1.5, centres=centres)
    checked = 0
    for k, c in enumerate(centres):
        if not out["valid"][k]:
            continue
        S, n = _love_weber_internal(x, r, pair, kind, f, c, 1.5)
        assert n == out["n_particles"][k]
        TV = out["T"][k] * out["volume"][k]
        assert np.abs(TV - S).max() < 1e-10 * np.abs(S).max()
        checked += 1
    assert checked >= 20


def test_membrane_links_and_pressure_rows_count_as_outside():
    x, r, pair, point, kind, f = equilibrated_frame(220, 2, seed=4, membrane=True)
    chain = np.unique(pair[kind == 3, 0])
    out = _run(x, r, pair, point, kind, f, centres=chain)
    m = out["_members"]
    # every chain particle in a REV is a boundary particle (its pressure row is outside)
    for k in range(len(chain)):
        s, n = m["start"][k], m["count"][k]
        ids, bnd = m["idx"][s:s + n], m["bnd"][s:s + n]
        assert np.all(bnd[np.isin(ids, chain)])
    assert out["valid"].mean() > 0.8
    assert np.nanmax(out["residual_force"][out["valid"]]) < EQ_TOL


@pytest.mark.parametrize("dim", [2, 3])
def test_frictionless_central_contacts_no_couple_stress_symmetric_T(dim):
    x, r, pair, point, kind, f = equilibrated_frame(200 if dim == 2 else 150, dim, seed=6,
                                                    central=True)
    out = _run(x, r, pair, point, kind, f)
    ok = out["valid"]
    scale = np.abs(out["T"][ok]).max()
    assert np.abs(out["Mbar"][ok]).max() < 1e-12 * scale * 2 * r.mean()
    skew = np.abs(out["T"][ok] - np.swapaxes(out["T"][ok], 1, 2)).max()
    # skw<T> is the REV's moment imbalance / V: bounded by the moment residual
    bound = (out["residual_moment"][ok].max() + 1e-13) * scale * 10
    assert skew < bound
    # control: with friction (tangential components) both are clearly non-zero
    x, r, pair, point, kind, f = equilibrated_frame(200 if dim == 2 else 150, dim, seed=6)
    out = _run(x, r, pair, point, kind, f)
    ok = out["valid"]
    assert np.median(np.abs(out["couple_stress"][ok] if "couple_stress" in out else
                            np.linalg.norm(out["Mbar"][ok].reshape(ok.sum(), -1), axis=1))) > 1e-3
    assert np.median(np.abs(out["T"][ok] - np.swapaxes(out["T"][ok], 1, 2)).max((1, 2))) > 1e-3
