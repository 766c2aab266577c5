"""The internal-length loop on width laws with known solutions (inverse.py)."""

import math

import pytest

from calibration.inverse import solve_internal_length


def law(C=13.8, a=0.4):
    calls = []

    def width(ell):
        calls.append(ell)
        return C * ell**a
    return width, calls


@pytest.mark.parametrize("l_true,l0", [(0.1, 0.5), (0.8, 0.05), (0.3, 0.3)])
def test_loop_finds_the_length_of_a_power_law(l_true, l0):
    width, calls = law()
    res = solve_internal_length(width(l_true), width, l0, tol=0.01, max_iter=6)
    assert res["converged"] and res["stop"] == "converged"
    # |w/w* - 1| <= 1 % with w ~ l^0.4 bounds the length error by ~2.5 %
    assert res["l"] == pytest.approx(l_true, rel=0.026)
    assert [i["l"] for i in res["iterations"]] == calls[1:]
    # the secant step knows the exponent after two runs: at most four runs here
    assert len(res["iterations"]) <= 4


def test_iteration_cap_is_reported_with_every_iteration():
    width, _ = law(a=0.05)                     # nearly flat: hard to reach
    res = solve_internal_length(width(0.01), width, 1.0, tol=1e-4, max_iter=3,
                                bounds=(1e-4, 10))
    assert not res["converged"] and res["stop"] == "iteration cap"
    assert len(res["iterations"]) == 3
    assert all({"l", "width", "width_ratio"} <= set(i) for i in res["iterations"])
    best = min(res["iterations"], key=lambda i: abs(math.log(i["width_ratio"])))
    assert res["l"] == best["l"]


def test_bound_stops_the_loop():
    width, _ = law()
    res = solve_internal_length(width(0.001), width, 0.1, bounds=(0.02, 5.0), max_iter=8)
    assert res["stop"] == "bound" and res["l"] == pytest.approx(0.02)


def test_no_band_stops_the_loop():
    res = solve_internal_length(3.0, lambda ell: float("nan"), 0.2)
    assert res["stop"] == "the FEM formed no band" and not res["converged"]
