"""The compiled DE engine against the numpy engine it replaced (tests/reference_de.py), bit for bit,
and the selection rule for diverged members."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from pipeline.de import _draw, differential_evolution
from pipeline.models import boucwen
from pipeline.search import SearchBox
from tests.reference_de import reference_differential_evolution


def rosenbrock(pop: np.ndarray) -> np.ndarray:
    return np.sum(100.0 * (pop[..., 1:] - pop[..., :-1] ** 2) ** 2 + (1.0 - pop[..., :-1]) ** 2, axis=-1)


def walls(pop: np.ndarray) -> np.ndarray:
    """Rosenbrock with holes: NaN where the first coordinate is above 1, +inf below -1."""
    c = rosenbrock(pop)
    return np.where(pop[:, 0] > 1.0, np.nan, np.where(pop[:, 0] < -1.0, np.inf, c))


def assert_same_run(a, b):
    for name in ("population", "costs", "best_cost", "best_params"):
        assert_array_equal(getattr(a.history, name), getattr(b.history, name), err_msg=name)
    for name in ("F", "CR"):
        x, y = getattr(a.history, name), getattr(b.history, name)
        assert (x is None) == (y is None)
        if x is not None:
            assert_array_equal(x, y, err_msg=name)
    assert_array_equal(a.best, b.best)
    assert_array_equal(a.population, b.population)
    assert_array_equal(a.costs, b.costs)
    assert a.best_cost == b.best_cost and a.n_evals == b.n_evals


CASES = [
    # strategy, pop_size, dims, generations, F, CR, penalty, cost, init, scale
    ("rand1bin", 4, 1, 30, 0.5, 0.9, True, rosenbrock, False, None),
    ("rand1bin", 13, 9, 20, 0.9, 0.5, True, rosenbrock, False, None),  # 9 terms: numpy's pairwise sum
    ("rand1bin", 7, 3, 25, 2.0, 0.0, False, walls, True, None),
    ("best1bin", 3, 2, 40, 0.7, 1.0, True, walls, False, None),
    ("best1bin", 31, 20, 10, 1.2, 0.3, True, rosenbrock, True, None),
    ("jde", 4, 2, 30, 0.5, 0.9, True, walls, False, None),
    ("jde", 17, 6, 25, 0.9, 0.1, True, rosenbrock, True, ("log", "linear", "log", "log", "linear", "log")),
    ("rand1bin", 12, 4, 20, 0.8, 0.7, True, walls, False, ("log", "log", "linear", "log")),
]


@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}-{c[1]}x{c[2]}" for c in CASES])
def test_compiled_engine_matches_the_numpy_engine_bit_for_bit(case):
    strategy, s, d, g, F, CR, penalty, cost, with_init, scale = case
    lower, upper = np.full(d, -2.0), np.full(d, 2.0)
    if scale is not None:  # log coordinates need one-signed boxes: alternate positive and negative
        sign = np.where(np.arange(d) % 2, -1.0, 1.0)
        lower, upper = np.where(sign > 0, 0.01, -30.0), np.where(sign > 0, 30.0, -0.01)
        lower = np.where(np.array(scale) == "log", lower, -2.0)
        upper = np.where(np.array(scale) == "log", upper, 2.0)
    kw = {"pop_size": s, "generations": g, "F": F, "CR": CR, "penalty": penalty, "strategy": strategy}
    if scale is not None:
        kw["scale"] = scale
    if with_init:  # some members outside the box (in search coordinates): kept, and penalised
        box = SearchBox.from_scales(lower, upper, scale)
        u = np.random.default_rng(d).uniform(-0.2, 1.2, (s, d))
        kw["init"] = box.to_natural(box.q_lower + u * (box.q_upper - box.q_lower))
    rng_a, rng_b = np.random.default_rng(s * 31 + d), np.random.default_rng(s * 31 + d)
    a = differential_evolution(cost, lower, upper, rng=rng_a, **kw)
    b = reference_differential_evolution(cost, lower, upper, rng=rng_b, **kw)
    assert_same_run(a, b)
    # the caller's generator is left where the numpy engine left it
    assert rng_a.bit_generator.state == rng_b.bit_generator.state


def test_compiled_engine_matches_on_the_boucwen_cost_with_diverging_members(force, box):
    ref = boucwen.simulate(boucwen.REFERENCE, force, 0.004)
    cost = lambda pop: boucwen.cost(pop, force, ref, 0.004)  # noqa: E731
    init = box[0] + np.random.default_rng(0).random((30, 5)) * (box[1] - box[0])
    init[:8] = [0.1, 2.0, 0.15, -15.0, 66800.0]  # m small, alpha + beta < 0: blows up
    init[:8] *= np.random.default_rng(1).uniform(1.0, 1.5, (8, 5))
    for strategy in ("rand1bin", "best1bin", "jde"):
        kw = {"pop_size": 30, "generations": 15, "F": 0.9, "CR": 0.5, "strategy": strategy, "rng": 11}
        a = differential_evolution(cost, *box, init=init, **kw)
        assert np.isinf(a.history.costs[0]).sum() >= 8
        assert_same_run(a, reference_differential_evolution(cost, *box, init=init, **kw))


def test_draws_are_numpys_stream():
    rng, same = np.random.default_rng(5), np.random.default_rng(5)
    picks, uniforms = _draw(rng, 3, 6, 2, True)
    for g in range(3):
        assert_array_equal(uniforms[g, :, 2:], same.random((6, 4)))
        keys = same.random((6, 6))
        np.fill_diagonal(keys, 2.0)
        assert_array_equal(picks[g, :, :3], np.argsort(keys, axis=1)[:, :3])
        assert_array_equal(uniforms[g, :, :2], same.random((6, 2)))
        assert_array_equal(picks[g, :, 3], same.integers(0, 2, 6))
    assert rng.bit_generator.state == same.bit_generator.state


@pytest.mark.parametrize("strategy", ["rand1bin", "best1bin", "jde"])
@pytest.mark.parametrize("bad", [np.inf, np.nan])
def test_an_infinite_trial_never_replaces_an_infinite_target(strategy, bad):
    """Members where the cost is infinite (or NaN) stay exactly where they are until a finite trial
    replaces them; "not worse" alone would let them random-walk on inf == inf."""

    def cost(pop):
        return np.where(pop[:, 0] > -0.5, bad, np.sum(pop**2, axis=-1))

    kw = {"pop_size": 12, "generations": 30, "rng": 3, "strategy": strategy, "penalty": False, "F": 0.5}
    lower, upper = np.full(3, -1.0), np.full(3, 2.0)
    # every member, and every trial they can make (p0 >= 1 + 0.5 (1 - 2)), where the cost is infinite
    init = np.random.default_rng(1).uniform(1.0, 2.0, (12, 3))
    res = differential_evolution(cost, lower, upper, init=init, **{**kw, "CR": 1.0})
    assert np.all(np.isinf(res.history.costs))
    assert_array_equal(res.history.population, np.broadcast_to(init, res.history.population.shape))
    # half the members where it is finite: an infinite member moves only when a finite trial takes its place
    init[:6, 0] -= 2.5
    h = differential_evolution(cost, lower, upper, init=init, **kw).history
    moved = np.any(h.population[1:] != h.population[:-1], axis=-1)
    assert not np.any(moved & np.isinf(h.costs[1:]))
    assert np.any(moved & np.isinf(h.costs[:-1]))
