"""The dataset layout: round trips through every format and refusals that name the problem."""

import re
import string
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline import data

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
NICE_FS = [1.0, 200.0, 250.0, 610.3515625, 750.0, 1.0e4]
# labels a CSV reader could mistake for numbers or missing values are included on purpose
LABEL = st.text(
    alphabet=string.ascii_letters + string.digits + "_-.", min_size=1, max_size=6
) | st.sampled_from(["NA", "nan", "1", "low", "high"])
FINITE = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def datasets(draw, fs=None, min_len=2):
    labels = draw(st.lists(LABEL, min_size=1, max_size=3, unique=True))
    if fs is None:
        fs = draw(st.sampled_from(NICE_FS) | st.floats(0.5, 1.0e5))
    inputs, outputs = {}, {}
    for lab in labels:
        n = draw(st.integers(min_len, 12))
        inputs[lab] = np.array(draw(st.lists(FINITE, min_size=n, max_size=n)))
        outputs[lab] = np.array(draw(st.lists(FINITE, min_size=n, max_size=n)))
    kinds = draw(st.sampled_from(data.INPUT_KINDS)), draw(st.sampled_from(data.OUTPUT_KINDS))
    return data.make_dataset(inputs, outputs, fs, *kinds)


def small(lengths=(5, 3), fs=250.0):
    rng = np.random.default_rng(0)
    labels = [f"e{i}" for i in range(len(lengths))]
    return data.make_dataset(
        {lab: rng.normal(size=n) for lab, n in zip(labels, lengths, strict=True)},
        {lab: rng.normal(size=n) for lab, n in zip(labels, lengths, strict=True)},
        fs,
        "force",
        "displacement",
    )


def kinds(ds):
    return {"input_kind": ds.attrs["input_kind"], "output_kind": ds.attrs["output_kind"]}


# ---------------------------------------------------------------------------------------------- round trips


@SETTINGS
@given(ds=datasets())
def test_round_trip_zarr_and_netcdf_exact(ds):
    with tempfile.TemporaryDirectory() as tmp:
        for ext in (".zarr", ".nc"):
            back = data.load(data.save(ds, Path(tmp) / f"d{ext}"))
            assert back.identical(ds), ext
            assert back["n_samples"].dtype == np.int64


@SETTINGS
@given(ds=datasets())
def test_round_trip_csv_exact(ds):
    with tempfile.TemporaryDirectory() as tmp:
        path = data.save(ds, Path(tmp) / "d.csv")
        back = data.load(path, fs=ds.attrs["fs"], **kinds(ds))
        assert back.identical(ds)
        # fs inferred from the time column: exact for the usual rates, to 1e-12 otherwise
        inferred = data.load(path, **kinds(ds))
        assert inferred.attrs["fs"] == pytest.approx(ds.attrs["fs"], rel=1e-12)
        if ds.attrs["fs"] in NICE_FS:
            assert inferred.identical(ds)


def test_experiment_arrays_trim_and_padding():
    ds = small((5, 3))
    assert list(ds["n_samples"].values) == [5, 3]
    assert np.isnan(ds["input"].values[1, 3:]).all()
    ((lab, u, y),) = data.experiment_arrays(ds, "e1")
    assert lab == "e1" and u.shape == y.shape == (3,) and np.isfinite(u).all()
    assert [a[0] for a in data.experiment_arrays(ds)] == ["e0", "e1"]
    with pytest.raises(ValueError, match="unknown experiment 'zz'"):
        data.experiment_arrays(ds, ["zz"])


def test_load_adds_n_samples_when_absent(tmp_path):
    ds = small((4, 4)).drop_vars("n_samples")
    ds.to_zarr(tmp_path / "raw.zarr", zarr_format=2)
    back = data.load(tmp_path / "raw.zarr")
    assert list(back["n_samples"].values) == [4, 4]


def test_csv_interleaved_rows_and_extra_columns(tmp_path):
    text = "experiment,time,input,output,note\n" + "\n".join(
        f"{lab},{i / 10},{i},{-i},x" for i in range(3) for lab in ("b", "a")
    )
    (tmp_path / "d.csv").write_text(text + "\nb,0.3,3,-3,x\n")
    ds = data.load(tmp_path / "d.csv", input_kind="force", output_kind="velocity")
    assert list(ds["experiment"].values) == ["b", "a"]
    assert list(ds["n_samples"].values) == [4, 3]
    assert ds.attrs["fs"] == 10.0


# ---------------------------------------------------------------------------------------------- refusals


@st.composite
def injections(draw):
    ds = draw(datasets())
    var = draw(st.sampled_from(data.DATA_VARS))
    e = draw(st.integers(0, ds.sizes["experiment"] - 1))
    j = draw(st.integers(0, int(ds["n_samples"].values[e]) - 1))
    bad = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    return ds, var, e, j, bad


@SETTINGS
@given(case=injections())
def test_nan_or_inf_refused_naming_variable_experiment_sample(case):
    ds, var, e, j, bad = case
    label = str(ds["experiment"].values[e])
    broken = ds.copy(deep=True)
    broken[var].values[e, j] = bad
    expected = f"{var!r} is {bad} in experiment {label!r} at sample {j} "
    with pytest.raises(ValueError, match=re.escape(expected)):
        data.validate(broken)
    with tempfile.TemporaryDirectory() as tmp:
        # nothing is written when the dataset is invalid
        with pytest.raises(ValueError, match=re.escape(expected)):
            data.save(broken, Path(tmp) / "d.zarr")
        assert not (Path(tmp) / "d.zarr").exists()
        # the same in a CSV, which also names the line
        path = data.save(ds, Path(tmp) / "d.csv")
        df = pd.read_csv(path, dtype=str, keep_default_na=False)
        row = int(np.flatnonzero(df["experiment"].to_numpy() == label)[j])
        df.loc[row, var] = str(bad)
        df.to_csv(path, index=False)
        with pytest.raises(ValueError, match=re.escape(expected + f"(CSV line {row + 2})")):
            data.load(path, **kinds(ds))


@st.composite
def time_perturbations(draw):
    ds = draw(datasets(fs=draw(st.sampled_from(NICE_FS)), min_len=3))
    i = draw(st.integers(0, ds.sizes["time"] - 1))
    # beyond the tolerance (1e-3 of a sample) and below half a sample, either sign
    frac = draw(st.floats(0.01, 0.45)) * draw(st.sampled_from([-1, 1]))
    return ds, i, frac


@SETTINGS
@given(case=time_perturbations())
def test_time_perturbation_refused_saying_where(case):
    ds, i, frac = case
    t = ds["time"].values.copy()
    t[i] += frac / ds.attrs["fs"]
    with pytest.raises(
        ValueError, match=rf"'time' is not uniform: the step into sample {max(i, 1)} .*off by"
    ):
        data.validate(ds.assign_coords(time=t))
    # in a CSV each experiment's time column is checked on its own
    e = int(np.argmax(ds["n_samples"].values))
    label = str(ds["experiment"].values[e])
    with tempfile.TemporaryDirectory() as tmp:
        path = data.save(ds, Path(tmp) / "d.csv")
        df = pd.read_csv(path, dtype=str, keep_default_na=False)
        row = int(np.flatnonzero(df["experiment"].to_numpy() == label)[i])
        df.loc[row, "time"] = repr(float(df.loc[row, "time"]) + frac / ds.attrs["fs"])
        df.to_csv(path, index=False)
        with pytest.raises(ValueError, match=rf"time of experiment {re.escape(repr(label))} .*sample"):
            data.load(path, fs=ds.attrs["fs"], **kinds(ds))


@SETTINGS
@given(ds=datasets(), factor=st.floats(1.002, 3.0) | st.floats(0.3, 0.998))
def test_time_not_matching_fs_refused(ds, factor):
    broken = ds.copy()
    broken.attrs["fs"] = ds.attrs["fs"] * factor
    with pytest.raises(ValueError, match=r"'time' does not match fs: its step is .* but 1/fs"):
        data.validate(broken)


def test_time_drift_refused():
    ds = small((1000,), fs=100.0)
    t = np.arange(1000) / (100.0 * (1 + 5e-6))  # each step within tolerance, the sum not
    with pytest.raises(ValueError, match=r"'time' drifts from fs: at sample \d+"):
        data.validate(ds.assign_coords(time=t))


MISSING = ["input", "output", "time", "experiment", "fs", "input_kind", "output_kind"]


@SETTINGS
@given(ds=datasets(), name=st.sampled_from(MISSING))
def test_missing_variable_refused_naming_it(ds, name):
    broken = ds.copy()
    if name in broken.attrs:
        del broken.attrs[name]
    else:
        broken = broken.drop_vars(name)
    with pytest.raises(ValueError, match=rf"dataset is missing .*{name!r}"):
        data.validate(broken)


@SETTINGS
@given(ds=datasets(), column=st.sampled_from(data.CSV_COLUMNS))
def test_missing_csv_column_refused_naming_it(ds, column):
    with tempfile.TemporaryDirectory() as tmp:
        path = data.save(ds, Path(tmp) / "d.csv")
        pd.read_csv(path, dtype=str, keep_default_na=False).drop(columns=column).to_csv(path, index=False)
        with pytest.raises(ValueError, match=rf"missing column\(s\) {column!r}"):
            data.load(path, **kinds(ds))


def test_missing_variable_in_a_file_refused(tmp_path):
    small().drop_vars("output").to_zarr(tmp_path / "d.zarr", zarr_format=2)
    with pytest.raises(ValueError, match="missing data variable 'output'"):
        data.load(tmp_path / "d.zarr")


def test_unknown_kinds_refused():
    ds = small()
    for key, value in (("input_kind", "torque"), ("output_kind", "strain")):
        broken = ds.copy()
        broken.attrs[key] = value
        with pytest.raises(ValueError, match=f"unknown {key} '{value}'; expected one of"):
            data.validate(broken)
    with pytest.raises(ValueError, match="unknown input_kind 'torque'"):
        data.make_dataset({"a": [0.0, 1.0]}, {"a": [0.0, 1.0]}, 10.0, "torque", "displacement")


def test_file_errors(tmp_path):
    with pytest.raises(
        ValueError, match=r"unknown file extension '\.txt'.*expected one of \.zarr, \.nc, \.csv"
    ):
        data.load(tmp_path / "d.txt")
    with pytest.raises(ValueError, match=r"unknown file extension '\.h5'"):
        data.save(small(), tmp_path / "d.h5")
    with pytest.raises(FileNotFoundError, match=r"dataset not found: .*nope\.zarr"):
        data.load(tmp_path / "nope.zarr")
    path = data.save(small(), tmp_path / "d.csv")
    with pytest.raises(ValueError, match="a CSV cannot carry input_kind: pass input_kind="):
        data.load(path, output_kind="displacement")
    zarr_path = data.save(small(), tmp_path / "d.zarr")
    with pytest.warns(
        UserWarning, match=r"input_kind='base_acceleration' ignored: .* says input_kind='force'"
    ):
        back = data.load(zarr_path, input_kind="base_acceleration")
    assert back.attrs["input_kind"] == "force"


def test_mismatched_lengths_and_labels_refused():
    with pytest.raises(ValueError, match="experiment 'a' has 3 input samples but 2 output samples"):
        data.make_dataset({"a": [0.0, 1, 2]}, {"a": [0.0, 1]}, 10.0, "force", "displacement")
    with pytest.raises(ValueError, match=r"only in inputs: \['b'\], only in outputs: \['c'\]"):
        data.make_dataset(
            {"a": [0, 1], "b": [0, 1]}, {"a": [0, 1], "c": [0, 1]}, 10.0, "force", "displacement"
        )
    with pytest.raises(ValueError, match="input of experiment 'a' must be 1-D with at least 2 samples"):
        data.make_dataset({"a": [0.0]}, {"a": [0.0]}, 10.0, "force", "displacement")
    with pytest.raises(ValueError, match="fs must be a positive finite number of Hz; got -1"):
        data.make_dataset({"a": [0, 1]}, {"a": [0, 1]}, -1, "force", "displacement")
    ds = small((4, 4))
    with pytest.raises(ValueError, match="experiment labels must be unique; 'x' repeats"):
        data.validate(ds.assign_coords(experiment=["x", "x"]))


def test_padding_and_n_samples_rules():
    ds = small((5, 3))
    broken = ds.copy(deep=True)
    broken["output"].values[1, 4] = 1.0
    with pytest.raises(
        ValueError, match=re.escape("'output' of experiment 'e1' is 1.0 at sample 4, past its length")
    ):
        data.validate(broken)
    with pytest.raises(ValueError, match="n_samples of experiment 'e1' is 9; it must be between 2 and"):
        data.validate(ds.assign_coords(n_samples=("experiment", [5, 9])))
    # NaN padding without n_samples: the message says how to declare ragged experiments
    with pytest.raises(ValueError, match=r"at sample 3 .*record them in an 'n_samples"):
        data.validate(ds.drop_vars("n_samples"))


def test_csv_content_errors(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text("experiment,time,input,output\na,0,1,1\na,0.1,x1,1\n")
    with pytest.raises(ValueError, match="column 'input' has the non-numeric value 'x1' at CSV line 3"):
        data.load(path, input_kind="force", output_kind="displacement")
    path.write_text("experiment,time,input,output\na,0,1,1\na,0.1,1,1\nb,0.1,1,1\nb,0.2,1,1\n")
    with pytest.raises(
        ValueError, match=re.escape("time of experiment 'b' starts at 0.1 s but experiment 'a' at 0.0 s")
    ):
        data.load(path, input_kind="force", output_kind="displacement")
    path.write_text("experiment,time,input,output\na,0,1,1\na,0.1,1,1\nb,0,1,1\n")
    with pytest.raises(ValueError, match="experiment 'b' has 1 row"):
        data.load(path, input_kind="force", output_kind="displacement")


def test_validate_returns_the_dataset_and_rejects_non_datasets():
    ds = small()
    assert data.validate(ds) is ds
    with pytest.raises(TypeError, match=r"expected an xarray\.Dataset"):
        data.validate(xr.DataArray([1.0]))
