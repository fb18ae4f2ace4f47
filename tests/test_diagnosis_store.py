"""The diagnosis's store: its identity covers the held-out label and every diagnosis setting."""

import pytest

from pipeline.config import compose_app
from pipeline.data import save
from pipeline.diagnose.blind import make_blind_datasets
from pipeline.diagnosis_sweep import run_diagnose
from pipeline.store import StoreError

from .test_store import snapshot

TINY = [
    "cluster=sync",
    "model=linear",
    "diagnose.seeds=1",
    "diagnose.generations=8",
    "diagnose.refit_generations=6",
    "diagnose.where_generations=4",
    "diagnose.candidates=[cubic_stiffness]",
    "de.pop_size=10",
]


@pytest.fixture(scope="module")
def diagnosed(tmp_path_factory):
    """A finished tiny diagnosis: its data file and its output folder."""
    tmp = tmp_path_factory.mktemp("diagnosed")
    datasets, _ = make_blind_datasets(
        1, seed=5, n_samples=300, candidates=["cubic_stiffness"], none_fraction=0.0
    )
    data = tmp / "data.nc"
    save(datasets[0], data)
    out = tmp / "out"
    run_diagnose(compose_app(["+sweep=diagnose", f"data.path={data}", "diagnose.heldout=high", *TINY], out))
    return data, out


@pytest.mark.slow
@pytest.mark.parametrize(
    ("override", "key"),
    [("diagnose.heldout=low", "diagnose.heldout"), ("diagnose.top_k=2", "diagnose.top_k")],
)
def test_a_diagnosis_resumed_with_other_settings_is_refused_before_any_fit(diagnosed, override, key):
    data, out = diagnosed
    before = snapshot(out)
    other = compose_app(
        ["+sweep=diagnose", f"data.path={data}", "diagnose.heldout=high", *TINY, override], out
    )
    with pytest.raises(StoreError, match=rf"{key.replace('.', '[.]')} = "):
        run_diagnose(other)
    assert snapshot(out) == before


def test_a_diagnosis_folder_of_an_older_protocol_is_refused(diagnosed):
    """A store whose identity predates the protocol key (or has another version) is refused: its
    fits were made under other rules and share the keys of the new ones."""
    import json

    import zarr

    from pipeline import sweep
    from pipeline.store import check_identity

    path = diagnosed[1] / "results.zarr"
    group = zarr.open_group(str(path), mode="r")
    ident = json.loads(group.attrs["identity"])
    assert ident["diagnose.protocol"] == sweep.DIAGNOSIS_PROTOCOL
    newer = {**ident, "diagnose.protocol": sweep.DIAGNOSIS_PROTOCOL + 1}
    here, now = sweep.DIAGNOSIS_PROTOCOL, sweep.DIAGNOSIS_PROTOCOL + 1
    with pytest.raises(StoreError, match=rf"diagnose\.protocol = {here} there, {now} now"):
        check_identity(path, newer)
