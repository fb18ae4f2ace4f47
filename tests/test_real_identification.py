"""The identification of a real record, end to end: `+sweep=identify` and `+sweep=mr_damper_keio` on
the Keio MR damper (issue 13, done-when 1). Skipped when the shared data are absent (a fresh clone
has none).

The figure checked is a held-out one: the fit never sees the validation part. It chooses nothing
here; the test guards the reported figure against a change that loses it."""

import numpy as np
import pytest

from pipeline import loaders
from pipeline.config import compose_app
from pipeline.results import final_estimate, open_results
from pipeline.sweep import run
from pipeline.tables import fits_table


@pytest.fixture(scope="module")
def keio(tmp_path_factory):
    root = loaders.shared_data_root() / "mr_damper_keio"
    if not root.is_dir():
        pytest.skip(f"shared data set 'mr_damper_keio' not found under {root.parent}; set {loaders.ENV_VAR}")
    path = tmp_path_factory.mktemp("data") / "keio.zarr"
    assert loaders.main(["mr_damper_keio", str(path), "--root", str(root)]) == 0
    return path


@pytest.mark.slow
@pytest.mark.parametrize(
    ("sweep", "study", "fit"),
    [("identify", "identify", "without_validation"), ("mr_damper_keio", "keio", "estimation")],
)
def test_the_keio_damper_fit_predicts_its_validation_part(keio, tmp_path, sweep, study, fit):
    overrides = [f"+sweep={sweep}", f"data.path={keio}", "model=boucwen_damper", "cluster=sync"]
    ds = open_results(run(compose_app(overrides, tmp_path / "run"), progress=False))
    row = fits_table(ds, study).loc[fit]
    assert row["fitted_on"] == "estimation"
    assert 2.0 < row["mse_validation"] <= 2.5  # the target; 2.47 when this test was written
    assert row["mse_estimation"] < row["mse_validation"]
    # the refinement takes most seeds of a fit to one optimum: their training costs agree
    keys = [k for k in ds.run.values if k.startswith(f"{study}/{fit}/")]
    costs = np.sort(final_estimate(ds).final_cost.sel(run=keys).values)
    assert len(keys) == 4 and costs[2] - costs[0] < 1e-3 * costs[0]
