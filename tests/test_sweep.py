"""Sweeps end to end on tiny problems: config composition, the store, resume, executors."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline.config import ConfigError, compose_app
from pipeline.models import get_model
from pipeline.objective import penalty
from pipeline.results import open_results
from pipeline.schema import STATUS_DONE
from pipeline.store import StoreError
from pipeline.sweep import reduced_range, run

REPO = Path(__file__).resolve().parents[1]
TINY = [
    "sweep.seeds=2",
    "de.generations=6",
    "de.pop_size=8",
    "data.n_samples=200",
    "sweep.studies.noise.levels=[0,10,50]",
]


def app_for(overrides, out: Path):
    return compose_app(overrides, out)


def comparable(path: Path) -> xr.Dataset:
    """A store's content without the fields that measure time."""
    ds = xr.open_zarr(path, consolidated=False).drop_vars("wall_time").load()
    return ds.drop_attrs()


def test_config_composes_every_sweep(tmp_path):
    for name in ("noise", "equation_noise", "ranges", "paper"):
        app = app_for([f"+sweep={name}"], tmp_path)
        assert app.sweep.name == name
        assert app.model.param_names == ("m", "c", "alpha", "beta", "A")
    paper = app_for(["+sweep=paper"], tmp_path)
    studies = {s.name: s for s in paper.sweep.studies}
    assert set(studies) == {"noise", "equation_noise", "ranges"}
    assert studies["noise"].seeds == 20 and studies["ranges"].seeds == 100
    # the ranges study runs with the paper-like DE unless DE is set on the command line
    assert (studies["ranges"].de.F, studies["ranges"].de.CR) == (0.9, 0.5)
    assert (studies["noise"].de.F, studies["noise"].de.CR) == (0.5, 0.9)
    forced = {s.name: s for s in app_for(["+sweep=paper", "de.F=0.7"], tmp_path).sweep.studies}
    assert forced["ranges"].de.F == 0.7
    seeded = app_for(["+sweep=paper", "sweep.seeds=3"], tmp_path)
    assert all(s.seeds == 3 for s in seeded.sweep.studies)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("model.params.m.lower=20", "model.params.m"),
        ("de.pop_size=3", "de.pop_size=3"),
        ("de.CR=1.5", "de.CR"),
        ("sweep.studies.noise.levels=[-1]", "NSR must be >= 0; got -1"),
        ("cluster.kind=moon", "cluster.kind='moon'"),
        ("data.path=/nonexistent/file.nc", "/nonexistent/file.nc"),
    ],
)
def test_bad_config_is_refused_naming_the_value(tmp_path, override, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace(".", r"\.")):
        app_for(["+sweep=noise", override], tmp_path)


def test_every_stored_best_cost_recomputes_from_stored_data(tmp_path):
    app = app_for(["+sweep=noise", "cluster=sync", *TINY], tmp_path)
    run(app, progress=False)
    ds = open_results(tmp_path)
    assert ds.sizes["run"] == 6
    model = get_model(ds.attrs["model"])
    dt, substeps = float(ds.attrs["dt"]), int(ds.attrs["substeps"])
    for i in range(ds.sizes["run"]):
        r = ds.isel(run=i).load()
        for g in (0, r.sizes["generation"] - 1):
            best = r.best_params.isel(generation=g).values
            mse = model.cost(best, r.input.values, r.reference.values, dt, substeps=substeps)
            expected = float(mse) + float(penalty(best, r.lower.values, r.upper.values))
            np.testing.assert_allclose(float(r.best_cost.isel(generation=g)), expected, rtol=1e-10)
        # the stored best is the minimum of the stored final costs, and is member of the population
        assert float(r.best_cost[-1]) == float(r.final_costs.min())
        np.testing.assert_array_equal(r.population.isel(generation=-1).values, r.final_population.values)
        # every stored cost of every member, and the population's best per generation
        costs = r.costs.values
        for g in (0, r.sizes["generation"] - 1):
            pop = r.population.isel(generation=g).values
            own = model.cost(pop, r.input.values, r.reference.values, dt, substeps=substeps)
            np.testing.assert_allclose(
                costs[g], own + penalty(pop, r.lower.values, r.upper.values), rtol=1e-10
            )
        np.testing.assert_array_equal(r.best_cost.values, np.minimum.accumulate(costs.min(axis=1)))
        # the noise-free response is the true system's, and the clean MSE is the final best's against it
        truth = r.true_params.values
        np.testing.assert_allclose(r.clean.values, model.simulate(truth, r.input.values, dt), rtol=1e-12)
        final = r.best_params.isel(generation=-1).values
        clean_mse = float(model.cost(final, r.input.values, r.clean.values, dt, substeps=substeps))
        np.testing.assert_allclose(float(r.mse_clean), clean_mse, rtol=1e-10)


def test_store_is_the_same_on_sync_and_on_two_local_workers(tmp_path):
    a = app_for(["+sweep=noise", "cluster=sync", *TINY], tmp_path / "sync")
    b = app_for(["+sweep=noise", "cluster=local", "cluster.n_workers=2", *TINY], tmp_path / "local")
    xr.testing.assert_identical(comparable(run(a, progress=False)), comparable(run(b, progress=False)))


def test_rerun_computes_nothing_and_foreign_store_is_refused(tmp_path):
    app = app_for(["+sweep=noise", "cluster=sync", *TINY], tmp_path)
    path = run(app, progress=False)
    before = xr.open_zarr(path, consolidated=False).load()
    run(app, progress=False)  # everything done: nothing recomputed, wall_time untouched
    xr.testing.assert_identical(before, xr.open_zarr(path, consolidated=False).load())
    other = app_for(["+sweep=noise", "cluster=sync", *TINY, "sweep.seeds=3"], tmp_path)
    with pytest.raises(StoreError, match=r"sweep\.studies\.noise\.seeds = 2 there, 3 now"):
        run(other, progress=False)
    xr.testing.assert_identical(before, xr.open_zarr(path, consolidated=False).load())


def test_reduced_range_is_mean_plus_minus_std():
    best = np.array([[1.0, 10.0], [3.0, 10.0], [2.0, 10.0]])
    lo, hi = reduced_range(best, np.array([True, False]), np.array([0.0, 5.0]), np.array([9.0, 20.0]))
    np.testing.assert_allclose([lo[0], hi[0]], [1.0, 3.0])
    np.testing.assert_allclose([lo[1], hi[1]], [5.0, 20.0])  # a fixed parameter keeps its box


def test_ranges_stages_search_the_reduced_box(tmp_path):
    app = app_for(
        [
            "+sweep=ranges",
            "cluster=sync",
            "sweep.seeds=4",
            "de.generations=8",
            "de.pop_size=8",
            "data.n_samples=200",
        ],
        tmp_path,
    )
    ds = open_results(run(app, progress=False))
    for stage in (2, 3):
        prev = ds.isel(run=(ds.stage == stage - 1).values)
        cur = ds.isel(run=(ds.stage == stage).values)
        best = prev.best_params.isel(generation=-1).values
        np.testing.assert_allclose(cur.lower.values[0], best.mean(0) - best.std(0, ddof=1))
        np.testing.assert_allclose(cur.upper.values[0], best.mean(0) + best.std(0, ddof=1))


@pytest.mark.slow
def test_interrupted_sweep_resumes_to_the_same_store(tmp_path):
    args = [
        sys.executable,
        "-m",
        "pipeline",
        "+sweep=noise",
        "cluster=sync",
        "sweep.seeds=6",
        # runs of about 40 ms: the 43 left after the fifth is stored outlast the polling below, also
        # when the kernels load from the disk cache in no time
        "de.generations=1000",
        "de.pop_size=10",
        "data.n_samples=300",
    ]
    ref_dir, cut_dir = tmp_path / "whole", tmp_path / "cut"
    # the undisturbed reference runs beside the one that is killed (each is one process)
    whole = subprocess.Popen(
        [*args, f"hydra.run.dir={ref_dir}"], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    proc = subprocess.Popen(
        [*args, f"hydra.run.dir={cut_dir}"], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    store = cut_dir / "results.zarr"
    deadline = time.time() + 120
    n_done = 0
    while time.time() < deadline and proc.poll() is None:
        if store.exists():
            try:
                n_done = int((xr.open_zarr(store, consolidated=False).status.values == STATUS_DONE).sum())
            except Exception:  # the template may be mid-write
                n_done = 0
            if n_done >= 5:
                break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    status = xr.open_zarr(store, consolidated=False).status.values
    assert 5 <= (status == STATUS_DONE).sum() < status.size, "the kill must land mid-sweep"
    subprocess.run([*args, f"hydra.run.dir={cut_dir}"], check=True, cwd=REPO, capture_output=True)
    _, err = whole.communicate(timeout=300)
    assert whole.returncode == 0, err[-2000:]
    xr.testing.assert_identical(comparable(ref_dir / "results.zarr"), comparable(store))


def test_de_settings_share_one_store_with_padded_populations(tmp_path):
    from pipeline.tables import de_settings_table

    app = app_for(
        ["+sweep=de_settings", "cluster=sync", "sweep.seeds=2", "de.generations=10", "data.n_samples=200"],
        tmp_path,
    )
    ds = open_results(run(app, progress=False)).load()
    assert ds.sizes["member"] == 50 and ds.sizes["run"] == 13 * 2
    small = ds.sel(run="de_settings/rand_F0.5_CR0.9_pop15/seed=0000")
    assert np.isfinite(small.final_costs.values[:15]).all() and np.isnan(small.final_costs.values[15:]).all()
    table = de_settings_table(ds, "de_settings")
    assert len(table) == 13 and set(table.strategy) == {"rand1bin", "best1bin", "jde"}
    for setting, row in table.iterrows():
        runs = ds.isel(run=(ds.de_setting == setting).values)
        assert row.success_rate == float((runs.best_cost.isel(generation=-1) < 1e-6).mean())
        assert row.pop_size == int(runs.de_pop_size[0]) and row.F == float(runs.de_F[0])
