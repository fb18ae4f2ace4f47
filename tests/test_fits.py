"""Fits of a measured dataset: summed multi-experiment cost, leave-one-out, two-step warm start."""

from pathlib import Path

import numpy as np
import pytest

from pipeline.config import ConfigError
from pipeline.data import load, make_dataset, save
from pipeline.models import get_model
from pipeline.results import final_estimate, open_results
from pipeline.signals import gaussian_force
from pipeline.sweep import run

from .test_sweep import app_for

TRUE = np.array([1.0, 20.0, 6680.0])
SMALL = ["sweep.seeds=2", "de.generations=25", "de.pop_size=10", "cluster=sync"]


@pytest.fixture(scope="module")
def three_levels(tmp_path_factory) -> Path:
    """A linear oscillator at three force levels, 300 samples each, with 1 % output noise."""
    rng = np.random.default_rng(7)
    model = get_model("linear")
    inputs, outputs = {}, {}
    for label, rms in (("low", 2.0), ("mid", 8.0), ("high", 30.0)):
        u = gaussian_force(300, rms, rng)
        y = model.simulate(TRUE, u, 0.004)
        inputs[label], outputs[label] = u, y + 0.01 * y.std() * rng.standard_normal(y.size)
    path = tmp_path_factory.mktemp("data") / "three.nc"
    save(make_dataset(inputs, outputs, fs=250.0, input_kind="force", output_kind="displacement"), path)
    return path


def test_identify_stores_the_cross_mse_matrix_and_leave_one_out(three_levels, tmp_path):
    app = app_for(["+sweep=identify", f"data.path={three_levels}", "model=linear", *SMALL], tmp_path)
    ds = open_results(run(app, progress=False)).load()
    fits = sorted({k.split("/")[1] for k in ds.run.values})
    assert fits == ["all", "without_high", "without_low", "without_mid"]
    np.testing.assert_array_equal(ds.fitted_on.sel(run="identify/without_mid/seed=0000").values, "low+high")
    model = get_model("linear")
    final = final_estimate(ds)
    assert final.polished.values.any()  # identify refines DE's best (de.polish=true)
    for key in ds.run.values:
        r = ds.sel(run=key)
        best = final.final_params.sel(run=key).values
        trained = str(r.fitted_on.values).split("+")
        summed = 0.0
        for e in ds.experiment.values:
            u, y = ds.data_input.sel(experiment=e).values, ds.data_output.sel(experiment=e).values
            mse = float(model.cost(best, u, y, 0.004))
            np.testing.assert_allclose(float(r.mse.sel(experiment=e)), mse, rtol=1e-10)
            summed += mse if e in trained else 0.0
        # the fitted cost is the MSE summed over the fitted experiments (inside the box: no penalty)
        np.testing.assert_allclose(float(final.final_cost.sel(run=key)), summed, rtol=1e-10)


def test_two_step_starts_from_the_stored_final_population(tmp_path):
    app = app_for(["+sweep=experimental", *SMALL, "sweep.studies.linear.seeds=2"], tmp_path)
    ds = open_results(run(app, progress=False)).load()
    for seed in range(2):
        first = ds.sel(run=f"boucwen/low/seed={seed:04d}")
        second = ds.sel(run=f"boucwen/two_step/seed={seed:04d}")
        assert str(second.init_from.values) == f"boucwen/low/seed={seed:04d}"
        assert int(second.stage) == int(first.stage) + 1
        np.testing.assert_array_equal(
            second.population.isel(generation=0).values, first.final_population.values
        )
    # linear runs have no Bouc-Wen parameters: NaN there, finite in their own
    lin = ds.sel(run="linear/low/seed=0000").best_params.isel(generation=-1)
    assert np.all(np.isfinite(lin.sel(param=["P1", "P2", "P3"]))) and np.all(
        np.isnan(lin.sel(param=["P4", "P5", "P6"]))
    )


def test_model_that_does_not_fit_the_data_is_refused(three_levels, tmp_path):
    app = app_for(["+sweep=identify", f"data.path={three_levels}", "model=valve_linear", *SMALL], tmp_path)
    with pytest.raises(
        ConfigError, match=r"input_kind='base_acceleration' but the dataset has input_kind='force'"
    ):
        run(app, progress=False)
    assert not (tmp_path / "results.zarr").exists()


def test_fit_on_an_unknown_experiment_is_refused(three_levels, tmp_path):
    fits = "sweep.studies.identify.fits=[{name: x, experiments: [low, nope]}]"
    overrides = ["+sweep=identify", f"data.path={three_levels}", "model=linear", fits, *SMALL]
    with pytest.raises(ConfigError, match=r"names experiments \['nope'\]"):
        run(app_for(overrides, tmp_path), progress=False)
    assert not (tmp_path / "results.zarr").exists()


def test_a_fixed_parameter_is_stored_with_its_value_as_its_box(three_levels, tmp_path):
    """Nothing was searched for it, so its stored box is its value (and no table flags it on an edge);
    the free ones keep their box."""
    app = app_for(
        ["+sweep=identify", f"data.path={three_levels}", "model=linear", "model.params.m.free=false", *SMALL],
        tmp_path,
    )
    ds = open_results(run(app, progress=False)).load()
    m = app.model.param_names.index("m")
    lo, hi = ds.lower.values, ds.upper.values
    np.testing.assert_array_equal(lo[:, m], app.model.reference[m])
    np.testing.assert_array_equal(hi[:, m], app.model.reference[m])
    free = [i for i in range(len(app.model.param_names)) if i != m]
    assert np.all(hi[:, free] > lo[:, free])  # searched: a box (here the data's)


def test_a_dataset_declares_its_input_hold_and_the_command_line_wins(three_levels, tmp_path):
    """``data.input_hold=auto`` (a file's default) fits with the hold the dataset declares; the
    stored MSEs are those of that hold, and an explicit hold on the command line wins."""
    declared = load(three_levels)
    declared.attrs["input_hold"] = "linear"
    path = save(declared, tmp_path / "declared.nc")
    model = get_model("linear")
    for extra, hold in (([], "linear"), (["data.input_hold=zoh"], "zoh")):
        out = tmp_path / (hold + "_run")
        app = app_for(["+sweep=identify", f"data.path={path}", "model=linear", *SMALL, *extra], out)
        ds = open_results(run(app, progress=False)).load()
        assert ds.attrs["input_hold"] == hold
        r = ds.sel(run="identify/all/seed=0000")
        best = final_estimate(ds).final_params.sel(run="identify/all/seed=0000").values
        u, y = ds.data_input.sel(experiment="mid").values, ds.data_output.sel(experiment="mid").values
        mse = float(model.cost(best, u, y, 0.004, hold=hold))
        np.testing.assert_allclose(float(r.mse.sel(experiment="mid")), mse, rtol=1e-10)
    other = float(model.cost(best, u, y, 0.004, hold="linear"))
    assert abs(other - mse) > 1e-6 * mse  # the two holds give different figures: the check can fail
