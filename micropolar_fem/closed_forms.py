"""Closed-form micropolar elastic solutions used for verification.

Notation: mu (shear modulus of sym eps), mu_c (Cosserat couple modulus), B = 4 mu l^2,
coupling number N^2 = mu_c / (mu + mu_c), plane-strain Poisson ratio nu = lam / (2 (lam + mu)).
"""

from __future__ import annotations

import numpy as np
from scipy.special import k0e, k1e


def coupling_number(mu: float, mu_c: float) -> float:
    return float(np.sqrt(mu_c / (mu + mu_c)))


def hole_scf(a: float, l: float, N: float, nu: float) -> float:
    """Stress concentration at a circular hole (radius a) under uniaxial tension.

    Mindlin (1963) for couple-stress (N = 1), Kaloni & Ariman (1967) for micropolar:
    SCF = (3 + F) / (1 + F), F = 8 (1 - nu) N^2 / [4 + x^2 + 2 x K0(x) / K1(x)], x = a N / l.
    N = 0 or l -> 0 give the Kirsch value 3.
    """
    if N == 0.0 or l == 0.0:
        return 3.0
    x = a * N / l
    F = 8.0 * (1.0 - nu) * N**2 / (4.0 + x**2 + 2.0 * x * k0e(x) / k1e(x))  # scaled Bessel: no overflow
    return (3.0 + F) / (1.0 + F)


def shear_layer(y, H: float, U: float, mu: float, mu_c: float, l: float):
    """Layer 0 < y < H, u1(0) = 0, u1(H) = U, u2 = 0, phi(0) = phi(H) = 0 (clamped rotation).

    Moment balance B phi'' = 2 mu_c (u1' + 2 phi) with T12 = (mu + mu_c) u1' + 2 mu_c phi = tau
    (force balance T12,2 = 0) gives phi'' - w^2 phi = -w^2 tau / (2 mu), w = N / l:
        phi = -tau / (2 mu) [1 - cosh(w (y - H/2)) / cosh(w H / 2)]
        tau = G_app U / H,  G_app = mu / [1 - N^2 tanh(w H / 2) / (w H / 2)]
    Returns (u1, phi, tau, G_app).
    """
    y = np.asarray(y, dtype=float)
    N2 = mu_c / (mu + mu_c)
    w = np.sqrt(N2) / l
    z = w * H / 2
    G_app = mu / (1.0 - N2 * np.tanh(z) / z)
    tau = G_app * U / H
    # cosh(w (y - H/2)) / cosh(z) etc. in overflow-free form (w H large for l -> 0)
    ratio_c = np.exp(w * np.abs(y - H / 2) - z) * (1 + np.exp(-2 * w * np.abs(y - H / 2))) / (
        1 + np.exp(-2 * z))
    phi = -tau / (2 * mu) * (1.0 - ratio_c)
    # u1' = (tau - 2 mu_c phi) / (mu + mu_c), integrated from 0:
    # int_0^y cosh(w (s - H/2)) ds / cosh(z) = (sinh(w (y - H/2)) + sinh(z)) / (w cosh(z))
    sh = (np.sign(y - H / 2) * np.exp(w * np.abs(y - H / 2) - z)
          * (1 - np.exp(-2 * w * np.abs(y - H / 2))) + (1 - np.exp(-2 * z))) / (
        1 + np.exp(-2 * z))
    int_phi = -tau / (2 * mu) * (y - sh / w)
    u1 = (tau * y - 2 * mu_c * int_phi) / (mu + mu_c)
    return u1, phi, tau, G_app
