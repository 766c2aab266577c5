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


def test_a_band_that_does_not_widen_keeps_the_prior_slope():
    """A mesh-limited band (its width set by the elements below l ~ 0.1 mm) with a
    detector's scatter that makes it narrower at the second run: the secant's slope is
    negative there and must not throw l to a bound; the prior exponent walks l up until the
    band widens, and the loop converges on the physical branch w = 9 l^0.46."""
    target = 4.229
    calls = []

    def width(ell):
        calls.append(ell)
        floor = 3.0 if len(calls) != 2 else 2.4        # the scatter of the second run
        return max(floor, 9.0 * ell**0.46)

    res = solve_internal_length(target, width, 0.02, tol=0.05, max_iter=6,
                                bounds=(0.02, 5.0))
    assert res["converged"], res["iterations"]
    assert max(calls) < 0.5                            # never far past the solution
    l_true = (target / 9.0) ** (1 / 0.46)
    assert res["l"] == pytest.approx(l_true, rel=0.15)  # 5 % in w is ~11 % in l


def test_one_step_changes_l_by_at_most_max_step():
    from calibration.inverse import MAX_STEP

    width, calls = law(a=0.1)                     # a target 1e4 times away in l at a = 0.46
    solve_internal_length(width(1.0), width, 1e-4, max_iter=3, bounds=(1e-6, 1e3))
    steps = [b / a for a, b in zip(calls[1:], calls[2:])]
    assert steps and max(steps) <= MAX_STEP * (1 + 1e-12)
