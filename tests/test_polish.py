"""DE's local refinement (pipeline/polish.py): the residuals, the least squares, and their record."""

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from pipeline.config import ConfigError, compose_app
from pipeline.models import boucwen, get_model
from pipeline.objective import penalty, summed_cost
from pipeline.polish import STATUS_NOT_FINITE, polish, polish_accepted
from pipeline.report import write_tables
from pipeline.results import final_estimate, open_results
from pipeline.runner import run_one
from pipeline.sweep import plan, run
from pipeline.tables import polish_table

from .tiny_stores import tiny_store

DT = 0.004
TRUE = boucwen.REFERENCE


@pytest.fixture
def two_records(force):
    """Two experiments of the paper's system: the force and its reversed copy at half amplitude."""
    u2 = 0.5 * force[::-1].copy()
    return [force, u2], [boucwen.simulate(TRUE, force, DT), boucwen.simulate(TRUE, u2, DT)]


def test_squared_residuals_are_the_summed_eq8_cost(two_records, box):
    inputs, refs = two_records
    free = np.array([True, True, False, True, True])
    rng = np.random.default_rng(0)
    pop = (box[0] + rng.random((9, 5)) * (box[1] - box[0]))[:, free]
    res = summed_cost(boucwen.MODEL, inputs, refs, DT, full_params=TRUE, free=free).residuals(pop)
    cost = summed_cost(boucwen.MODEL, inputs, refs, DT, full_params=TRUE, free=free)(pop)
    assert res.shape == (9, 2 * 300)
    finite = np.isfinite(cost)
    assert finite.sum() >= 5
    assert_allclose(np.sum(res[finite] ** 2, axis=1), cost[finite], rtol=1e-11)
    # by hand for one member: sqrt(100 / (N var y)) (y - yhat), experiment after experiment
    full = TRUE.copy()
    full[free] = pop[0]
    want = [
        np.sqrt(100 / (300 * np.var(r))) * (r - boucwen.simulate(full, u, DT))
        for u, r in zip(inputs, refs, strict=True)
    ]
    assert_allclose(res[0], np.concatenate(want), rtol=1e-12, atol=1e-15)


def test_a_diverged_member_has_infinite_residuals(force):
    ref = boucwen.simulate(TRUE, force, DT)
    blow_up = np.array([[0.1, 2.0, 0.15, -15.0, 66800.0]])  # m small, alpha + beta < 0
    res = summed_cost(boucwen.MODEL, [force], [ref], DT).residuals(np.vstack([TRUE, blow_up]))
    assert np.all(np.isfinite(res[0])) and np.all(res[1] == np.inf)


def counting(residuals):
    calls = []

    def wrapped(pop):
        calls.append(pop.shape[0])
        return residuals(pop)

    return wrapped, calls


def test_polish_recovers_the_truth_from_a_nearby_start(force, box):
    ref = boucwen.simulate(TRUE, force, DT)
    residuals, calls = counting(summed_cost(boucwen.MODEL, [force], [ref], DT).residuals)
    start = TRUE * np.array([1.05, 0.9, 1.1, 0.8, 1.07])
    cost = lambda pop: boucwen.cost(pop, force, ref, DT)  # noqa: E731
    out = polish(residuals, start, *box, cost=cost)
    assert_allclose(out.x, TRUE, rtol=1e-7)
    assert out.cost < 1e-12 < float(cost(start))
    assert out.cost == float(cost(out.x))  # measured with DE's own cost
    assert out.status in (1, 2, 3, 4)
    # every member simulated is counted: residual calls, Jacobians (5 members, one call each), the
    # final cost
    assert out.n_evals == sum(calls) + 1
    assert any(c == 5 for c in calls) and max(calls) <= 6
    assert out.wall_time > 0


def test_polish_stays_in_the_box_and_starts_inside_it(force, box):
    ref = boucwen.simulate(TRUE, force, DT)
    residuals = summed_cost(boucwen.MODEL, [force], [ref], DT).residuals
    lower, upper = box[0].copy(), box[1].copy()
    upper[1] = 15.0  # the true c = 20 lies above the box
    start = TRUE.copy()
    start[1] = 30.0  # outside: clipped to 15 before the first evaluation
    seen = []
    out = polish(lambda p: seen.append(p.copy()) or residuals(p), start, lower, upper, max_nfev=30)
    assert seen[0][0, 1] == 15.0
    assert np.all(out.x >= lower) and np.all(out.x <= upper)
    assert out.x[1] == pytest.approx(15.0, rel=1e-6)  # pressed against the bound it cannot pass
    assert float(penalty(out.x, lower, upper)) == 0.0


def test_polish_from_a_diverged_start_does_nothing(force, box):
    ref = boucwen.simulate(TRUE, force, DT)
    residuals = summed_cost(boucwen.MODEL, [force], [ref], DT).residuals
    start = np.array([0.1, 2.0, 0.15, -15.0, 66800.0])
    out = polish(residuals, start, *box)
    assert out.status == STATUS_NOT_FINITE and out.cost == np.inf and out.n_evals == 1
    assert_array_equal(out.x, start)
    with pytest.raises(ValueError, match="max_nfev"):
        polish(residuals, start, *box, max_nfev=0)


def test_the_rule_of_the_final_estimate():
    assert_array_equal(polish_accepted([1.0, 1.0, 1.0, np.inf], [0.5, 1.0, np.nan, 3.0]), [1, 0, 0, 1])


def test_run_one_stores_the_refinement_and_describes_the_final_estimate(tmp_path):
    app = compose_app(
        ["data.n_samples=300", "de.generations=8", "de.pop_size=10", "de.polish=true"], tmp_path
    )
    spec = plan(app)[0].specs[0]  # the run of `python -m pipeline`
    assert spec.de.polish
    ds = run_one(spec).isel(run=0)
    model = get_model(spec.model)
    polished = ds.polish_params.values
    de_best = ds.best_params.isel(generation=-1).values
    # the stored cost recomputes from the stored record and vector, with DE's cost
    cost = summed_cost(model, [ds.input.values], [ds.reference.values], spec.data.dt)
    assert float(ds.polish_cost) == float(cost(polished[None])[0])
    assert float(ds.polish_cost) < float(ds.best_cost[-1])  # 8 generations leave plenty to refine
    assert float(ds.polish_n_evals) > 5 and float(ds.polish_wall_time) > 0
    assert float(ds.polish_status) in (0, 1, 2, 3, 4)
    # mse_clean describes the refined vector, not DE's best
    clean = float(model.cost(polished, ds.input.values, ds.clean.values, spec.data.dt))
    assert float(ds.mse_clean) == clean
    assert clean != float(model.cost(de_best, ds.input.values, ds.clean.values, spec.data.dt))
    # without the refinement: an empty record and DE's best as the estimate
    plain = run_one(replace(spec, de=replace(spec.de, polish=False))).isel(run=0)
    assert np.isnan(float(plain.polish_cost)) and np.all(np.isnan(plain.polish_params.values))
    assert_array_equal(plain.best_params.values, ds.best_params.values)  # DE itself is unchanged
    de_clean = model.cost(de_best, ds.input.values, ds.clean.values, spec.data.dt)
    assert float(plain.mse_clean) == float(de_clean)


def test_refined_sweep_store_and_table_recompute(tmp_path):
    overrides = [
        "+sweep=noise",
        "cluster=sync",
        "sweep.seeds=2",
        "de.generations=5",
        "de.pop_size=8",
        "data.n_samples=200",
        "sweep.studies.noise.levels=[0,10]",
        "de.polish=true",
        "de.polish_max_nfev=20",
    ]
    run(compose_app(overrides, tmp_path), progress=False)
    ds = open_results(tmp_path)
    model = get_model(ds.attrs["model"])
    dt = float(ds.attrs["dt"])
    fin = final_estimate(ds)
    for i in range(ds.sizes["run"]):
        r = ds.isel(run=i).load()
        cost = summed_cost(model, [r.input.values], [r.reference.values], dt)
        assert float(r.polish_cost) == float(cost(r.polish_params.values[None])[0])
        final = r.polish_params if float(r.polish_cost) < float(r.best_cost[-1]) else r.best_params[-1]
        assert_array_equal(fin.final_params.values[i], final.values)
        mse_clean = float(model.cost(final.values, r.input.values, r.clean.values, dt))
        assert float(r.mse_clean) == mse_clean
    assert fin.polished.values.any()
    table = polish_table(ds)
    assert list(table.index) == [0.0, 10.0]  # per NSR; study and noise kind are the same throughout
    for nsr, row in table.iterrows():
        at = (ds.nsr == nsr).values
        assert row.runs == at.sum()
        assert row.evals_total == np.median(ds.n_evals.values[at] + ds.polish_n_evals.values[at])
        assert row.evals_de == np.median(ds.n_evals.values[at])
        assert row.mse_final_best == fin.final_cost.values[at].min()
        assert row.mse_de_best == ds.best_cost.values[at, -1].min()
        assert row.wall_total_s == np.median(ds.wall_time.values[at])
        assert row.mse_final_median <= row.mse_de_median


def test_the_report_writes_the_polish_table_of_fits_per_fit(tmp_path_factory):
    # a store of fits has an `experiment` dimension: the table groups its runs by fit
    folder = tiny_store("polish_fits", tmp_path_factory)
    ds = open_results(folder)
    written = write_tables(ds, folder)
    assert written["polish"] == folder / "tables" / "polish.md"
    table = pd.read_csv(folder / "tables" / "polish.csv", index_col="fit")
    fits = ["all", "without_low", "without_mid", "without_high"]
    assert list(table.index) == fits
    assert "de.polish" in written["polish"].read_text()
    raw = ds.load()
    de_cost = raw.final_costs.values.min(axis=1)  # DE's best, from the stored population
    final = np.minimum(de_cost, raw.polish_cost.values)
    for fit in fits:
        at = raw.fit.values == fit
        row = table.loc[fit]
        assert row.runs == at.sum() == 2
        assert row.polished_share == np.mean(raw.polish_cost.values[at] < de_cost[at])
        assert row.evals_de == np.median(raw.n_evals.values[at])
        assert row.evals_total == np.median(raw.n_evals.values[at] + raw.polish_n_evals.values[at])
        assert row.wall_total_s == pytest.approx(np.median(raw.wall_time.values[at]), rel=1e-15)
        wall_de = raw.wall_time.values[at] - raw.polish_wall_time.values[at]
        assert row.wall_de_s == pytest.approx(np.median(wall_de), rel=1e-15)
        assert row.mse_de_best == pytest.approx(de_cost[at].min(), rel=1e-15)
        assert row.mse_final_best == pytest.approx(final[at].min(), rel=1e-15)
        assert row.mse_de_median == pytest.approx(np.median(de_cost[at]), rel=1e-15)
        assert row.mse_final_median == pytest.approx(np.median(final[at]), rel=1e-15)
        assert row.mse_final_best < row.mse_de_best  # 6 generations of DE leave plenty to refine
    # one group of runs: its constant study, NSR... columns dropped, named by its fit
    one = polish_table(ds.isel(run=np.flatnonzero(ds.fit.values == "all")))
    assert list(one.index) == ["all"] and one.index.name == "fit"
    assert one.loc["all", "evals_total"] == table.loc["all", "evals_total"]


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("de.polish=1", r"de.polish=1 is not a boolean \(true or false\)"),
        ("de.polish=yes", r"de.polish='yes' is not a boolean \(true or false\)"),
        ("de.penalty=0", r"de.penalty=0 is not a boolean \(true or false\)"),
        ("de.polish_max_nfev=0", "de.polish_max_nfev must be >= 1; got 0"),
        ("de.polish_max_nfev=true", "de.polish_max_nfev=True is not an integer"),
    ],
)
def test_bad_polish_settings_are_refused(tmp_path, override, message):
    with pytest.raises(ConfigError, match=message):
        compose_app([override], tmp_path)
