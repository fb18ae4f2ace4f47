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


def test_a_declared_input_hold_is_validated_and_resolves_auto():
    ds = small()
    assert data.resolve_hold("auto", ds) == "zoh" and data.resolve_hold("auto", None) == "zoh"
    ds.attrs["input_hold"] = "bandlimited"
    assert data.resolve_hold("auto", data.validate(ds)) == "bandlimited"
    assert data.resolve_hold("linear", ds) == "linear"
    ds.attrs["input_hold"] = "cubic"
    with pytest.raises(ValueError, match="attribute 'input_hold' = 'cubic' is not one of zoh"):
        data.validate(ds)


# ------------------------------------------------------------------------------------------- layout additions


def rich(n=(40, 30)):
    """Two experiments with a voltage channel, weights on one and a periodic flag on the other."""
    rng = np.random.default_rng(5)
    labels = ("a", "b")
    u = {lab: rng.normal(size=k) for lab, k in zip(labels, n, strict=True)}
    y = {lab: rng.normal(size=k) for lab, k in zip(labels, n, strict=True)}
    volts = {lab: rng.uniform(0, 2, k) for lab, k in zip(labels, n, strict=True)}
    w = np.ones(n[0])
    w[5:9] = 0.0
    return data.make_dataset(
        u, y, 100.0, "displacement", "force", channels={"voltage": volts}, weights={"a": w}, periodic=["b"]
    )


def test_channels_weights_and_periodic_round_trip_every_format(tmp_path):
    ds = rich()
    assert ds.attrs["input_channels"] == "voltage"
    assert list(ds["periodic"].values) == [False, True]
    for ext in (".zarr", ".nc"):
        assert data.load(data.save(ds, tmp_path / f"d{ext}")).identical(ds), ext
    back = data.load(data.save(ds, tmp_path / "d.csv"), input_channels=["voltage"], **kinds(ds))
    assert back.identical(ds)
    recs = data.records(ds)
    assert recs[0].weight is not None and recs[0].weight[6] == 0.0 and recs[1].weight is None
    assert (recs[0].periodic, recs[1].periodic) == (False, True)
    assert set(recs[1].channels) == {"voltage"} and recs[1].channels["voltage"].size == 30
    assert data.describe(ds) == {
        "input_kind": "displacement",
        "output_kind": "force",
        "channels": ("voltage",),
        "lengths": {"a": 40, "b": 30},
    }


def test_netcdf4_files_are_read(tmp_path):
    ds = rich()
    path = tmp_path / "d4.nc"
    ds.to_netcdf(path, engine="h5netcdf", format="NETCDF4")
    assert path.read_bytes()[:4] == b"\x89HDF"  # an HDF5 file, not NetCDF3
    assert data.load(path).identical(ds)


def test_layout_additions_refused_naming_the_fault():
    ds = rich()
    bad = ds.copy(deep=True)
    bad["weight"].values[0, 3] = -1.0
    with pytest.raises(ValueError, match=r"'weight' is -1.0 in experiment 'a' at sample 3"):
        data.validate(bad)
    bad = ds.copy(deep=True)
    bad["weight"].values[0, :40] = 0.0
    with pytest.raises(ValueError, match="'weight' of experiment 'a' is zero everywhere"):
        data.validate(bad)
    bad = ds.copy(deep=True)
    bad["voltage"].values[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"'voltage' is nan in experiment 'b' at sample 2"):
        data.validate(bad)
    for attr, message in (("current", "no data variable 'current'"), ("output", "channel name must be")):
        bad = ds.copy()
        bad.attrs["input_channels"] = attr
        with pytest.raises(ValueError, match=message):
            data.validate(bad)
    with pytest.raises(ValueError, match="'periodic' must be a boolean"):
        data.validate(ds.assign_coords(periodic=("experiment", [0.5, 1.0])))
    with pytest.raises(ValueError, match=r"name unknown experiment\(s\) \['zz'\]"):
        data.make_dataset(
            {"a": [0.0, 1.0]}, {"a": [0.0, 1.0]}, 10.0, "force", "displacement", periodic=["zz"]
        )


def test_window_views_of_one_record():
    ds = small((50,))
    views = data.window_views(ds, "e0", {"first60": (0.0, 0.6), "last40": (0.6, 1.0)})
    assert list(views["experiment"].values) == ["e0", "first60", "last40"]
    recs = {r.label: r for r in data.records(views)}
    assert_equal = np.testing.assert_array_equal
    assert_equal(recs["first60"].input, recs["e0"].input)  # the whole record, simulated from its start
    assert_equal(recs["first60"].weight, np.r_[np.ones(30), np.zeros(20)])
    assert_equal(recs["last40"].weight, np.r_[np.zeros(30), np.ones(20)])
    with pytest.raises(ValueError, match="must satisfy 0 <= start < stop <= 1"):
        data.window_views(ds, "e0", {"w": (0.5, 0.4)})


def test_epoch_time_stamps_at_10_khz_are_accepted(tmp_path):
    """Float seconds since 1970 carry about 2e-7 s of precision: 2e-3 of a 10 kHz sample."""
    n = 2000
    t = 1.7e9 + np.arange(n) / 1e4
    ds = small((n,), fs=1e4).assign_coords(time=t)
    assert data.validate(ds) is ds
    path = data.save(ds, tmp_path / "epoch.csv")
    back = data.load(path, **kinds(ds))
    assert back.attrs["fs"] == 1e4
    np.testing.assert_array_equal(back["time"].values, t)
    jitter = t.copy()
    jitter[700] += 0.02e-4  # 2 % of a sample: real jitter, refused still
    with pytest.raises(ValueError, match="'time' is not uniform: the step into sample 700"):
        data.validate(ds.assign_coords(time=jitter))


def degenerate(**change):
    rng = np.random.default_rng(9)
    u, y = rng.normal(size=100), rng.normal(size=100)
    for key, value in change.items():
        (u if key == "u" else y)[:] = value
    return data.make_dataset(
        {"a": rng.normal(size=50), "b": u}, {"a": rng.normal(size=50), "b": y}, 10.0, "force", "displacement"
    )


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"y": 3.0}, "output of experiment 'b' is constant over its scored samples"),
        ({"u": 0.0}, "input of experiment 'b' is zero everywhere"),
        ({"u": 2.5}, r"input of experiment 'b' is constant \(2.5\) everywhere"),
        ({"y": 1e300}, "output of experiment 'b' reaches 1e\\+300; values beyond 1e\\+75 overflow the cost"),
    ],
)
def test_degenerate_data_refused_by_rule(change, message):
    with pytest.raises(ValueError, match=message):
        data.check_identifiable(degenerate(**change))


def test_tiny_output_refused_and_labels_kept():
    ds = degenerate()
    ds["output"].values[1, :100] *= 1e-80
    with pytest.raises(ValueError, match=r"output of experiment 'b' is nearly constant \(std"):
        data.check_identifiable(ds)
    odd = data.make_dataset(
        {"a/b c": [0.0, 1.0, 0.5], "x" * 80: [1.0, 0.0, 2.0]},
        {"a/b c": [1.0, 2.0, 0.0], "x" * 80: [0.0, 1.0, 3.0]},
        10.0,
        "force",
        "displacement",
    )
    data.check_identifiable(odd)  # labels are data: any non-empty unique strings
    assert [r.label for r in data.records(odd)] == ["a/b c", "x" * 80]


def test_degenerate_data_refused_before_any_store(tmp_path):
    from pipeline.config import ConfigError
    from pipeline.sweep import run

    from .test_sweep import app_for

    path = data.save(degenerate(y=3.0), tmp_path / "flat.zarr")
    app = app_for(["+sweep=identify", f"data.path={path}", "model=linear", "cluster=sync"], tmp_path / "out")
    with pytest.raises(ConfigError, match="output of experiment 'b' is constant"):
        run(app, progress=False)
    assert not (tmp_path / "out" / "results.zarr").exists()


def test_a_zarr_file_with_its_own_kinds_loads_without_a_warning(tmp_path, recwarn):
    """Issue 16: data=file passes no CSV defaults, so a file's own kinds never draw a warning."""
    import warnings

    from pipeline.sweep import load_dataset

    from .test_sweep import app_for

    path = data.save(rich(), tmp_path / "motion.zarr")
    app = app_for(["+sweep=identify", f"data.path={path}", "model=boucwen_damper"], tmp_path / "out")
    assert app.data.input_kind is None and app.data.input_channels is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = load_dataset(app)
    assert ds.attrs["input_kind"] == "displacement"
