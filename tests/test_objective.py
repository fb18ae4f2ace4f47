"""The eq. 10 penalty, bound checks and the summed multi-experiment cost."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pipeline.models import boucwen
from pipeline.objective import PENALTY_WEIGHT, check_bounds, penalty, summed_cost

DT = 0.004


def eq10(p: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Eq. 10 with the upper branch's typo fixed, one parameter at a time, as printed."""
    total = 0.0
    for pi, lo, hi in zip(p, lower, upper, strict=True):
        if pi < lo:
            total += 20.0 * ((lo - pi) / lo) ** 2
        elif pi > hi:
            total += 20.0 * ((hi - pi) / hi) ** 2
    return total


def test_penalty_is_zero_inside_the_box(box):
    lower, upper = box
    rng = np.random.default_rng(0)
    inside = lower + rng.random((50, 5)) * (upper - lower)
    inside = np.vstack([inside, lower, upper])  # the bounds themselves are inside
    assert_array_equal(penalty(inside, lower, upper), 0.0)


def test_penalty_matches_eq10_outside(box):
    lower, upper = box
    rng = np.random.default_rng(1)
    # spread well beyond the box on both sides of every parameter, including beta in [-15, -0.15]
    pts = lower + (rng.random((200, 5)) * 3.0 - 1.0) * (upper - lower)
    got = penalty(pts, lower, upper)
    want = np.array([eq10(p, lower, upper) for p in pts])
    assert np.count_nonzero(want) > 150
    assert_allclose(got, want, rtol=1e-13)


def test_penalty_with_negative_bounds_by_hand(box):
    lower, upper = box
    ok = np.array([1.0, 20.0, 1.5, -1.5, 6680.0])
    below = ok.copy()
    below[3] = -20.0  # below -15: 20 ((-15 - -20) / -15)^2 = 20 / 9
    above = ok.copy()
    above[3] = -0.1  # above -0.15: 20 ((-0.15 - -0.1) / -0.15)^2 = 20 / 9
    both = ok.copy()
    both[0], both[4] = 0.05, 133600.0  # m at half its lower bound, A at twice its upper one
    got = penalty(np.array([below, above, both]), lower, upper)
    assert_allclose(got, [20.0 / 9.0, 20.0 / 9.0, 20.0 * 0.25 + 20.0 * 1.0], rtol=1e-13)
    assert PENALTY_WEIGHT == 20.0


def test_penalty_keeps_leading_shape(box):
    lower, upper = box
    pts = np.broadcast_to(upper * 2.0, (2, 3, 5))
    assert penalty(pts, lower, upper).shape == (2, 3)


def test_penalty_with_a_zero_bound_is_scaled_by_the_width():
    # eq. 10 divides by the bound; at a bound of zero the range width scales instead
    lower, upper = np.array([0.0, -4.0]), np.array([2.0, 0.0])
    got = penalty(np.array([[-1.0, -2.0], [1.0, 2.0]]), lower, upper)
    assert_allclose(got, [20.0 * (1.0 / 2.0) ** 2, 20.0 * (2.0 / 4.0) ** 2], rtol=1e-13)
    assert np.all(np.isfinite(got))


def test_check_bounds_names_the_parameter():
    with pytest.raises(ValueError, match=r"'beta'.*lower=-0\.15, upper=-15\.0"):
        check_bounds(np.array([1.0, -0.15]), np.array([2.0, -15.0]), names=["m", "beta"])
    lower, upper = check_bounds([0, 1], [1, 2])
    assert lower.dtype == float and upper.dtype == float


def test_summed_cost_adds_experiments_and_fixes_parameters():
    rng = np.random.default_rng(4)
    inputs = [rng.standard_normal(200) * 9.92, rng.standard_normal(150) * 5.0]
    refs = [boucwen.simulate(boucwen.REFERENCE, u, DT) for u in inputs]
    pop = boucwen.REFERENCE * (1.0 + 0.1 * rng.standard_normal((6, 5)))
    total = summed_cost(boucwen.MODEL, inputs, refs, DT)(pop)
    want = sum(boucwen.cost(pop, u, r, DT) for u, r in zip(inputs, refs, strict=True))
    assert_allclose(total, want, rtol=1e-14)
    # fix alpha and beta at the reference: DE then searches [m, c, A] only
    free = np.array([True, True, False, False, True])
    fixed = summed_cost(boucwen.MODEL, inputs, refs, DT, full_params=boucwen.REFERENCE, free=free)
    sub = pop[:, free]
    full = np.tile(boucwen.REFERENCE, (6, 1))
    full[:, free] = sub
    assert_allclose(fixed(sub), summed_cost(boucwen.MODEL, inputs, refs, DT)(full), rtol=1e-14)
    assert fixed(boucwen.REFERENCE[free][None])[0] == 0.0
    with pytest.raises(ValueError, match="2 inputs, 1 refs"):
        summed_cost(boucwen.MODEL, inputs, refs[:1], DT)
