"""Regular lattices carrying a prescribed uniform stress sigma: every particle in force and
moment equilibrium and the Love-Weber stress of the lattice exactly sigma. The paper's
polygon volume biases <T>; the contact-associated tessellation volume removes the bias."""

import numpy as np
import pytest
from homog_helpers import (
    contact_points,
    fcc_lattice,
    hex_lattice,
    near_contacts,
    uniform_stress_forces,
)

from homogenisation import homogenise

SIG2 = np.array([[-2.0, 0.4], [0.4, -1.0]])
SIG3 = np.array([[-2.0, 0.5, 0.1], [0.5, -1.0, 0.2], [0.1, 0.2, -1.5]])


def _lattice(dim):
    if dim == 2:
        x, r = hex_lattice(25, 25)
        cell, sig = np.sqrt(3) / 2, SIG2
    else:
        x, r = fcc_lattice(7)
        cell, sig = 1 / np.sqrt(2), SIG3
    pair = near_contacts(x, r, 0.01)
    f, _, _ = uniform_stress_forces(x, pair, sig, cell)
    return x, r, pair, contact_points(x, r, pair), np.zeros(len(pair), np.uint8), f, sig


@pytest.fixture(scope="module", params=[2, 3])
def lattice(request):
    return _lattice(request.param)


def _T(lat, d, volume):
    x, r, pair, point, kind, f, sig = lat
    c = np.argmin(np.linalg.norm(x, axis=1))
    P = 1 if x.shape[1] == 2 else 3
    out = homogenise(x, r, np.zeros((len(x), P)), pair, kind, f, point, u=np.zeros_like(x),
                     d=d, centres=[c], thickness=1.0, volume=volume)
    assert out["valid"][0] and out["residual_force"][0] < 1e-12
    return out["T"][0], out


def test_lattice_forces_are_admissible(lattice):
    x, r, pair, point, kind, f, sig = lattice
    N, D = x.shape
    interior = np.linalg.norm(x, axis=1) < np.abs(x).max() - 2.0
    F = np.zeros((N, D))
    np.add.at(F, pair[:, 0], f)
    np.add.at(F, pair[:, 1], -f)
    assert np.abs(F[interior]).max() < 1e-12


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_hexagonal_polygon_bias_closed_form(k):
    """Hexagonal REV of k rings (d = k D): hull area (3 sqrt3/2) k^2 D^2, contact
    volume that plus a strip of the perimeter 6kD times D/(4 sqrt3), so
    <T>_polygon = (1 + 1/(3k)) sigma exactly; the tessellation volume gives sigma."""
    lat = _lattice(2)
    T, out = _T(lat, float(k), "polygon")
    assert np.allclose(T, (1 + 1 / (3 * k)) * SIG2, rtol=1e-12, atol=0)
    assert out["n_particles"][0] == 1 + 3 * k * (k + 1)
    T, _ = _T(lat, float(k), "tessellation")
    assert np.allclose(T, SIG2, rtol=1e-12, atol=0)


def test_polygon_bias_falls_with_rev_size_and_tessellation_removes_it(lattice):
    """The bias is a shell effect (it even changes sign when a new shell joins the
    boundary), so it is not monotone in d; its envelope falls like the surface-to-volume
    ratio, ~1/d: |bias| <= 0.5/(d/D) in 2-d (1/(3k) at full rings; d = 1.5 D still holds
    one ring), |bias| <= 1.35/(d/D) in 3-d (the envelope of the FCC shells)."""
    sig = lattice[-1]
    dim = sig.shape[0]
    sizes = [1.0, 1.5, 1.8, 2.0, 2.5, 3.0] + ([3.5, 4.0] if dim == 2 else [])
    bias = []
    for d in sizes:
        T, _ = _T(lattice, d, "polygon")
        ratio = T / sig
        assert np.allclose(ratio, ratio[0, 0], rtol=1e-10)   # a pure scalar bias
        bias.append(ratio[0, 0] - 1)
        Tt, _ = _T(lattice, d, "tessellation")
        assert np.allclose(Tt, sig, rtol=1e-11, atol=0)
    bias, sizes = np.abs(bias), np.array(sizes)
    env = (0.5 if dim == 2 else 1.35) / sizes
    assert np.all(bias <= env)
    assert bias[0] > 0.3 and bias[sizes >= 3.0].max() < 0.35 * bias[0]
