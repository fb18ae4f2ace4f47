"""+sweep=diagnose and +sweep=blind wired to the executor and the store."""

import json

import numpy as np
import pytest
import xarray as xr

from pipeline.config import ConfigError, compose_app
from pipeline.data import save
from pipeline.diagnose.blind import make_blind_datasets
from pipeline.diagnosis_sweep import run_blind_study, run_diagnose
from pipeline.results import open_results

SMALL = [
    "cluster=sync",
    "diagnose.seeds=2",
    "diagnose.generations=40",
    "diagnose.refit_generations=30",
    "diagnose.where_generations=15",
    "de.pop_size=20",
]


@pytest.fixture(scope="module")
def cubic_data(tmp_path_factory):
    datasets, labels = make_blind_datasets(
        1, seed=11, n_samples=400, candidates=["cubic_stiffness"], none_fraction=0.0
    )
    path = tmp_path_factory.mktemp("data") / "cubic.nc"
    save(datasets[0], path)
    return path, labels[0]


@pytest.mark.slow
def test_diagnose_stores_every_fit_writes_the_contract_and_resumes(cubic_data, tmp_path):
    path, _ = cubic_data
    app = compose_app(
        ["+sweep=diagnose", f"data.path={path}", "model=linear", "diagnose.heldout=high", *SMALL], tmp_path
    )
    first = run_diagnose(app)
    on_disk = json.loads((tmp_path / "diagnosis.json").read_text())
    for key in ("nominal_model", "heldout", "baseline", "where", "ranking", "effect", "gap"):
        assert key in on_disk
    assert set(on_disk["gap"]) >= {"before", "after", "floor", "shrink"}
    assert {"params", "mse"} <= set(on_disk["baseline"])
    assert all({"effect", "score", "p_value", "heldout_mse"} <= set(r) for r in on_disk["ranking"])
    assert (tmp_path / "report.md").exists()
    ds = open_results(tmp_path)
    assert ds.sizes["run"] == first["fits_computed"] > 0
    assert np.all(ds.status.values == "done")
    # every stored fit's MSE on each experiment recomputes from its stored parameters and the data
    from pipeline.models import get_model
    from pipeline.results import final_estimate

    final = final_estimate(ds.isel(run=slice(0, 3)).load())  # the diagnosis polishes every fit
    assert bool(final.polished.any())
    for key in ds.run.values[:3]:
        r = ds.sel(run=key).load()
        model = get_model(str(r.model.values))
        best = final.final_params.sel(run=key, param=list(model.param_names)).values
        for e in ds.experiment.values:
            u, y = ds.data_input.sel(experiment=e).values, ds.data_output.sel(experiment=e).values
            np.testing.assert_allclose(
                float(r.mse.sel(experiment=e)), float(model.cost(best, u, y, 0.004)), rtol=1e-9
            )
    before = xr.open_zarr(tmp_path / "results.zarr", consolidated=False).load()
    again = run_diagnose(app)
    assert again["fits_computed"] == 0
    assert again["effect"] == first["effect"] and again["gap"] == first["gap"]
    xr.testing.assert_identical(before, xr.open_zarr(tmp_path / "results.zarr", consolidated=False).load())


def test_diagnose_refuses_an_unknown_heldout_before_any_fit(cubic_data, tmp_path):
    path, _ = cubic_data
    app = compose_app(
        ["+sweep=diagnose", f"data.path={path}", "model=linear", "diagnose.heldout=nope", *SMALL], tmp_path
    )
    with pytest.raises(ConfigError, match=r"diagnose\.heldout='nope'"):
        run_diagnose(app)
    assert not (tmp_path / "results.zarr").exists()


def test_diagnose_needs_a_heldout_and_known_effects(cubic_data, tmp_path):
    path, _ = cubic_data
    with pytest.raises(ConfigError, match=r"diagnose\.heldout=LABEL"):
        compose_app(["+sweep=diagnose", f"data.path={path}", "model=linear"], tmp_path)
    with pytest.raises(ConfigError, match="unknown effects"):
        compose_app(
            [
                "+sweep=diagnose",
                f"data.path={path}",
                "model=linear",
                "diagnose.heldout=high",
                "diagnose.candidates=[warp_drive]",
            ],
            tmp_path,
        )


@pytest.mark.slow
def test_blind_study_scores_its_datasets(tmp_path):
    app = compose_app(
        [
            "+sweep=blind",
            *SMALL,
            "diagnose.datasets=2",
            "diagnose.blind_samples=400",
            "diagnose.candidates=[cubic_stiffness]",
            "diagnose.blind_none_fraction=0.5",
            "diagnose.blind_nominals=[linear]",
        ],
        tmp_path,
    )
    out = run_blind_study(app)["linear"]
    root = tmp_path / "linear"  # each nominal of the study in its own folder
    scores = json.loads((root / "blind" / "scores.json").read_text())
    assert scores["n"] == 2 and scores == json.loads(json.dumps(out["scores"], default=float))
    assert (root / "blind" / "confusion.md").exists() and (root / "figures" / "blind_confusion.png").exists()
    for i in range(2):
        assert (root / "datasets" / f"{i:03d}" / "diagnosis.json").exists()
        assert open_results(root / "datasets" / f"{i:03d}").sizes["run"] > 0
