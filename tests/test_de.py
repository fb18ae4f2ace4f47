"""The DE engine: reproducibility, convergence on test functions, history, settings, Bouc-Wen."""

import itertools
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pipeline.de import differential_evolution
from pipeline.models import boucwen
from pipeline.objective import penalty

DT = 0.004


def sphere(pop: np.ndarray) -> np.ndarray:
    return np.sum(pop**2, axis=-1)


def rosenbrock(pop: np.ndarray) -> np.ndarray:
    return np.sum(100.0 * (pop[..., 1:] - pop[..., :-1] ** 2) ** 2 + (1.0 - pop[..., :-1]) ** 2, axis=-1)


def run(cost=sphere, d=3, **kw):
    kw = {"pop_size": 10, "generations": 15, "F": 0.5, "CR": 0.9, "rng": 1, **kw}
    return differential_evolution(cost, np.full(d, -5.0), np.full(d, 5.0), **kw)


def test_reproducible_for_fixed_rng():
    a = run(rng=np.random.default_rng(42))
    b = run(rng=np.random.default_rng(42))
    c = run(rng=42)  # a seed builds the same Generator
    for other in (b, c):
        assert_array_equal(a.history.population, other.history.population)
        assert_array_equal(a.history.costs, other.history.costs)
        assert_array_equal(a.history.best_cost, other.history.best_cost)
        assert_array_equal(a.history.best_params, other.history.best_params)
        assert_array_equal(a.best, other.best)


def test_different_seeds_differ():
    a, b = run(rng=1), run(rng=2)
    assert not np.array_equal(a.history.population[0], b.history.population[0])
    assert not np.array_equal(a.history.population[-1], b.history.population[-1])


@pytest.mark.parametrize("strategy", ["rand1bin", "best1bin"])
@pytest.mark.parametrize(
    ("cost", "d", "lower", "upper", "optimum", "generations"),
    [
        (sphere, 2, -5.0, 5.0, 0.0, 150),
        (sphere, 4, -5.0, 5.0, 0.0, 200),
        (rosenbrock, 2, -2.0, 2.0, 1.0, 300),
        # [0, 2] keeps the 4-D Rosenbrock's local minimum near x1 = -0.78 out of the start box:
        # greedy best1bin falls into it for some seeds, which says nothing about the engine
        (rosenbrock, 4, 0.0, 2.0, 1.0, 600),
    ],
    ids=["sphere2", "sphere4", "rosenbrock2", "rosenbrock4"],
)
def test_converges_on_test_functions(strategy, cost, d, lower, upper, optimum, generations):
    res = differential_evolution(
        cost,
        np.full(d, lower),
        np.full(d, upper),
        pop_size=40,
        generations=generations,
        F=0.7,
        CR=0.9,
        rng=np.random.default_rng(5),
        strategy=strategy,
    )
    assert_allclose(res.best, np.full(d, optimum), rtol=0, atol=1e-6)
    assert res.best_cost < 1e-10
    assert res.best_cost == pytest.approx(float(cost(res.best)), abs=1e-300)


def test_honours_init():
    init = np.random.default_rng(3).uniform(-1.0, 1.0, (10, 3))
    init[0] = [7.0, 0.0, 0.0]  # outside the box: kept as given, not clipped
    res = run(init=init.copy(), generations=5)
    assert_array_equal(res.history.population[0], init)
    assert_array_equal(res.history.costs[0], sphere(init) + penalty(init, np.full(3, -5.0), np.full(3, 5.0)))


def test_init_is_not_modified_in_place():
    init = np.random.default_rng(3).uniform(-1.0, 1.0, (10, 3))
    keep = init.copy()
    run(init=init, generations=5)
    assert_array_equal(init, keep)


def test_history_shapes_and_monotone_best():
    g, s, d = 12, 8, 3
    res = run(pop_size=s, generations=g, d=d)
    h = res.history
    assert h.population.shape == (g + 1, s, d)
    assert h.costs.shape == (g + 1, s)
    assert h.best_cost.shape == (g + 1,)
    assert h.best_params.shape == (g + 1, d)
    assert np.all(np.diff(h.best_cost) <= 0)
    # greedy selection: no member's cost ever gets worse
    assert np.all(np.diff(h.costs, axis=0) <= 0)
    assert_array_equal(h.best_cost, h.costs.min(axis=1))
    assert_allclose(sphere(h.best_params), h.best_cost, rtol=1e-15)
    assert_array_equal(h.population[-1], res.population)
    assert_array_equal(h.costs[-1], res.costs)
    assert res.best_cost == h.best_cost[-1]
    assert_array_equal(res.best, h.best_params[-1])
    assert res.n_evals == s * (g + 1)
    assert res.best_cost < h.best_cost[0]


def test_callback_sees_every_generation():
    seen = []
    res = run(generations=7, callback=lambda g, best: seen.append((g, best)))
    assert [g for g, _ in seen] == list(range(1, 8))
    assert_allclose([b for _, b in seen], res.history.best_cost[1:], rtol=0)


@pytest.mark.parametrize("strategy", ["rand1bin", "best1bin"])
def test_crossover_forces_one_gene(strategy):
    """CR = 0: every trial takes exactly one gene from its mutant (the forced one)."""
    calls = []

    def recording(pop):
        calls.append(pop.copy())
        return sphere(pop)

    res = run(cost=recording, CR=0.0, generations=6, d=4, strategy=strategy)
    assert len(calls) == 7
    for g, trial in enumerate(calls[1:], start=1):
        target = res.history.population[g - 1]
        assert_array_equal(np.sum(trial != target, axis=1), 1)
    assert res.best_cost < res.history.best_cost[0]


@pytest.mark.parametrize("strategy", ["rand1bin", "best1bin"])
def test_mutant_uses_distinct_members_other_than_the_target(strategy):
    """CR = 1: each trial is the mutant; find donors that build it exactly (Storn & Price)."""
    calls = []

    def recording(pop):
        calls.append(pop.copy())
        return sphere(pop)

    s, f = 5, 0.5
    res = run(cost=recording, CR=1.0, F=f, pop_size=s, generations=8, strategy=strategy)
    for g, trial in enumerate(calls[1:], start=1):
        pop = res.history.population[g - 1]
        best = int(np.argmin(res.history.costs[g - 1]))
        for i in range(s):
            others = [j for j in range(s) if j != i]
            if strategy == "rand1bin":
                builds = [
                    np.array_equal(trial[i], pop[a] + f * (pop[b] - pop[c]))
                    for a, b, c in itertools.permutations(others, 3)
                ]
            else:
                builds = [
                    np.array_equal(trial[i], pop[best] + f * (pop[b] - pop[c]))
                    for b, c in itertools.permutations(others, 2)
                ]
            assert any(builds), f"generation {g}, member {i}"


def test_penalty_switch():
    lower, upper = np.full(3, -1.0), np.full(3, 1.0)
    init = np.random.default_rng(0).uniform(-3.0, 3.0, (10, 3))
    kw = {"pop_size": 10, "generations": 0, "F": 0.5, "CR": 0.9, "rng": 0, "init": init}
    with_pen = differential_evolution(sphere, lower, upper, **kw)
    without = differential_evolution(sphere, lower, upper, penalty=False, **kw)
    assert_array_equal(without.costs, sphere(init))
    assert_allclose(with_pen.costs, sphere(init) + penalty(init, lower, upper), rtol=1e-15)
    assert np.any(with_pen.costs > without.costs)


@pytest.mark.parametrize(
    ("kw", "pattern"),
    [
        ({"pop_size": 3}, r"pop_size=3\b"),
        ({"pop_size": 2, "strategy": "best1bin"}, r"pop_size=2\b"),
        ({"pop_size": 10.5}, r"pop_size=10\.5"),
        ({"F": 0.0}, r"F.*got 0\.0"),
        ({"F": 2.5}, r"F.*got 2\.5"),
        ({"F": -0.3}, r"F.*got -0\.3"),
        ({"CR": 1.5}, r"CR.*got 1\.5"),
        ({"CR": -0.1}, r"CR.*got -0\.1"),
        ({"generations": -1}, r"generations.*-1"),
        ({"strategy": "rand2exp"}, r"rand2exp"),
        ({"init": np.zeros((9, 3))}, re.escape("(9, 3)")),
        ({"init": np.zeros((10, 2))}, re.escape("(10, 2)")),
    ],
)
def test_bad_settings_raise_naming_the_value(kw, pattern):
    with pytest.raises(ValueError, match=pattern):
        run(**kw)


@pytest.mark.parametrize(
    ("lower", "upper", "pattern"),
    [
        ([0.0, 1.0], [1.0, 1.0], r"lower=1\.0, upper=1\.0"),
        ([0.0, 5.0], [1.0, 2.0], r"lower=5\.0, upper=2\.0"),
        ([0.0, -np.inf], [1.0, 2.0], r"-inf"),
        ([0.0, 0.0], [1.0, 1.0, 1.0], r"\(2,\).*\(3,\)"),
    ],
)
def test_bad_bounds_raise_naming_the_value(lower, upper, pattern):
    with pytest.raises(ValueError, match=pattern):
        differential_evolution(sphere, np.array(lower), np.array(upper), pop_size=10, generations=1, rng=0)


def test_nan_cost_is_treated_as_inf():
    def half_nan(pop):
        c = sphere(pop)
        c[pop[:, 0] > 0] = np.nan
        return c

    res = run(cost=half_nan, pop_size=12, generations=40, d=2)
    h = res.history
    assert not np.any(np.isnan(h.costs))
    assert np.any(h.costs[0] == np.inf)
    assert_array_equal(h.costs[h.population[..., 0] > 0], np.inf)
    assert res.best[0] <= 0
    assert np.isfinite(res.best_cost)


def test_recovers_boucwen_from_noise_free_data(box):
    """Section 6.1 in miniature: N = 500, 30 members, 100 generations, F = 0.5, CR = 0.9."""
    lower, upper = box
    f = np.random.default_rng(2001).standard_normal(500)
    f *= 9.92 / np.sqrt(np.mean(f**2))
    ref = boucwen.simulate(boucwen.REFERENCE, f, DT)
    res = differential_evolution(
        lambda pop: boucwen.cost(pop, f, ref, DT),
        lower,
        upper,
        pop_size=30,
        generations=100,
        F=0.5,
        CR=0.9,
        rng=np.random.default_rng(0),
    )
    assert res.best_cost < 1e-2
    m, c, a = res.best[[0, 1, 4]]
    assert_allclose([m, c, a], boucwen.REFERENCE[[0, 1, 4]], rtol=0.01)
