"""Elastic shear layer with clamped micro-rotation against its closed form.

phi'' - (N/l)^2 phi = -(N/l)^2 tau/(2 mu) (moment balance with T12 = tau), apparent modulus
G_app = mu / [1 - N^2 tanh(wH/2)/(wH/2)]. P1 rotation: L2 errors of phi and u1 and the error
of G_app (an energy) converge like h^2.
"""

import numpy as np
import pytest

from micropolar_fem.closed_forms import shear_layer
from micropolar_fem.verification import shear_layer_problem


def test_closed_form_is_consistent():
    y = np.linspace(0, 1, 4001)
    mu, mu_c, l, U = 1000.0, 500.0, 0.1, 0.01
    u1, phi, tau, G = shear_layer(y, 1.0, U, mu, mu_c, l)
    assert u1[0] == pytest.approx(0, abs=1e-15) and u1[-1] == pytest.approx(U, rel=1e-12)
    assert abs(phi[0]) < 1e-15 and abs(phi[-1]) < 1e-15
    # T12 = (mu + mu_c) u1' + 2 mu_c phi is constant (force balance)
    du = np.gradient(u1, y, edge_order=2)
    T12 = (mu + mu_c) * du + 2 * mu_c * phi
    assert np.allclose(T12, tau, rtol=1e-6)
    # limits: G -> mu for l -> 0, mu + mu_c for l -> inf
    assert shear_layer(y, 1.0, U, mu, mu_c, 1e-6)[3] == pytest.approx(mu, rel=1e-4)
    assert shear_layer(y, 1.0, U, mu, mu_c, 1e6)[3] == pytest.approx(mu + mu_c, rel=1e-6)


def test_shear_layer_fields_and_modulus_converge_at_second_order():
    res = [shear_layer_problem(n) for n in (4, 8, 16)]
    for key in ("err_u1", "err_phi", "err_G"):
        e = np.abs([r[key] for r in res])
        rates = np.log2(e[:-1] / e[1:])
        assert rates.min() > 1.8, (key, e, rates)
    fine = res[-1]
    assert abs(fine["err_G"]) < 1e-3 and fine["err_phi"] < 6e-3
    assert fine["err_u2"] < 1e-4  # the 1-d solution has u2 = 0
