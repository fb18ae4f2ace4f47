"""Sensitivities, Cramér-Rao bounds, identifiability, cost profiles and the extended Table 4."""

import numpy as np
import pytest
import scipy.linalg
import xarray as xr
from numpy.testing import assert_allclose

from pipeline import uncertainty as unc
from pipeline.models import boucwen, linear
from pipeline.models.base import Model, mse

DT = 0.004
LINEAR_TRUE = np.array([1.0, 20.0, 6680.0])  # m, c, k: the Bouc-Wen system's linear limit


def exact_linear_sensitivities(theta: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """(N, 4): x and dx/d(m, c, k) of m x'' + c x' + k x = f, exact for a zero-order-hold input.

    The sensitivity equations (differentiate the ODE with respect to each parameter)

        m s_m'' + c s_m' + k s_m = -x'',   m s_c'' + c s_c' + k s_c = -x',   m s_k'' + ... = -x

    with the state and a constant input are one linear system w' = M w, so each sample interval
    is the matrix exponential expm(M dt): no integration error at all.
    """
    m, c, k = theta
    M = np.zeros((9, 9))  # w = [x, v, s_m, s_m', s_c, s_c', s_k, s_k', f]
    M[0, 1] = 1.0
    M[1, [0, 1, 8]] = [-k / m, -c / m, 1.0 / m]
    M[2, 3] = 1.0
    M[3, [0, 1, 8, 2, 3]] = [k / m**2, c / m**2, -1.0 / m**2, -k / m, -c / m]
    M[4, 5] = 1.0
    M[5, [1, 4, 5]] = [-1.0 / m, -k / m, -c / m]
    M[6, 7] = 1.0
    M[7, [0, 6, 7]] = [-1.0 / m, -k / m, -c / m]
    phi = scipy.linalg.expm(M * dt)
    w = np.zeros(9)
    out = np.zeros((u.size, 4))
    for i in range(u.size - 1):
        w[8] = u[i]
        w = phi @ w
        out[i + 1] = w[[0, 2, 4, 6]]
    return out


def column_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=0) / np.linalg.norm(b, axis=0)


def test_linear_sensitivity_matches_the_exact_sensitivity_equations(force):
    exact = exact_linear_sensitivities(LINEAR_TRUE, force, DT)
    errors = []
    for substeps in (1, 2, 4):
        S = unc.sensitivity_matrix(linear.MODEL, LINEAR_TRUE, force, DT, substeps=substeps)
        assert S.shape == (force.size, 3)
        errors.append(column_error(S, exact[:, 1:]))
    # what is left is RK4's own error, shrinking 16-fold per halving of the step (fourth order)
    assert np.all(errors[2] < 2e-5)
    assert np.all((errors[0] / errors[1] > 12) & (errors[0] / errors[1] < 20))


def test_linear_sensitivity_is_step_independent_and_matches_richardson(force):
    def S(step):
        return unc.sensitivity_matrix("linear", LINEAR_TRUE, force, DT, substeps=4, rel_step=step)

    base = S(1e-6)
    assert np.all(column_error(S(1e-5), base) < 1e-7)
    assert np.all(column_error(S(1e-4), base) < 1e-6)  # truncation error h^2 grows as expected
    # Richardson extrapolation of two coarse steps cancels the h^2 term
    richardson = (4.0 * S(1e-3) - S(2e-3)) / 3.0
    assert np.all(column_error(richardson, base) < 1e-8)
    assert column_error(S(1e-3), base).max() > 1e-6  # ...which was really there


def test_boucwen_sensitivity_is_step_independent(force):
    base = unc.sensitivity_matrix(boucwen.MODEL, boucwen.REFERENCE, force, DT)
    for step in (1e-7, 1e-5):
        other = unc.sensitivity_matrix(boucwen.MODEL, boucwen.REFERENCE, force, DT, rel_step=step)
        assert np.all(column_error(other, base) < 1e-6)


def test_free_selects_columns(force):
    full = unc.sensitivity_matrix("boucwen", boucwen.REFERENCE, force, DT)
    mask = np.array([True, False, True, True, False])
    assert_allclose(unc.sensitivity_matrix("boucwen", boucwen.REFERENCE, force, DT, free=mask), full[:, mask])
    assert_allclose(unc.sensitivity_matrix("boucwen", boucwen.REFERENCE, force, DT, free=[3]), full[:, [3]])
    with pytest.raises(ValueError, match="boolean free mask"):
        unc.sensitivity_matrix("boucwen", boucwen.REFERENCE, force, DT, free=[True, False])


def linear_in_parameters_model(X: np.ndarray) -> Model:
    """A toy 'simulator' y = X theta (the input is ignored): least squares is exactly linear."""

    def simulate(params, u, dt, *, substeps=1):
        return np.asarray(params, dtype=float) @ X.T

    def cost(params, u, ref, dt, *, substeps=1):
        return mse(ref, simulate(params, u, dt))

    return Model("toy", ("a", "b", "c"), "force", "displacement", simulate, cost)


def test_cramer_rao_is_exact_for_a_linear_in_parameters_model():
    rng = np.random.default_rng(11)
    n, sigma = 60, 0.3
    X = np.column_stack([np.ones(n), np.linspace(0, 1, n), rng.standard_normal(n)])
    theta = np.array([2.0, -1.0, 0.5])
    toy = linear_in_parameters_model(X)
    exact = sigma**2 * np.linalg.inv(X.T @ X)
    crb = unc.cramer_rao(toy, theta, np.zeros(n), 1.0, sigma)
    assert_allclose(crb, exact, rtol=1e-7)
    # Monte Carlo of the least-squares estimator (unbiased, efficient: its covariance is the bound)
    draws = 4000
    Y = (X @ theta)[:, None] + sigma * rng.standard_normal((n, draws))
    est = np.linalg.lstsq(X, Y, rcond=None)[0].T
    assert_allclose(est.mean(axis=0), theta, atol=4 * np.sqrt(np.diag(exact) / draws).max())
    mc = np.cov(est, rowvar=False)
    assert_allclose(np.sqrt(np.diag(mc)), unc.crb_std(crb), rtol=0.05)
    corr = lambda c: c / np.sqrt(np.outer(np.diag(c), np.diag(c)))  # noqa: E731
    assert_allclose(corr(mc), corr(crb), atol=0.05)


def test_cramer_rao_matches_monte_carlo_fits_of_the_linear_oscillator(force):
    """Gauss-Newton least-squares fits from 40 noise realisations scatter as the bound says."""
    clean = linear.simulate(LINEAR_TRUE, force, DT)
    sigma = 0.05 * np.std(clean)  # NSR 5 %
    bound = unc.cramer_rao_std("linear", LINEAR_TRUE, force, DT, sigma)
    rng = np.random.default_rng(8)
    fits = []
    for _ in range(40):
        y = clean + sigma * rng.standard_normal(clean.size)
        theta = LINEAR_TRUE.copy()
        for _ in range(4):  # Gauss-Newton converges in a few steps from the truth at this noise
            S = unc.sensitivity_matrix("linear", theta, force, DT)
            theta = theta + np.linalg.lstsq(S, y - linear.simulate(theta, force, DT), rcond=None)[0]
        fits.append(theta)
    spread = np.std(fits, axis=0, ddof=1)
    # 40 seeds estimate a std to about 11 %; deterministic rng, so this is a fixed check
    assert np.all((spread / bound > 0.7) & (spread / bound < 1.4))
    assert np.all(bound / LINEAR_TRUE < 0.05)


def product_model(base: Model, i: int) -> Model:
    """``base`` with parameter ``i`` split into two that enter only through their product."""
    names = (*base.param_names[:i], "p1", "p2", *base.param_names[i + 1 :])

    def merge(params):
        p = np.asarray(params, dtype=float)
        return np.concatenate([p[..., :i], p[..., i : i + 1] * p[..., i + 1 : i + 2], p[..., i + 2 :]], -1)

    return Model(
        "product",
        names,
        base.input_kind,
        base.output_kind,
        lambda params, u, dt, *, substeps=1: base.simulate(merge(params), u, dt, substeps=substeps),
        lambda params, u, ref, dt, *, substeps=1: base.cost(merge(params), u, ref, dt, substeps=substeps),
    )


def test_identifiability_flags_a_product_redundancy(force):
    well = unc.identifiability(
        unc.sensitivity_matrix("linear", LINEAR_TRUE, force, DT), params=LINEAR_TRUE, names=linear.PARAM_NAMES
    )
    assert well["condition_number"] < 1e3
    model = product_model(linear.MODEL, 0)  # m = p1 * p2
    theta = np.array([2.0, 0.5, 20.0, 6680.0])
    info = unc.identifiability(
        unc.sensitivity_matrix(model, theta, force, DT), params=theta, names=model.param_names
    )
    assert info["condition_number"] > 1e6
    assert info["collinearity"] > 1e6
    weakest = info["weak"][0]["vector"]
    # only ln p1 + ln p2 is determined: the undetermined relative direction is (1, -1)/sqrt(2)
    assert_allclose([weakest["p1"], weakest["p2"]], [2**-0.5, -(2**-0.5)], atol=1e-6)
    assert abs(weakest["c"]) < 1e-6 and abs(weakest["k"]) < 1e-6
    assert info["correlation"].loc["p1", "p2"] == pytest.approx(-1.0, abs=1e-6)


def test_identifiability_flags_a_sum_redundancy(force):
    def split_k(params):  # k = k1 + k2
        p = np.asarray(params, dtype=float)
        return np.concatenate([p[..., :2], p[..., 2:3] + p[..., 3:4]], -1)

    model = Model(
        "sum",
        ("m", "c", "k1", "k2"),
        "force",
        "displacement",
        lambda params, u, dt, *, substeps=1: linear.simulate(split_k(params), u, dt, substeps=substeps),
        lambda params, u, ref, dt, *, substeps=1: linear.cost(split_k(params), u, ref, dt),
    )
    theta = np.array([1.0, 20.0, 5000.0, 1680.0])
    S = unc.sensitivity_matrix(model, theta, force, DT)
    info = unc.identifiability(S, params=theta, names=model.param_names)
    assert info["condition_number"] > 1e6
    v = info["weak"][0]["vector"]
    # only k1 + k2 is determined: in relative terms k1 (dk1/k1) + k2 (dk2/k2) = 0, i.e. the direction
    # (k2, -k1) up to sign (the largest component is reported positive)
    assert_allclose([v["k1"], v["k2"]], np.array([-1680.0, 5000.0]) / np.hypot(1680.0, 5000.0), atol=1e-6)
    unscaled = unc.identifiability(S, names=model.param_names)  # unit-norm columns: same verdict
    assert unscaled["condition_number"] > 1e6


def test_identifiability_of_the_paper_system_names_beta_weakest(force):
    S = unc.sensitivity_matrix("boucwen", boucwen.REFERENCE, force, DT)
    info = unc.identifiability(S, params=boucwen.REFERENCE, names=boucwen.PARAM_NAMES, n_weak=2)
    assert 10 < info["condition_number"] < 1e4
    assert info["column_rms"].idxmin() == "beta"
    weakest = info["weak"][0]["vector"]
    assert max(weakest, key=lambda k: abs(weakest[k])) == "beta"
    corr = info["correlation"].to_numpy()
    assert_allclose(np.diag(corr), 1.0)
    assert_allclose(corr, corr.T, atol=1e-12)


def test_cost_profile_is_the_model_cost_along_one_parameter(force):
    ref = boucwen.simulate(boucwen.REFERENCE, force, DT)
    values = np.linspace(-2.0, -1.0, 11)
    prof = unc.cost_profile("boucwen", boucwen.REFERENCE, force, ref, DT, "beta", values)
    pop = np.repeat(boucwen.REFERENCE[None], values.size, axis=0)
    pop[:, 3] = values
    assert_allclose(prof, boucwen.cost(pop, force, ref, DT))
    assert np.argmin(prof) == 5 and prof[5] < 1e-20  # the truth, noise-free
    assert_allclose(unc.cost_profile(boucwen.MODEL, boucwen.REFERENCE, force, ref, DT, 3, values), prof)


def test_boucwen_states_reproduce_the_kernel(force):
    states = unc.boucwen_states(boucwen.REFERENCE, force, DT, substeps=2)
    assert_allclose(states[0], boucwen.simulate(boucwen.REFERENCE, force, DT, substeps=2), rtol=0, atol=1e-15)
    # with alpha = beta = 0 the hysteretic force is a linear spring: z = A x
    lin = unc.boucwen_states([1.0, 20.0, 0.0, 0.0, 6680.0], force, DT)
    assert_allclose(lin[2], 6680.0 * lin[0], rtol=0, atol=1e-12)


def synthetic_noise_store(force: np.ndarray, levels, seeds: int, rng: np.random.Generator) -> xr.Dataset:
    """A results store in the pipeline layout whose estimates are drawn from the bound itself."""
    clean = linear.simulate(LINEAR_TRUE, force, DT)
    unit = unc.cramer_rao("linear", LINEAR_TRUE, force, DT, 1.0)
    nsr = np.repeat(np.asarray(levels, dtype=float), seeds)
    best = np.stack(
        [rng.multivariate_normal(LINEAR_TRUE, (r / 100 * np.std(clean)) ** 2 * unit) for r in nsr]
    )
    n_runs, n_gen = nsr.size, 3
    seed = np.tile(np.arange(seeds), len(levels))
    keys = [f"noise/output/nsr={r:g}/seed={s:04d}" for r, s in zip(nsr, seed, strict=True)]
    return xr.Dataset(
        {
            "best_params": (("run", "generation", "param"), np.repeat(best[:, None], n_gen, axis=1)),
            "best_cost": (("run", "generation"), np.ones((n_runs, n_gen))),
            # the final estimate tables use (pipeline.results.final_estimate): a one-member population
            "final_population": (("run", "member", "param"), best[:, None]),
            "final_costs": (("run", "member"), np.ones((n_runs, 1))),
            "true_params": (("run", "param"), np.tile(LINEAR_TRUE, (n_runs, 1))),
            "input": (("run", "time"), np.tile(force, (n_runs, 1))),
            "clean": (("run", "time"), np.tile(clean, (n_runs, 1))),
        },
        coords={
            "run": keys,
            "nsr": ("run", nsr),
            "noise_kind": ("run", ["output"] * n_runs),
            "study": ("run", ["noise"] * n_runs),
            "seed": ("run", seed),
            "param": list(linear.PARAM_NAMES),
        },
        attrs={"model": "linear", "dt": DT, "substeps": 1},
    )


def test_crb_table_compares_the_spread_with_the_bound(force):
    ds = synthetic_noise_store(force, (1, 10, 100), 40, np.random.default_rng(4))
    table = unc.crb_table(ds)
    assert list(table.index) == [1.0, 10.0, 100.0]
    assert (table["runs"] == 40).all()
    clean_std = np.std(linear.simulate(LINEAR_TRUE, force, DT))
    expected = np.outer([0.01, 0.1, 1.0], unc.cramer_rao_std("linear", LINEAR_TRUE, force, DT, clean_std))
    for j, p in enumerate(linear.PARAM_NAMES):
        assert_allclose(table[f"{p}_crb_std"], expected[:, j], rtol=1e-9)
        # estimates drawn from the bound: spread / bound is 1 up to 40-sample noise
        assert table[f"{p}_ratio"].between(0.7, 1.35).all()
        assert table[f"{p}_robust_ratio"].between(0.6, 1.5).all()
    with pytest.raises(ValueError, match="need at least 50"):
        unc.crb_table(ds, min_seeds=50)
    with pytest.raises(ValueError, match="no 'clean' records"):
        unc.crb_table(ds.drop_vars("clean"))
