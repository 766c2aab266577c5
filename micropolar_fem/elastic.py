"""Linear micropolar elasticity as a constitutive kernel of the constitutive-kernel contract
(docs/file-formats.md 'Constitutive kernel').

Same signature as `return_map.constitutive_update` (team contract
fem_material_api.md), so the solver, the hole and shear-layer verifications and the
elastic parts of the biaxial set-up run through exactly the code path of the plastic law.

    T = lam tr(eps) I + 2 mu sym(eps) + 2 mu_c skw(eps),   m = B kappa,  B = 4 mu l^2
    s = s0 + C_e e,   s0 = -p0 (T11, T22; sigma33 in the history)

Packed parameters: [lam, mu, mu_c, l, p0] (the first five entries of the Ehlers pack).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# the layout [lam, mu, mu_c, l, p0] is the head of the Ehlers pack, so the plastic law's
# elastic tangent serves both
from .return_map import _fill_elastic_tangent

HISTORY_SIZE = 10  # same fixed slots as the plastic law: [9] = sigma33
N_PARAMS = 5


def pack_params(lam: float, mu: float, mu_c: float, l: float, p0: float = 0.0) -> np.ndarray:
    return np.array([lam, mu, mu_c, l, p0], dtype=np.float64)


def elastic_tangent(params: np.ndarray) -> np.ndarray:
    C = np.zeros((6, 6))
    _fill_elastic_tangent(np.asarray(params, dtype=np.float64), C)
    return C


@njit(cache=True)
def constitutive_update(e, hist_old, params, s_out, C_out, hist_new, status_out):
    lam, p0 = params[0], params[4]
    for q in range(e.shape[0]):
        _fill_elastic_tangent(params, C_out[q])
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += C_out[q, i, j] * e[q, j]
            s_out[q, i] = acc
        s_out[q, 0] -= p0
        s_out[q, 1] -= p0
        for k in range(hist_old.shape[1]):
            hist_new[q, k] = hist_old[q, k]
        hist_new[q, 9] = -p0 + lam * (e[q, 0] + e[q, 1])  # sigma33 under eps33 = 0
        status_out[q] = 0
