"""Every table builder against numbers recomputed from the store: the stored records re-simulated
with the stored estimates, and the statistics redone with plain numpy on the raw Zarr arrays."""

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from pipeline.models import get_model
from pipeline.results import open_results
from pipeline.tables import (
    EDGE_TOL,
    build_tables,
    de_settings_table,
    markdown,
    terminal_view,
    write_table,
)

from .tiny_stores import tiny_store


def raw(folder) -> xr.Dataset:
    """The store's done runs as plain arrays, read without the package's readers."""
    ds = xr.open_zarr(folder / "results.zarr", consolidated=False).load()
    return ds.isel(run=np.flatnonzero(ds.status.values == "done"))


def best_of(ds: xr.Dataset, at: np.ndarray) -> int:
    """The run among ``at`` with the lowest final best cost (DE's best of the last generation)."""
    return int(at[np.argmin(ds.best_cost.values[at, -1])])


@pytest.fixture(scope="module")
def noise(tmp_path_factory):
    folder = tiny_store("noise", tmp_path_factory)
    return raw(folder), build_tables(open_results(folder))


def test_table4_is_the_lowest_cost_run_per_level_with_its_mse_recomputed(noise):
    ds, tables = noise
    table = tables["noise_output"]
    model = get_model("boucwen")
    dt, names = float(ds.attrs["dt"]), [str(p) for p in ds.param.values]
    assert list(table.index) == [1.0, 10.0, 100.0]
    for nsr, row in table.iterrows():
        at = np.flatnonzero(ds.nsr.values == nsr)
        i = best_of(ds, at)
        est = ds.best_params.values[i, -1]
        assert row.runs == at.size == 20 and row.diverged == 0
        np.testing.assert_array_equal(row[names].to_numpy(float), est)
        assert row.mse_noisy == ds.best_cost.values[i, -1]
        # the clean MSE re-simulated from the stored input and noise-free record: a runner that stops
        # writing mse_clean (NaN in the store) or writes another run's fails here
        u, clean = ds.input.values[i], ds.clean.values[i]
        expected = 100 * np.mean((clean - model.simulate(est, u, dt)) ** 2) / np.var(clean)
        np.testing.assert_allclose(row.mse_clean, expected, rtol=1e-9)
        # so does the noisy one, where no penalty applies (inside the box)
        lo, hi = ds.lower.values[i], ds.upper.values[i]
        if np.all((est >= lo) & (est <= hi)):
            ref = ds.reference.values[i]
            noisy = 100 * np.mean((ref - model.simulate(est, u, dt)) ** 2) / np.var(ref)
            np.testing.assert_allclose(row.mse_noisy, noisy, rtol=1e-9)
        r = nsr / 100
        np.testing.assert_allclose(row.floor, 100 * r * r / (1 + r * r))
        np.testing.assert_allclose(row.mse_over_floor, row.mse_noisy / row.floor)
        truth = ds.true_params.values[i]
        spread = ds.best_params.values[at, -1].std(axis=0, ddof=1)
        for j, p in enumerate(names):
            np.testing.assert_allclose(row[f"err_{p}_%"], 100 * (est[j] - truth[j]) / abs(truth[j]))
            np.testing.assert_allclose(row[f"std_{p}"], spread[j], rtol=1e-12)
        edge = [
            p
            for j, p in enumerate(names)
            if min(est[j] - lo[j], hi[j] - est[j]) <= EDGE_TOL * (hi[j] - lo[j])
        ]
        assert [f.split(" (")[0] for f in row.on_edge.split(", ") if f] == edge
        assert row.m_paper == {1.0: 0.99, 10.0: 0.99, 100.0: 0.98}[nsr]
    assert "lowest-cost run of the 20 seeds" in table.attrs["note"]


def test_crb_ratios_are_the_seed_spread_over_an_independent_bound(noise):
    ds, tables = noise
    crb = tables["noise_crb"]
    model = get_model("boucwen")
    dt, names = float(ds.attrs["dt"]), [str(p) for p in ds.param.values]
    i0 = 0
    truth, u = ds.true_params.values[i0], ds.input.values[i0]
    # forward differences with their own step, not the package's central ones
    base = model.simulate(truth, u, dt)
    steps = 1e-5 * np.abs(truth)
    S = np.stack(
        [(model.simulate(truth + h * e, u, dt) - base) / h for h, e in zip(steps, np.eye(5), strict=True)],
        axis=1,
    )
    unit = np.sqrt(np.diag(np.linalg.inv(S.T @ S)))
    for nsr, row in crb.iterrows():
        at = np.flatnonzero(ds.nsr.values == nsr)
        sigma = nsr / 100 * ds.clean.values[at].std(axis=1)
        bound = unit * np.sqrt(np.mean(sigma**2))
        spread = ds.best_params.values[at, -1].std(axis=0, ddof=1)
        for j, p in enumerate(names):
            np.testing.assert_allclose(row[f"{p}_crb_std"], bound[j], rtol=2e-3)
            np.testing.assert_allclose(row[f"{p}_spread"], spread[j], rtol=1e-12)
            np.testing.assert_allclose(row[f"{p}_ratio"], spread[j] / bound[j], rtol=2e-3)


def test_ranges_tables_recompute_per_stage(tmp_path_factory):
    folder = tiny_store("ranges", tmp_path_factory)
    ds = raw(folder)
    table = build_tables(open_results(folder))["ranges_tables_1_3"]
    names = [str(p) for p in ds.param.values]
    assert sorted(set(table.index.get_level_values("stage"))) == [1, 2, 3]
    for stage in (1, 2, 3):
        at = np.flatnonzero(ds.stage.values == stage)
        i = best_of(ds, at)
        est = ds.best_params.values[at, -1]
        mean, std = est.mean(axis=0), est.std(axis=0, ddof=1)
        for j, p in enumerate(names):
            row = table.loc[(stage, p)]
            assert row.lmse == ds.best_params.values[i, -1, j]
            np.testing.assert_allclose([row["mean"], row["std"]], [mean[j], std[j]], rtol=1e-12)
            np.testing.assert_allclose(
                [row.reduced_lower, row.reduced_upper], [mean[j] - std[j], mean[j] + std[j]]
            )
            assert row.reference_inside == (
                mean[j] - std[j] <= ds.true_params.values[i, j] <= mean[j] + std[j]
            )
            assert (row.search_lower, row.search_upper) == (ds.lower.values[i, j], ds.upper.values[i, j])
            assert row.best_mse == ds.best_cost.values[i, -1] and row.runs == at.size == 4
    # the Markdown index is plain columns, not ("1", "m") tuples
    md = markdown(table)
    assert "(1, 'm')" not in md and md.splitlines()[0].split("|")[1:3] == ["   stage ", " param   "]


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def test_fits_table_mse_fit_and_rmse_recomputed_from_the_stored_data(tmp_path_factory):
    folder = tiny_store("identify", tmp_path_factory)
    ds = raw(folder)
    table = build_tables(open_results(folder))["identify_fits"]
    model = get_model("linear")
    dt = float(ds.attrs["dt"])
    fits = np.array([k.split("/")[1] for k in ds.run_key.values])
    assert list(table.index) == ["all", "without_low", "without_mid", "without_high"]
    # identify polishes DE's best: a run's estimate is the refined vector where it lowered the cost
    de_cost = ds.best_cost.values[:, -1]
    polished = ds.polish_cost.values < de_cost
    assert polished.any()
    final_cost = np.where(polished, ds.polish_cost.values, de_cost)
    final_params = np.where(polished[:, None], ds.polish_params.values, ds.best_params.values[:, -1])
    for fit, row in table.iterrows():
        at = np.flatnonzero(fits == fit)
        i = int(at[np.argmin(final_cost[at])])
        est = final_params[i]
        assert row.fitted_on == ds.fitted_on.values[i] and row.seeds == 2 and row.best_cost == final_cost[i]
        np.testing.assert_array_equal(row[["m", "c", "k"]].to_numpy(float), est)
        for e in ds.experiment.values:
            u, y = ds.data_input.sel(experiment=e).values, ds.data_output.sel(experiment=e).values
            resid = y - model.simulate(est, u, dt)
            np.testing.assert_allclose(row[f"mse_{e}"], 100 * np.mean(resid**2) / np.var(y), rtol=1e-9)
            np.testing.assert_allclose(
                row[f"fit%_{e}"], 100 * (1 - np.linalg.norm(resid) / np.linalg.norm(y - y.mean())), rtol=1e-9
            )
            np.testing.assert_allclose(row[f"rmse_{e}"], rms(resid), rtol=1e-9)
            spread = ds.mse.sel(experiment=e).values[fits == fit].std(ddof=1)
            np.testing.assert_allclose(row[f"std_mse_{e}"], spread, rtol=1e-12)


def test_table5_and_two_step_from_the_experimental_store(tmp_path_factory):
    folder = tiny_store("experimental", tmp_path_factory)
    ds = raw(folder)
    tables = build_tables(open_results(folder))
    dt = float(ds.attrs["dt"])
    data = {
        e: (ds.data_input.sel(experiment=e).values, ds.data_output.sel(experiment=e).values)
        for e in ("low", "high")
    }

    def mse_of(run: int, e: str) -> float:
        model = get_model(str(ds.model.values[run]))
        est = ds.best_params.isel(run=run, generation=-1).sel(param=list(model.param_names)).values
        u, y = data[e]
        return 100 * np.mean((y - model.simulate(est, u, dt)) ** 2) / np.var(y)

    best = {}
    for key in ("linear/low", "linear/high", "boucwen/low", "boucwen/two_step", "boucwen/joint"):
        best[key] = best_of(ds, np.flatnonzero([k.startswith(key + "/") for k in ds.run_key.values]))
    t5 = tables["table5"]
    for fit, other in (("low", "high"), ("high", "low")):
        i = best[f"linear/{fit}"]
        own, cross = mse_of(i, fit), mse_of(i, other)
        np.testing.assert_allclose(
            t5.loc[fit, ["mse_own", "mse_cross"]].to_numpy(float), [own, cross], rtol=1e-9
        )
        np.testing.assert_allclose(t5.loc[fit, "cross_over_own"], cross / own, rtol=1e-9)
        assert t5.loc[fit, "P2"] == ds.best_params.isel(run=i, generation=-1).sel(param="P2")
    two = tables["two_step"]
    worse_linear = max(mse_of(best["linear/low"], "high"), mse_of(best["linear/high"], "low"))
    np.testing.assert_allclose(two.loc["linear (worse cross MSE)", "worse_mse"], worse_linear, rtol=1e-9)
    for fit in ("low", "two_step", "joint"):
        i = best[f"boucwen/{fit}"]
        worse = max(mse_of(i, "low"), mse_of(i, "high"))
        np.testing.assert_allclose(two.loc[f"boucwen {fit}", "worse_mse"], worse, rtol=1e-9)
        np.testing.assert_allclose(
            two.loc[f"boucwen {fit}", "cut_%"], 100 * (worse_linear - worse) / worse_linear, rtol=1e-9
        )


def test_de_settings_table_recounts_successes_and_evaluations(tmp_path_factory):
    folder = tiny_store("de_settings", tmp_path_factory)
    ds = raw(folder)
    target = float(np.median(ds.best_cost.values[:, -1]))  # about half the runs succeed
    table = de_settings_table(open_results(folder), "de_settings", target=target)
    assert len(table) == 13 and 0 < table.success_rate.mean() < 1
    for setting, row in table.iterrows():
        at = np.flatnonzero(ds.de_setting.values == setting)
        hist = ds.best_cost.values[at]
        evals = [
            int(ds.de_pop_size.values[a]) * (int(np.flatnonzero(h < target)[0]) + 1)
            for a, h in zip(at, hist, strict=True)
            if (h < target).any()
        ]
        assert row.seeds == at.size == 2
        assert row.success_rate == len(evals) / at.size
        if evals:
            assert (row.evals_to_target_median, row.evals_to_target_max) == (np.median(evals), max(evals))
        else:
            assert np.isnan(row.evals_to_target_median)
        assert row.final_mse_median == np.median(hist[:, -1])
        assert (row.strategy, row.F, row.pop_size) == (
            ds.de_strategy.values[at[0]],
            ds.de_F.values[at[0]],
            ds.de_pop_size.values[at[0]],
        )


def test_diverged_runs_are_counted_named_and_left_out(tmp_path_factory):
    ds = open_results(tiny_store("noise", tmp_path_factory)).load()
    at = np.flatnonzero(ds.nsr.values == 10.0)
    winner = best_of(ds, at)
    # the level's winner diverges instead: its costs are gone, its status says so
    ds["final_costs"][winner] = np.inf
    ds["best_cost"][winner] = np.inf
    status = ds.status.values.astype("<U16")
    status[winner] = "diverged"
    ds = ds.assign_coords(status=("run", status))
    table = build_tables(ds)["noise_output"]
    row = table.loc[10.0]
    rest = np.setdiff1d(at, [winner])
    runner_up = best_of(ds, rest)
    assert row.diverged == 1 and row.runs == at.size
    assert row.mse_noisy == ds.best_cost.values[runner_up, -1]
    np.testing.assert_allclose(row.std_m, ds.best_params.values[rest, -1, 0].std(ddof=1), rtol=1e-12)
    assert str(ds.run_key.values[winner]) in table.attrs["note"] and "Diverged runs (1" in table.attrs["note"]
    assert table.loc[1.0, "diverged"] == 0


def test_an_estimate_on_the_box_is_flagged(tmp_path_factory):
    ds = open_results(tiny_store("noise", tmp_path_factory)).load()
    at = np.flatnonzero(ds.nsr.values == 100.0)
    i = best_of(ds, at)
    j = list(ds.param.values).index("beta")
    upper = float(ds.upper.values[i, j])
    ds["final_population"][i, :, j] = upper  # every member on the upper edge, -0.15 as in the paper
    ds["final_population"][i, :, 0] = 1.0  # and m well inside
    row = build_tables(ds)["noise_output"].loc[100.0]
    assert row.beta == upper and "beta (upper)" in row.on_edge and "m (" not in row.on_edge


def test_files_hold_the_full_table_and_the_terminal_a_compact_one(tmp_path_factory, tmp_path):
    tables = build_tables(open_results(tiny_store("noise", tmp_path_factory)))
    table = tables["noise_output"]
    assert table.shape[1] >= 25
    md = write_table(table, tmp_path, "noise_output")
    assert (tmp_path / "noise_output.md").read_text() == md and table.attrs["note"] in md
    csv = pd.read_csv(tmp_path / "noise_output.csv", index_col=0)
    assert list(csv.columns) == list(table.columns)
    view = terminal_view(table, "noise_output")
    header = view.splitlines()[1].split()
    assert len(header) <= 12 and max(len(line) for line in view.splitlines()) <= 130
    assert "mse_clean" in header and "on_edge" in header and "std_m" not in header
    assert "more columns in tables/noise_output.md" in view


class Computes:
    """Counts the dask graphs computed while it is active."""

    def __enter__(self):
        from dask.callbacks import Callback

        self.n = 0
        outer = self

        class Count(Callback):
            def _start(self, dsk):
                outer.n += 1

        self._cb = Count()
        self._cb.__enter__()
        return self

    def __exit__(self, *exc):
        self._cb.__exit__(*exc)


@pytest.mark.parametrize("kind", ["noise", "identify"])
def test_tables_read_the_lazy_store_a_bounded_number_of_times(kind, tmp_path_factory):
    ds = open_results(tiny_store(kind, tmp_path_factory))
    copy = ds.assign_coords(run=[f"{k}/copy" for k in ds.run.values])
    doubled = xr.concat([ds, copy], dim="run", data_vars="minimal", coords="minimal", compat="override")
    with Computes() as once:
        build_tables(ds)
    with Computes() as twice:
        build_tables(doubled)
    # reads per variable, not per run or per table row: twice the runs, the same number of reads
    assert twice.n == once.n < 20


def test_tables_take_the_refined_estimate_and_compare_it_with_de_alone(tmp_path_factory):
    folder = tiny_store("polish", tmp_path_factory)
    ds = raw(folder)
    tables = build_tables(open_results(folder))
    polish = tables["polish"]
    assert "de.polish" in polish.attrs["note"] and (polish.mse_final_best <= polish.mse_de_best).all()
    table = tables["noise_output"]
    names = [str(p) for p in ds.param.values]
    for nsr, row in table.iterrows():
        at = np.flatnonzero(ds.nsr.values == nsr)
        de_cost = ds.final_costs.values[at].min(axis=1)
        final = np.where(ds.polish_cost.values[at] < de_cost, ds.polish_cost.values[at], de_cost)
        i = at[np.argmin(final)]
        refined = ds.polish_cost.values[i] < ds.final_costs.values[i].min()
        est = ds.polish_params.values[i] if refined else ds.best_params.values[i, -1]
        np.testing.assert_array_equal(row[names].to_numpy(float), est)
        assert row.mse_noisy == final.min()


def test_on_edge_flags_searched_parameters_only():
    """A fixed parameter is stored with its value as its box (runner): never flagged; a searched one
    on or beyond its box is."""
    from pipeline.tables import on_edge

    names = ["k", "A", "beta"]
    s = xr.Dataset(
        {
            "estimate": (("run", "param"), [[1.0, 0.0, -0.2]]),
            "lower": (("run", "param"), [[1.0, 0.0, -3.0]]),
            "upper": (("run", "param"), [[3.0, 0.0, -0.15]]),
        },
        coords={"param": names},
    )
    assert on_edge(s, 0, names) == "k (lower)"
    s["estimate"][0, 2] = -0.1
    assert on_edge(s, 0, names) == "k (lower), beta (above upper)"


def test_on_edge_measures_a_log_scaled_parameter_in_decades():
    """On a log box [1, 1e7] an estimate of 1e3 is three decades inside (linearly it would be within
    0.1 % of the width of the lower bound); 1.01 is on the lower edge, 9.999e6 on the upper one."""
    from pipeline.tables import on_edge

    names = ["beta", "gamma", "k"]
    s = xr.Dataset(
        {
            "estimate": (("run", "param"), [[1.0e3, 1.01, 1.0e3]]),
            "lower": (("run", "param"), [[1.0, 1.0, 1.0]]),
            "upper": (("run", "param"), [[1.0e7, 1.0e7, 1.0e7]]),
            "log_search": (("run", "param"), [[1.0, 1.0, 0.0]]),
        },
        coords={"param": names},
    )
    assert on_edge(s, 0, names) == "gamma (lower), k (lower)"
    s["estimate"][0, 0] = 9.999e6
    assert on_edge(s, 0, names) == "beta (upper), gamma (lower), k (lower)"


def test_the_fits_note_says_which_scores_are_steady_state_and_the_warm_up(tmp_path_factory):
    from pipeline.tables import fits_table

    ds = open_results(tiny_store("identify", tmp_path_factory))
    study = str(ds.study.values[0])
    assert "steady" not in fits_table(ds, study).attrs["note"]
    ds.attrs.update(periodic_experiments='["high"]', periods=3, warmup=50)
    note = fits_table(ds, study).attrs["note"]
    assert "high: one period of a periodic steady state, simulated over 3 periods" in note
    assert "The first 50 samples of every record are a warm-up" in note
