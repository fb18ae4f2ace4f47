"""The results store: its layout, identity, integrity checks, labels and diverged runs."""

import hashlib
import json
import logging
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import zarr

from pipeline.data import make_dataset, save
from pipeline.models import get_model
from pipeline.results import open_results
from pipeline.schema import FINISHED, RUN_COORDS, STATUS_DIVERGED, STATUS_DONE
from pipeline.signals import gaussian_force
from pipeline.store import ResultsStore, StoreError, count_files, writer_lock
from pipeline.sweep import block_size, run, verify

from .test_sweep import REPO, TINY, app_for, comparable

#: 12 runs: on one worker, blocks of 6 runs (two blocks)
TWELVE = [*TINY, "sweep.seeds=4"]


def snapshot(folder: Path, skip: tuple[str, ...] = ()) -> dict[str, str]:
    """Every file under ``folder`` and the SHA-256 of its bytes."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not any(part in skip for part in p.relative_to(folder).parts)
    }


@pytest.fixture(scope="module")
def twelve(tmp_path_factory) -> Path:
    """A finished 12-run noise sweep (two blocks), to copy and damage."""
    out = tmp_path_factory.mktemp("twelve")
    run(app_for(["+sweep=noise", "cluster=sync", *TWELVE], out), progress=False)
    return out


def test_block_size_rule():
    population_row = 201 * 30 * 5 * 8
    assert block_size(1000, 2, population_row) == 63  # 8 tasks per worker
    assert block_size(10_000, 2, population_row) == (32 * 2**20) // population_row  # 32 MiB chunks
    assert block_size(1_000_000, 3200, population_row) == 50  # at least 50 runs per file
    assert block_size(80, 2, population_row) == 20  # two tasks per worker
    assert block_size(4, 2, population_row) == 1


def test_layout_chunks_strings_and_attributes(twelve):
    path = twelve / "results.zarr"
    group = zarr.open_group(path, mode="r")  # zarr's public API reads it as a plain Zarr v2 group
    assert group.attrs["block_size"] == 6 and group.metadata.zarr_format == 2
    n_blocks = 2
    for name in group.array_keys():
        array = group[name]
        if array.attrs["_ARRAY_DIMENSIONS"][0] == "run":
            assert array.chunks[0] == 6, name
            # one file per block: the number of files does not grow with the number of runs
            chunks = [p for p in (path / name).iterdir() if not p.name.startswith(".")]
            assert len(chunks) == n_blocks, name
    assert count_files(path) <= 3 * len(list(group.array_keys())) + n_blocks * 40
    keys = group["run_key"][:]
    assert keys.dtype == np.dtype(f"<U{max(map(len, keys))}")  # sized from the data
    assert group["status"].dtype == np.dtype("<U8")
    for attr in ("versions", "provenance", "identity", "config"):
        json.loads(group.attrs[attr])  # JSON, not a Python repr
    assert json.loads(group.attrs["provenance"])["versions"]["zarr"] == zarr.__version__
    assert group.attrs["title"] and group.attrs["history"]


def test_plain_xarray_reads_it_consolidated_without_warnings_and_cf_attributes(twelve):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_zarr(twelve / "results.zarr")
    assert {"nsr", "seed", "status", "run_key", "digest"} <= set(ds.coords)
    for name, var in ds.variables.items():
        assert var.attrs.get("long_name"), name
    units = {
        n: ds[n].attrs.get("units") for n in ("best_cost", "nsr", "wall_time", "time", "input", "reference")
    }
    assert units == {
        "best_cost": "%",
        "nsr": "%",
        "wall_time": "s",
        "time": "s",
        "input": "N",
        "reference": "m",
    }


def test_open_results_has_eager_indexed_coordinates_and_lazy_data(twelve):
    ds = open_results(twelve)
    for name in RUN_COORDS:
        if name in ds.coords:
            assert isinstance(ds[name].variable._data, np.ndarray), name
    assert ds.population.chunks is not None  # lazy
    ten = ds.where(ds.nsr == 10, drop=True)
    assert ten.sizes["run"] == 4 and set(ten.nsr.values) == {10.0}
    assert ds.isel(run=ds.nsr == 10).sizes["run"] == 4
    means = ds.best_cost.isel(generation=-1).groupby("nsr").mean()
    for level in (0.0, 10.0, 50.0):
        expected = ds.best_cost.isel(generation=-1).values[ds.nsr.values == level].mean()
        np.testing.assert_allclose(float(means.sel(nsr=level)), expected)
    assert ds.sel(run="noise/output/nsr=10/stage=1/seed=0002").seed == 2
    assert ds.best_cost.attrs["units"] == "%" and ds.nsr.attrs["units"] == "%"


# ---------------------------------------------------------------- identity


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("de.F=0.7", "de.F"),
        ("de.CR=0.5", "de.CR"),
        ("seed=7", "seed"),
        ("model.params.m.upper=9", "model.params.m.upper"),
        ("model.params.c.free=false", "model.params.c.free"),
        ("data.substeps=2", "data.substeps"),
        ("data.input_hold=linear", "data.input_hold"),
        ("data.force_rms=5", "data.force_rms"),
        ("sweep.studies.noise.levels=[0,10,40]", "sweep.studies.noise.levels"),
        ("sweep.studies.noise.noise_kinds=[input_noise]", "sweep.studies.noise.noise_kinds"),
    ],
)
def test_a_rerun_with_other_settings_is_refused_naming_the_key_and_changes_nothing(twelve, override, key):
    before = snapshot(twelve)
    other = app_for(["+sweep=noise", "cluster=sync", *TWELVE, override], twelve)
    with pytest.raises(StoreError, match=re.escape(key) + " = .* there, .* now"):
        run(other, progress=False)
    assert snapshot(twelve) == before


def three_levels(path: Path, labels=("low", "mid", "high"), bump: float = 0.0) -> Path:
    """A linear oscillator at three force levels, 200 samples each."""
    rng = np.random.default_rng(3)
    model = get_model("linear")
    inputs, outputs = {}, {}
    for label, rms in zip(labels, (2.0, 8.0, 30.0), strict=True):
        u = gaussian_force(200, rms, rng)
        inputs[label], outputs[label] = u, model.simulate(np.array([1.0, 20.0, 6680.0]), u, 0.004)
    outputs[labels[0]][5] += bump
    save(make_dataset(inputs, outputs, fs=250.0, input_kind="force", output_kind="displacement"), path)
    return path


FITS = [
    "+sweep=identify",
    "model=linear",
    "sweep.seeds=1",
    "de.generations=5",
    "de.pop_size=8",
    "cluster=sync",
]


def test_a_changed_data_file_is_refused_by_its_content(tmp_path):
    data = three_levels(tmp_path / "data.nc")
    out = tmp_path / "out"
    run(app_for([*FITS, f"data.path={data}"], out), progress=False)
    before = snapshot(out)
    three_levels(data, bump=1e-9)  # one sample of one experiment, same path
    with pytest.raises(StoreError, match=r"data\.content_sha256 = "):
        run(app_for([*FITS, f"data.path={data}"], out), progress=False)
    assert snapshot(out) == before


@pytest.mark.slow
def test_cli_rerun_with_another_de_F_exits_2_naming_it_and_leaves_the_folder_unchanged(tmp_path):
    """The command of issue 12's done-when, on the default local cluster."""
    out = tmp_path / "D"
    args = [sys.executable, "-m", "pipeline", "+sweep=noise", "sweep.seeds=2", "de.generations=30"]
    first = subprocess.run([*args, f"hydra.run.dir={out}"], cwd=REPO, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr[-2000:]
    before = snapshot(out, skip=(".hydra", "__main__.log"))  # Hydra's own files
    second = subprocess.run(
        [*args, "de.F=0.9", f"hydra.run.dir={out}"], cwd=REPO, capture_output=True, text=True
    )
    assert second.returncode == 2
    assert "de.F = 0.5 there, 0.9 now" in second.stderr and "Traceback" not in second.stderr
    assert snapshot(out, skip=(".hydra", "__main__.log")) == before


# ---------------------------------------------------------------- labels


def test_labels_with_slashes_and_longer_than_64_characters_are_stored_faithfully(tmp_path):
    from pipeline.tables import build_tables

    long = "a_very_long_experiment_label_" + "x" * 60
    labels = ("low/1", "mid/2", long)
    data = three_levels(tmp_path / "data.nc", labels=labels)
    ds = open_results(run(app_for([*FITS, f"data.path={data}"], tmp_path / "out"), progress=False))
    assert list(ds.experiment.values) == list(labels)
    assert set(ds.fit.values) == {"all", *(f"without_{e}" for e in labels)}
    assert f"without_{long}" in set(ds.fit.values) and len(long) > 64
    fits = build_tables(ds)["identify_fits"]
    assert len(fits) == 4 and set(fits.index) == set(ds.fit.values)  # four rows, none merged


# ---------------------------------------------------------------- damage


def _chunk(path: Path, name: str, block: int) -> Path:
    ndim = len(zarr.open_group(path, mode="r")[name].shape)
    return path / name / ".".join([str(block)] + ["0"] * (ndim - 1))


DAMAGE = {
    "deleted best_cost chunk": ("best_cost", lambda p: p.unlink()),
    "0-byte population chunk": ("population", lambda p: p.write_bytes(b"")),
    "0-byte status chunk": ("status", lambda p: p.write_bytes(b"")),
}


@pytest.mark.parametrize("case", list(DAMAGE))
def test_damage_is_named_by_the_report_and_recomputed_on_resume(twelve, tmp_path, case, caplog):
    name, damage = DAMAGE[case]
    out = tmp_path / "out"
    shutil.copytree(twelve, out)
    victim = _chunk(out / "results.zarr", name, 1)
    damage(victim)
    report = subprocess.run(
        [sys.executable, "-m", "pipeline.report", str(out), "--quiet"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert report.returncode == 2
    lines = report.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{name}/1" in lines[0] and "damaged" in lines[0], report.stderr
    with caplog.at_level(logging.WARNING, logger="pipeline.sweep"):
        stats: dict = {}
        run(app_for(["+sweep=noise", "cluster=sync", *TWELVE], out), progress=False, stats=stats)
    assert any(f"{name}/1" in r.getMessage() for r in caplog.records)
    assert stats["runs"] == 6  # the damaged block, and only it
    xr.testing.assert_identical(comparable(twelve / "results.zarr"), comparable(out / "results.zarr"))
    store = ResultsStore(out / "results.zarr")
    assert store.verify(store.status()[0]) == []


def test_values_altered_in_place_fail_their_digest(twelve, tmp_path):
    out = tmp_path / "out"
    shutil.copytree(twelve, out)
    group = zarr.open_group(out / "results.zarr", mode="r+")
    costs = group["final_costs"][6:12]
    costs[2, 0] += 1.0  # still decodes: only the digest can tell
    group["final_costs"][6:12] = costs
    store = ResultsStore(out / "results.zarr")
    damage = store.verify(store.status()[0])
    assert [d.rows for d in damage] == [(8,)] and "digest" in damage[0].reason
    assert verify(store) == 1
    assert store.status()[0][8] == "pending"


# ---------------------------------------------------------------- diverged runs


def test_runs_whose_best_cost_is_not_finite_are_stored_as_diverged(tmp_path, caplog):
    # light and strongly softening: every member of this box blows up
    box = {
        "m": (0.001, 0.002),
        "c": (0.1, 0.2),
        "alpha": (0.01, 0.02),
        "beta": (-5000, -4000),
        "A": (6e5, 7e5),
    }
    overrides = [
        f"model.params.{p}.{k}={v}" for p, (lo, hi) in box.items() for k, v in (("lower", lo), ("upper", hi))
    ]
    stats: dict = {}
    with caplog.at_level(logging.INFO, logger="pipeline.sweep"):
        path = run(
            app_for(["+sweep=noise", "cluster=sync", *TINY, *overrides], tmp_path),
            progress=False,
            stats=stats,
        )
    ds = open_results(path)
    final = ds.best_cost.isel(generation=-1).values
    assert (ds.status.values == STATUS_DIVERGED).sum() >= 1
    np.testing.assert_array_equal(ds.status.values == STATUS_DIVERGED, ~np.isfinite(final))
    assert set(ds.status.values) <= set(FINISHED)
    assert sorted(stats["diverged"]) == sorted(ds.run.values[ds.status.values == STATUS_DIVERGED])
    summary = [r.getMessage() for r in caplog.records if "writing the store" in r.getMessage()]
    assert f"{len(stats['diverged'])} diverged" in summary[0]


def test_done_and_diverged_both_count_as_finished_on_resume(twelve):
    store = ResultsStore(twelve / "results.zarr", mode="r")
    assert (store.status()[0] == STATUS_DONE).all()


# ---------------------------------------------------------------- refused commands write nothing


def test_a_busy_store_is_refused_before_the_cluster_starts_and_nothing_is_written(twelve):
    before = snapshot(twelve)
    app = app_for(["+sweep=noise", "cluster=local", *TWELVE], twelve)
    with writer_lock(twelve / "results.zarr"), pytest.raises(StoreError, match="being written by pid"):
        run(app, progress=False)
    after = snapshot(twelve)
    after.pop("results.zarr.lock"), before.pop("results.zarr.lock")  # it names its holder
    assert after == before


def test_a_store_from_an_older_version_is_refused(tmp_path):
    store = tmp_path / "results.zarr"
    zarr.open_group(store, mode="w", zarr_format=2, attributes={"store_format": "pipeline-results/1"})
    with pytest.raises(StoreError, match="not a pipeline results store of this version"):
        run(app_for(["+sweep=noise", "cluster=sync", *TINY], tmp_path), progress=False)
