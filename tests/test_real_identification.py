"""The generic identification of a real record, end to end: `+sweep=identify` on the Keio MR damper
(issue 13, done-when 1). Skipped when the shared data are absent (a fresh clone has none).

The figure checked is a held-out one: the `without_validation` fit never sees the validation part.
It chooses nothing here; the test guards the reported figure against a change that loses it."""

import numpy as np
import pytest

from pipeline import loaders
from pipeline.config import compose_app
from pipeline.results import final_estimate, open_results
from pipeline.sweep import run
from pipeline.tables import fits_table


@pytest.mark.slow
def test_identify_on_the_keio_damper_predicts_its_validation_part(tmp_path):
    root = loaders.shared_data_root() / "mr_damper_keio"
    if not root.is_dir():
        pytest.skip(f"shared data set 'mr_damper_keio' not found under {root.parent}; set {loaders.ENV_VAR}")
    path = tmp_path / "keio.zarr"
    assert loaders.main(["mr_damper_keio", str(path), "--root", str(root)]) == 0
    overrides = ["+sweep=identify", f"data.path={path}", "model=boucwen_damper", "cluster=sync"]
    ds = open_results(run(compose_app(overrides, tmp_path / "run"), progress=False))
    table = fits_table(ds, "identify")
    row = table.loc["without_validation"]
    assert row["fitted_on"] == "estimation"
    assert 2.0 < row["mse_validation"] <= 2.5  # the target; 2.47 when this test was written
    assert row["mse_estimation"] < row["mse_validation"]
    # the refinement takes most seeds of a fit to one optimum: their training costs agree
    final = final_estimate(ds)
    keys = [k for k in ds.run.values if k.startswith("identify/without_validation/")]
    costs = np.sort(final.final_cost.sel(run=keys).values)
    assert costs[2] - costs[0] < 1e-3 * costs[0]
