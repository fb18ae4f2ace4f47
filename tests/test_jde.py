"""Self-adaptive DE (jDE, Brest et al. 2006), and the unchanged draws of the fixed-F/CR strategies."""

import hashlib

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pipeline.de import JDE_F_L, JDE_F_U, MIN_POP, STRATEGIES, check_settings, differential_evolution
from pipeline.models import boucwen
from pipeline.signals import gaussian_force

DT = 0.004


def sphere(pop: np.ndarray) -> np.ndarray:
    return np.sum(pop**2, axis=-1)


def rosenbrock(pop: np.ndarray) -> np.ndarray:
    return np.sum(100.0 * (pop[..., 1:] - pop[..., :-1] ** 2) ** 2 + (1.0 - pop[..., :-1]) ** 2, axis=-1)


def rastrigin(pop: np.ndarray) -> np.ndarray:
    return 10.0 * pop.shape[-1] + np.sum(pop**2 - 10.0 * np.cos(2.0 * np.pi * pop), axis=-1)


def history_digest(res) -> str:
    h = hashlib.sha256()
    for a in (res.history.population, res.history.costs, res.history.best_cost, res.history.best_params):
        h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    return h.hexdigest()


# Recorded with pipeline/de.py as it was before jDE was added. They guard bit-for-bit
# reproducibility of stored results: every stored rand1bin/best1bin run is replayed from its
# generator, so the draws (their order, shapes and use) of these strategies must never change.
# Rosenbrock is plain arithmetic, so the digests do not depend on the platform's libm.
FROZEN_HISTORIES = {
    ("rand1bin", "penalty"): "9fe396bb151aec74d6b8bf1e23c40c84d2992f0aed2c1272e201d3792d9407a2",
    ("rand1bin", "no_penalty"): "7a8feb6e46e0bf816754813d48fb38682cd8466b62696dbeb5b28976b1d8ed84",
    ("rand1bin", "init"): "9fcf7b3328df175c3e5a8dc9b5a10aa93824f56a9d1eb67727801b767483ddc0",
    ("best1bin", "penalty"): "74d301bff4a52d2b94bdc0ad4ea26cbc9bf9a2f152693f54858629050d8cbe07",
    ("best1bin", "no_penalty"): "c81f0ac998ca291a2a0c93f7165157cfd7ec3c5f1d435f4631926a2c90eeadde",
    ("best1bin", "init"): "83d060415663a2439923e48678b0de368f7f39726b14af5964520aabcf8ae657",
}


@pytest.mark.parametrize(("strategy", "case"), list(FROZEN_HISTORIES))
def test_fixed_strategies_replay_their_recorded_histories(strategy, case):
    kw = {"pop_size": 12, "generations": 25, "F": 0.9, "CR": 0.5, "strategy": strategy}
    if case == "init":
        kw.update(rng=123, init=np.random.default_rng(7).uniform(-3.0, 3.0, (12, 3)))
    else:
        kw.update(rng=np.random.default_rng(20010), penalty=case == "penalty")
    res = differential_evolution(rosenbrock, np.full(3, -2.0), np.full(3, 2.0), **kw)
    assert history_digest(res) == FROZEN_HISTORIES[(strategy, case)]
    assert res.history.F is None and res.history.CR is None


# Recorded with pipeline/de.py's numpy generation loop, before the loop was compiled: the digest
# of the histories above, then of every member's F and CR.
FROZEN_JDE_HISTORIES = {
    "penalty": "2412d67e5aa5fedd810dfa88c17b0084c08a3ddca297d3f9397b15fa946b2700",
    "no_penalty": "b3acbac2c89ba091da31f487013ae9c750ee4d85559c72b6ce6b2bf21e904f55",
    "init": "5148ebb213fe8474c1c2c5bb16a5ddb634f390827ecf4a7ce67a91daebc62dfc",
}


@pytest.mark.parametrize("case", list(FROZEN_JDE_HISTORIES))
def test_jde_replays_its_recorded_histories(case):
    kw = {"pop_size": 12, "generations": 25, "F": 0.9, "CR": 0.5, "strategy": "jde"}
    if case == "init":
        kw.update(rng=123, init=np.random.default_rng(7).uniform(-3.0, 3.0, (12, 3)))
    else:
        kw.update(rng=np.random.default_rng(20010), penalty=case == "penalty")
    res = differential_evolution(rosenbrock, np.full(3, -2.0), np.full(3, 2.0), **kw)
    h = hashlib.sha256(history_digest(res).encode())
    for a in (res.history.F, res.history.CR):
        h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    assert h.hexdigest() == FROZEN_JDE_HISTORIES[case]


def run_jde(cost=sphere, d=3, **kw):
    kw = {"pop_size": 10, "generations": 20, "F": 0.5, "CR": 0.9, "rng": 1, "strategy": "jde", **kw}
    return differential_evolution(cost, np.full(d, -5.0), np.full(d, 5.0), **kw)


def test_jde_is_registered():
    assert "jde" in STRATEGIES
    assert MIN_POP["jde"] == 4
    check_settings(4, 10, 0.5, 0.9, "jde")
    with pytest.raises(ValueError, match="at least 4"):
        check_settings(3, 10, 0.5, 0.9, "jde")


def test_jde_reproducible_for_fixed_rng():
    a = run_jde(rng=np.random.default_rng(42))
    b = run_jde(rng=np.random.default_rng(42))
    c = run_jde(rng=42)
    for other in (b, c):
        assert_array_equal(a.history.population, other.history.population)
        assert_array_equal(a.history.costs, other.history.costs)
        assert_array_equal(a.history.F, other.history.F)
        assert_array_equal(a.history.CR, other.history.CR)
        assert_array_equal(a.best, other.best)
    d = run_jde(rng=43)
    assert not np.array_equal(a.history.population[-1], d.history.population[-1])


def test_jde_adapts_f_and_cr_within_their_ranges():
    res = run_jde(rastrigin, d=2, pop_size=20, generations=60, F=0.5, CR=0.9, rng=3)
    f, cr = res.history.F, res.history.CR
    assert f.shape == cr.shape == (61, 20)
    assert_array_equal(f[0], 0.5)
    assert_array_equal(cr[0], 0.9)
    assert np.all((f >= JDE_F_L) & (f <= JDE_F_L + JDE_F_U))  # [0.1, 1.0]
    assert np.all((cr >= 0.0) & (cr <= 1.0))
    assert np.unique(f).size > 5 and np.unique(cr).size > 5  # they do adapt
    # a member's controls change only when its trial replaced it
    changed = (f[1:] != f[:-1]) | (cr[1:] != cr[:-1])
    replaced = np.any(res.history.population[1:] != res.history.population[:-1], axis=-1)
    assert not np.any(changed & ~replaced)


@pytest.mark.parametrize(
    ("cost", "lower", "upper", "optimum", "generations"),
    [
        (sphere, -5.0, 5.0, 0.0, 150),
        (rosenbrock, -2.0, 2.0, 1.0, 300),
        (rastrigin, -5.12, 5.12, 0.0, 200),
    ],
    ids=["sphere2", "rosenbrock2", "rastrigin2"],
)
def test_jde_converges_on_test_functions(cost, lower, upper, optimum, generations):
    res = differential_evolution(
        cost,
        np.full(2, lower),
        np.full(2, upper),
        pop_size=30,
        generations=generations,
        F=0.5,
        CR=0.9,
        rng=np.random.default_rng(5),
        strategy="jde",
    )
    assert_allclose(res.best, np.full(2, optimum), rtol=0, atol=1e-6)
    assert res.best_cost < 1e-10
    assert res.best_cost == float(cost(res.best))


def test_jde_honours_init():
    init = np.random.default_rng(3).uniform(-1.0, 1.0, (10, 3))
    init[0] = [7.0, 0.0, 0.0]  # outside the box: kept as given, not clipped
    res = run_jde(init=init, generations=5)
    assert_array_equal(res.history.population[0], init)
    assert_allclose(res.history.costs[0], sphere(init) + np.array([20 * (2 / 5) ** 2] + [0] * 9))
    with pytest.raises(ValueError, match="init must have shape"):
        run_jde(init=init[:5])


def test_jde_recovers_the_noise_free_boucwen_reference():
    u = gaussian_force(500, 9.92, np.random.default_rng(0))
    ref = boucwen.simulate(boucwen.REFERENCE, u, DT)
    lower = np.array([0.1, 2.0, 0.15, -15.0, 668.0])
    upper = np.array([10.0, 200.0, 15.0, -0.15, 66800.0])
    res = differential_evolution(
        lambda pop: boucwen.cost(pop, u, ref, DT),
        lower,
        upper,
        pop_size=30,
        generations=150,
        F=0.5,
        CR=0.9,
        rng=np.random.default_rng(2006),
        strategy="jde",
    )
    err = np.abs(res.best / boucwen.REFERENCE - 1.0)
    assert np.all(err[[0, 1, 4]] < 0.01), err  # m, c, A
    assert res.best_cost < 1e-3
