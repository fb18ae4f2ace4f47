"""Log-scaled search per parameter (pipeline/search.py): coordinates, penalty, DE, refinement, config."""

import itertools
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pipeline.config import ConfigError, compose_app
from pipeline.de import differential_evolution
from pipeline.objective import PENALTY_WEIGHT, penalty
from pipeline.polish import polish
from pipeline.runner import run_one
from pipeline.search import SearchBox
from pipeline.sweep import plan

# a toy fit spanning 4 decades: two exponential decays, time constants searched in [1e-4, 1] s
T = np.linspace(0.0, 1.0, 200)
STAR = np.array([1.0, 3e-3, 0.2, 0.5])  # amplitude 1, time constant 3 ms; amplitude 0.2, 0.5 s
LOWER = np.array([0.5, 1e-4, 0.05, 1e-4])
UPPER = np.array([5.0, 1.0, 0.45, 1.0])  # the amplitudes' boxes keep the two terms from swapping
LOG_TAU = ("linear", "log", "linear", "log")


def decays(p: np.ndarray) -> np.ndarray:
    return p[..., 0, None] * np.exp(-T / p[..., 1, None]) + p[..., 2, None] * np.exp(-T / p[..., 3, None])


REF = decays(STAR)
SCALE = np.sqrt(100.0 / (T.size * np.var(REF)))


def residuals(pop: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore", invalid="ignore"):
        return SCALE * (REF - decays(pop))


def cost(pop: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        return np.sum(residuals(pop) ** 2, axis=-1)


def test_coordinates_round_trip_and_keep_the_sign():
    box = SearchBox.from_scales([0.1, -15.0, -2.0], [10.0, -0.15, 3.0], ("log", "log", "linear"))
    assert_allclose(box.q_lower, [np.log(0.1), np.log(0.15), -2.0], rtol=1e-15)
    assert_allclose(box.q_upper, [np.log(10.0), np.log(15.0), 3.0], rtol=1e-15)
    p = np.array([[1.0, -1.5, 0.25], [0.1, -15.0, -2.0]])
    q = box.to_search(p)
    assert_allclose(q, [[0.0, np.log(1.5), 0.25], [np.log(0.1), np.log(15.0), -2.0]], rtol=1e-15)
    assert_allclose(box.to_natural(q), p, rtol=1e-15)
    assert_array_equal(box.to_natural(q)[:, 2], p[:, 2])  # a linear coordinate is the parameter itself
    with pytest.raises(ValueError, match="log-scaled parameter 1, whose sign must be -"):
        box.to_search(np.array([1.0, 1.5, 0.0]), "init")


@pytest.mark.parametrize(
    ("lower", "upper", "scale", "message"),
    [
        ([-1.0, 0.1], [1.0, 1.0], ("log", "linear"), "'k' is searched on the log scale.*got \\[-1.0, 1.0\\]"),
        ([0.0, 0.1], [1.0, 1.0], ("log", "linear"), "'k' is searched on the log scale.*got \\[0.0, 1.0\\]"),
        ([0.1, 0.1], [1.0, 1.0], ("linear", "ln"), "scale of 'c' must be one of linear, log; got 'ln'"),
        ([0.1, 0.1], [1.0, 1.0], ("log",), "need one scale per parameter"),
    ],
)
def test_bad_scales_are_refused_naming_the_parameter(lower, upper, scale, message):
    with pytest.raises(ValueError, match=message):
        SearchBox.from_scales(lower, upper, scale, ["k", "c"])


def test_penalty_in_log_coordinates_is_scaled_by_the_width():
    box = SearchBox.from_scales([0.01, 2.0], [100.0, 200.0], ("log", "linear"))
    width = np.log(100.0) - np.log(0.01)
    # a decade below the box in the log coordinate, and the linear one 10 % above its bound
    q = np.array([[np.log(0.001), 220.0], [np.log(10.0), 20.0]])
    want = PENALTY_WEIGHT * np.array([(np.log(10.0) / width) ** 2 + 0.1**2, 0.0])
    assert_allclose(box.penalty(q), want, rtol=1e-13)
    # every coordinate linear: eq. 10 itself
    lin = SearchBox.from_scales([0.01, 2.0], [100.0, 200.0])
    x = np.array([[200.0, 1.0]])
    assert_array_equal(lin.penalty(x), penalty(x, np.array([0.01, 2.0]), np.array([100.0, 200.0])))


def test_initial_population_is_uniform_in_the_log_coordinates():
    res = differential_evolution(cost, LOWER, UPPER, pop_size=200, generations=0, rng=3, scale=LOG_TAU)
    box = SearchBox.from_scales(LOWER, UPPER, LOG_TAU)
    draws = np.random.default_rng(3).random((200, 4))  # the same draws as the linear start
    assert_allclose(
        res.history.population[0], box.to_natural(box.q_lower + draws * (box.q_upper - box.q_lower))
    )
    taus = res.history.population[0][:, 1]
    # uniform in decades: about a quarter of the members in each of the 4 decades
    counts = np.histogram(np.log10(taus), bins=[-4, -3, -2, -1, 0])[0]
    assert np.all((counts > 30) & (counts < 70)), counts


def test_mutation_acts_on_the_log_coordinates():
    seen = []

    def recording(pop):
        seen.append(pop.copy())
        return np.sum(np.log(np.abs(pop)) ** 2, axis=-1)

    kw = {"pop_size": 6, "generations": 1, "F": 0.7, "CR": 1.0, "rng": 4}
    lower, upper = np.array([1e-3, -1e3]), np.array([1.0, -1.0])
    for scale, in_log in ((("log", "log"), True), (None, False)):
        seen.clear()
        differential_evolution(recording, lower, upper, scale=scale, **kw)
        start, trial = (np.log(np.abs(s)) if in_log else s for s in seen)
        # with CR = 1 every trial is a mutant P_r1 + F (P_r2 - P_r3) of three distinct members
        mutants = [start[a] + 0.7 * (start[b] - start[c]) for a, b, c in itertools.permutations(range(6), 3)]
        for t in trial:
            assert min(np.max(np.abs(m - t)) for m in mutants) < 1e-12
        if in_log:
            assert np.all(seen[1][:, 1] < 0)  # the sign of a negative log parameter is kept


def test_log_search_finds_an_optimum_four_decades_wide_where_linear_search_mostly_fails():
    def found(scale):
        hits = 0
        for seed in range(8):
            res = differential_evolution(
                cost, LOWER, UPPER, pop_size=20, generations=150, rng=seed, scale=scale
            )
            hits += bool(np.all(np.abs(res.best / STAR - 1.0) < 1e-5))
        return hits

    log_hits, linear_hits = found(LOG_TAU), found(None)
    assert log_hits >= 7, log_hits
    assert linear_hits <= 2, linear_hits


def test_refinement_in_log_coordinates_recovers_the_optimum():
    start = STAR * np.array([1.2, 0.5, 0.9, 1.8])
    for scale in (LOG_TAU, None):
        out = polish(residuals, start, LOWER, UPPER, scale=scale, cost=cost)
        assert_allclose(out.x, STAR, rtol=1e-6)
        assert out.cost == float(cost(out.x[None])[0]) < 1e-12
        assert np.all((out.x >= LOWER) & (out.x <= UPPER))


def test_a_run_records_and_uses_each_parameters_scale(tmp_path):
    app = compose_app(
        ["data.n_samples=200", "de.generations=3", "de.pop_size=40", "model.params.beta.scale=log"], tmp_path
    )
    assert app.model.scale == ("linear", "linear", "linear", "log", "linear")
    spec = plan(app)[0].specs[0]
    ds = run_one(spec).isel(run=0)
    assert_array_equal(ds.log_search.values, [0, 0, 0, 1, 0])
    beta = ds.population.isel(generation=0).sel(param="beta").values
    assert np.all((beta <= -0.15) & (beta >= -15.0))
    # uniform in log: as many members in [-1.5, -0.15] as in [-15, -1.5]; linearly, 1 in 11
    assert 10 <= np.sum(beta > -1.5) <= 30
    linear = run_one(replace(spec, scale=())).isel(run=0)
    assert_array_equal(linear.log_search.values, 0)
    assert np.sum(linear.population.isel(generation=0).sel(param="beta").values > -1.5) <= 10


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["model=boucwen_general", "model.params.k.scale=log"],
            "'model.params.k' is searched on the log scale",
        ),
        (["model.params.m.scale=logarithmic"], "model.params.m.scale must be one of linear, log"),
        (["model.params.m.free=1"], "model.params.m.free must be true or false; got 1"),
    ],
)
def test_bad_scale_settings_are_refused(tmp_path, overrides, message):
    with pytest.raises(ConfigError, match=message):
        compose_app(overrides, tmp_path)
