"""Stress concentration at a circular hole: Mindlin (1963) / Kaloni & Ariman (1967).

P2/P1 on a graded quarter mesh; the measured error falls like h^2 or faster (hole edge size
h = 0.2, 0.1, 0.05 a: Cauchy -1.7 %, -0.41 %, -0.045 %; a/l = 1, N = 0.9: -0.55 %, -0.10 %,
+0.010 %), so the coarse default case at h = 0.1 a is held to 0.5 % and the slow fine
cases (h = 0.05 a) to 0.15 %.
"""

import numpy as np
import pytest

from micropolar_fem.closed_forms import hole_scf
from micropolar_fem.verification import hole_problem

CASES = [  # (a/l, N): Cauchy limit (N = 0), a/l = 1 with strong coupling, a/l = 3 weak
    (1.0, 0.0), (1.0, 0.9), (3.0, 0.5),
]


def test_closed_form_limits():
    # the Kirsch value for l -> 0, and 3 + 2(1-nu)N^2 over 1 + 2(1-nu)N^2 for l -> inf
    assert hole_scf(1.0, 1e-9, 0.9, 0.3) == pytest.approx(3.0, rel=1e-6)
    F = 2 * (1 - 0.3) * 0.81
    assert hole_scf(1.0, 1e9, 0.9, 0.3) == pytest.approx((3 + F) / (1 + F), rel=1e-6)


@pytest.mark.parametrize("a_over_l,N", [CASES[0], CASES[1]])
def test_hole_scf_coarse(a_over_l, N):
    r = hole_problem(a=1.0, l=1.0 / a_over_l, N=N, h_hole=0.1)
    assert r["converged"] and r["iterations"] == 1  # linear problem: one Newton step
    assert abs(r["rel_error"]) < 5e-3, r


@pytest.mark.slow
@pytest.mark.parametrize("a_over_l,N", CASES)
def test_hole_scf_fine(a_over_l, N):
    r = hole_problem(a=1.0, l=1.0 / a_over_l, N=N, h_hole=0.05)
    assert abs(r["rel_error"]) < 1.5e-3, r


@pytest.mark.slow
def test_hole_scf_converges_at_second_order():
    errs = [abs(hole_problem(l=1.0 / 3.0, N=0.5, h_hole=h)["rel_error"]) for h in (0.2, 0.1, 0.05)]
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert rates.min() > 1.8, (errs, rates)
