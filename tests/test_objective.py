"""The eq. 10 penalty, bound checks and the summed multi-experiment cost."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pipeline.models import boucwen, get_model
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


# ------------------------------------------------------------------------------------------- prepared records


def nmse_by_hand(ref, pred, w):
    """Eq. 8 with weights, written out: 100 sum w e^2 / sum w (ref - mean_w)^2."""
    mean = np.sum(w * ref) / np.sum(w)
    return 100.0 * np.sum(w * (ref - pred) ** 2) / np.sum(w * (ref - mean) ** 2)


@pytest.fixture
def record():
    rng = np.random.default_rng(8)
    u = rng.standard_normal(300) * 9.92
    ref = boucwen.simulate(boucwen.REFERENCE, u, DT) * (1 + 0.02 * rng.standard_normal(300))
    pop = boucwen.REFERENCE * (1.0 + 0.05 * rng.standard_normal((9, 5)))
    return u, ref, pop


def test_prepared_cost_is_the_model_cost_bit_for_bit(record):
    u, ref, pop = record
    prep = boucwen.MODEL.prepare(u, DT, ref=ref)
    assert_array_equal(prep.cost(pop), boucwen.cost(pop, u, ref, DT))
    assert_array_equal(prep.simulate(pop), boucwen.simulate(pop, u, DT))
    # unit weights are the unweighted sum exactly
    assert_array_equal(
        boucwen.MODEL.prepare(u, DT, ref=ref, weight=np.ones(u.size)).cost(pop), prep.cost(pop)
    )


def test_weights_mask_samples_and_windows(record):
    u, ref, pop = record
    w = np.ones(u.size)
    w[100:130] = 0.0  # a clipped stretch
    w[200:] = 0.5
    pred = boucwen.simulate(pop, u, DT)
    got = boucwen.cost(pop, u, ref, DT, weight=w)
    assert_allclose(got, [nmse_by_hand(ref, p, w) for p in pred], rtol=1e-12)
    # a masked sample may hold anything: the cost does not look at it
    spoiled = ref.copy()
    spoiled[110] = 1e30
    assert_allclose(boucwen.cost(pop, u, spoiled, DT, weight=w), got, rtol=1e-12)
    with pytest.raises(ValueError, match="weight must be"):
        boucwen.cost(pop, u, ref, DT, weight=-w)


def test_warmup_leaves_the_first_samples_out(record):
    u, ref, pop = record
    w = np.ones(u.size)
    w[:50] = 0.0
    assert_allclose(
        boucwen.cost(pop, u, ref, DT, warmup=50), boucwen.cost(pop, u, ref, DT, weight=w), rtol=1e-15
    )


def test_periodic_record_is_scored_on_the_last_of_several_periods(record):
    u, ref, pop = record
    for periods in (1, 3):
        tiled = boucwen.simulate(pop, np.tile(u, periods), DT)[:, -u.size :]
        sim = boucwen.simulate(pop, u, DT, periodic=True, periods=periods)
        assert_array_equal(sim, tiled)
        want = [nmse_by_hand(ref, p, np.ones(u.size)) for p in tiled]
        assert_allclose(boucwen.cost(pop, u, ref, DT, periodic=True, periods=periods), want, rtol=1e-12)
    # not periodic: periods changes nothing
    assert_array_equal(boucwen.simulate(pop, u, DT, periods=3), boucwen.simulate(pop, u, DT))


def test_residuals_square_to_the_cost_and_score(record):
    u, ref, pop = record
    w = np.ones(u.size)
    w[:40] = 0.0
    for kw in ({}, {"weight": w}, {"periodic": True, "periods": 2}):
        prep = boucwen.MODEL.prepare(u, DT, ref=ref, **kw)
        r = prep.residuals(pop)
        assert_allclose(np.sum(r**2, axis=-1), prep.cost(pop), rtol=1e-12)
        value, fit, rmse = prep.score(pop[0])
        assert value == pytest.approx(float(prep.cost(pop[0])), rel=1e-14)
        assert fit == pytest.approx(100 * (1 - np.sqrt(value / 100)), rel=1e-14)
        pred = prep.simulate(pop[0])
        ww = kw.get("weight", np.ones(u.size))
        assert rmse == pytest.approx(np.sqrt(np.sum(ww * (ref - pred) ** 2) / ww.sum()), rel=1e-10)
    cost = summed_cost(boucwen.MODEL, [u, u], [ref, ref], DT, weights=[None, w])
    assert_allclose(np.sum(cost.residuals(pop[0]) ** 2), cost(pop[:1])[0], rtol=1e-12)


def test_summed_cost_takes_channels_kinds_and_periodic_records():
    spencer = get_model("spencer_damper")
    p = np.array([140, 695, 21, 3.5, 283, 2.95, 46.9, 5, 14.3, 363, 363, 301, 2, 190.0])
    dt = 1 / 3000  # the 1997 values are stiff: RK4 needs the Dyke records' rate
    t = np.arange(1500) * dt
    x = np.sin(2 * np.pi * 2.5 * t)
    volts = 1.0 + np.sin(2 * np.pi * 0.5 * t)
    ref = spencer.simulate(p, x, dt, channels={"voltage": volts})
    cost = summed_cost(spencer, [x], [ref], dt, channels=[{"voltage": volts}])
    assert cost(p[None])[0] < 1e-20
    assert summed_cost(spencer, [x], [ref], dt)(p[None])[0] > 1.0  # the voltage matters
    with pytest.raises(ValueError, match="takes input_kind='displacement' or 'velocity'"):
        summed_cost(spencer, [x], [ref], dt, input_kind="force")


def test_an_augmented_model_takes_sample_weights_in_its_cost_and_residuals():
    """The effect models have no prepared path: their weighted eq. 8 (a held-out score window of
    the diagnosis) is the weighted MSE of their simulation, and the residuals' sum of squares."""
    from pipeline.models import get_model
    from pipeline.objective import summed_cost

    model = get_model("linear+cubic_stiffness")
    rng = np.random.default_rng(3)
    u = 9.92 * rng.standard_normal(300)
    p = np.array([[1.0, 20.0, 6680.0, 1e9], [1.1, 18.0, 7000.0, 5e8]])
    ref = model.simulate(p[0], u, 0.004) + 1e-5 * rng.standard_normal(300)
    w = np.r_[np.zeros(120), np.ones(180)]
    cost = summed_cost(model, [u], [ref], 0.004, weights=[w])
    pred = model.simulate(p, u, 0.004)
    scored = ref[120:]
    by_hand = 100.0 * np.sum((pred[:, 120:] - scored) ** 2, axis=1) / (180 * np.var(scored))
    np.testing.assert_allclose(cost(p), by_hand, rtol=1e-10)
    np.testing.assert_allclose(np.sum(cost.residuals(p) ** 2, axis=1), by_hand, rtol=1e-10)
    assert cost.parts[0].score(p[1])[2] == pytest.approx(np.sqrt(np.mean((pred[1, 120:] - scored) ** 2)))
    unweighted = summed_cost(model, [u], [ref], 0.004)(p)
    assert not np.allclose(unweighted, by_hand)  # the weights change the figure: the check can fail
