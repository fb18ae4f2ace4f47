"""Loaders of the real hysteretic data sets (Dyke and Labcontrol MR dampers, the RC column, the
Duffing beam): sample counts, rates, kinds, known sample values from the files, the clipped-sample
mask and the windows, checked against the data's READMEs. Skipped when the shared data are absent."""

import numpy as np
import pytest

from pipeline import data, loaders


def folder(name):
    root = loaders.shared_data_root()
    if not (root / name).is_dir():
        pytest.skip(f"shared data set {name!r} not found under {root}; set {loaders.ENV_VAR}")
    return root / name


def lengths(ds):
    return {str(e): int(n) for e, n in zip(ds["experiment"].values, ds["n_samples"].values, strict=True)}


@pytest.fixture(scope="module")
def dyke():
    return loaders.mr_damper_dyke(folder("mr_damper_dyke_nees"))


def test_dyke_records_channels_and_windows(dyke):
    ds = dyke
    assert ds.attrs["fs"] == 3004.8
    assert (ds.attrs["input_kind"], ds.attrs["output_kind"]) == ("displacement", "force")
    assert data.input_channels(ds) == ("voltage", "velocity")
    assert lengths(ds) == {
        "ranran_50": 74068,
        "ranran_50_fit": 22220,
        "ranran_50_test": 74068,
        "ransim_u": 60096,
    }
    recs = {r.label: r for r in data.records(ds)}
    # first samples of ranran_50.csv: D 0.021147 cm, V 7.8095 cm/s, Y 2.2551 V, F 946.961 N
    ran = recs["ranran_50"]
    assert (ran.input[0], ran.channels["velocity"][0], ran.channels["voltage"][0], ran.output[0]) == (
        0.021147,
        7.8095,
        2.2551,
        946.961,
    )
    assert ran.weight is None
    # the fit record is the start of ranran_50; the test view is all of it, scored after the fit part
    fit, test = recs["ranran_50_fit"], recs["ranran_50_test"]
    assert np.array_equal(fit.input, ran.input[:22220]) and np.array_equal(fit.output, ran.output[:22220])
    assert np.array_equal(test.output, ran.output)
    assert np.all(test.weight[:22220] == 0) and np.all(test.weight[22220:] == 1)


def test_dyke_clipped_samples_are_masked_not_cut(dyke):
    sim = data.records(dyke, "ransim_u")[0]
    assert sim.input.size == 60096  # the record is kept whole
    clipped = sim.weight == 0
    assert int(clipped.sum()) == 217 == dyke.attrs["clipped_samples"]
    assert np.all(sim.output[clipped] == 4545.4545) and np.all(sim.output[~clipped] < 4545.4545)
    assert set(np.unique(sim.weight)) == {0.0, 1.0}
    # README: force -2.7 ... +4.5 kN, voltage about -0.4 ... 2.7 V
    assert sim.output.min() == pytest.approx(-2686.3508)
    assert -0.45 < sim.channels["voltage"].min() < -0.4 and 2.6 < sim.channels["voltage"].max() < 2.75
    with pytest.raises(ValueError, match="fit_fraction must be between 0 and 1"):
        loaders.mr_damper_dyke(folder("mr_damper_dyke_nees"), fit_fraction=1.0)


def test_labcontrol_one_dataset_per_sample_interval():
    root = folder("mr_damper_labcontrol")
    ds = loaders.mr_damper_labcontrol(root)
    assert ds.attrs["fs"] == 100.0
    assert (ds.attrs["input_kind"], ds.attrs["output_kind"]) == ("displacement", "force")
    assert data.input_channels(ds) == ("velocity",)
    n = lengths(ds)
    # 66 tests at 0.01 s, less the exact copy of ensaio1_2_2
    assert len(n) == 65 and "data_simulation_4_2_MRdamper" not in n and "ensaio1_2_2" in n
    # every 0.01 s test of the index, whole (the copy left out is 1501 samples)
    assert n["ensaio_A_1"] == 1501 and n["ensaio1"] == 3001
    assert sum(n.values()) == int(_lengths_at(root, (0.01,)).sum()) - 1501
    a1 = data.records(ds, "ensaio_A_1")[0]
    # tests_index.csv: position -2.64 ... 18.42 mm, velocity -59 ... 58 mm/s, force -823.749 ... 1013.549 N
    assert (a1.input.min(), a1.input.max()) == pytest.approx((-2.64, 18.42))
    assert (a1.channels["velocity"].min(), a1.channels["velocity"].max()) == pytest.approx((-59.0, 58.0))
    assert (a1.output.min(), a1.output.max()) == pytest.approx((-823.749, 1013.549), abs=5e-4)
    assert a1.output[0] == pytest.approx(95.5547, abs=1e-4)  # the damper's force at rest
    flagged = {str(e) for e, p in zip(ds["experiment"].values, ds["post_processed"].values, strict=True) if p}
    assert len(flagged) == 18 and {"ensaio_B_10", "ensaio1_2_2", "ensaio8a"} <= flagged
    slow = loaders.mr_damper_labcontrol(root, ts=0.02)
    assert slow.attrs["fs"] == 50.0 and slow.sizes["experiment"] == 17
    assert list(loaders.mr_damper_labcontrol(root, ts=0.015)["experiment"].values) == ["ensaio15"]
    with pytest.raises(ValueError, match=r"ts = 0.03 s is not a sample interval"):
        loaders.mr_damper_labcontrol(root, ts=0.03)


def _lengths_at(root, intervals):
    import pandas as pd

    index = pd.read_csv(root / "tests_index.csv")
    return index.loc[index["Ts_s"].isin(intervals), "n_samples"]


def test_rc_column_counts_load_steps_and_windows_the_record():
    ds = loaders.rc_column(folder("rc_column_cyclic_peer"))
    assert ds.attrs["fs"] == 1.0 and ds.attrs["time_base"] == "load steps"
    assert (ds.attrs["input_kind"], ds.attrs["output_kind"]) == ("displacement", "force")
    assert lengths(ds) == {"record": 481, "first_60": 481, "last_40": 481}
    recs = {r.label: r for r in data.records(ds)}
    whole = recs["record"]
    assert whole.weight is None
    assert (whole.input[1], whole.output[1]) == (0.000985, 0.13801652892561983)  # csv row 1
    assert np.abs(whole.input).max() == pytest.approx(0.0307, abs=1e-4)  # README: +-0.0307 m
    first, last = recs["first_60"].weight, recs["last_40"].weight
    assert first.sum() == 289 and np.all(first[:289] == 1) and np.all(first[289:] == 0)
    assert np.array_equal(first + last, np.ones(481))
    for r in (recs["first_60"], recs["last_40"]):
        assert np.array_equal(r.input, whole.input) and np.array_equal(r.output, whole.output)


def test_duffing_beam_one_experiment_per_hit():
    root = folder("duffing_beam_magnetic")
    ds = loaders.duffing_beam(root)
    assert ds.attrs["fs"] == 10000.0
    assert (ds.attrs["input_kind"], ds.attrs["output_kind"]) == ("force", "velocity")
    assert lengths(ds) == dict.fromkeys(loaders.DUFFING_HITS, 3000)  # 0.3 s of each hit
    assert list(ds["magnet"].values) == [True] * 3 + [False] * 3
    assert (ds.attrs["output_lowpass_hz"], ds.attrs["output_sign"]) == (400.0, -1)
    hit = data.records(ds, "mag_t1")[0]
    # the hammer force starts the record and peaks at sample 4 (25.0366 N), as measured
    assert hit.input[0] == 4.898224 and int(np.argmax(hit.input)) == 4 and hit.input[4] == 25.0366
    with np.load(root / "impact_tests.npz") as f:
        raw = f["mag_t1_velocity_m_per_s"]
    # as recorded the first-mode response opposes the push: -0.198 m/s at sample 10; flipped here
    assert int(np.argmin(raw[:20])) == 10 and raw[10] == -0.1982115
    assert hit.output[11] == pytest.approx(0.088, abs=5e-4)  # low-passed and flipped
    plain = data.records(loaders.duffing_beam(root, lowpass_hz=None), "mag_t1")[0]
    np.testing.assert_array_equal(plain.output, -raw[:3000])
    asis = data.records(loaders.duffing_beam(root, lowpass_hz=None, flip_velocity=False), "mag_t1")[0]
    np.testing.assert_array_equal(asis.output, raw[:3000])
    # the low-pass keeps the first mode (near 130 Hz) and removes the 900 Hz one
    spectrum = lambda v: np.abs(np.fft.rfft(v, 2**14))  # noqa: E731
    freq = np.fft.rfftfreq(2**14, 1e-4)
    near = lambda f0: (freq > f0 - 40) & (freq < f0 + 40)  # noqa: E731
    low, high = spectrum(hit.output), spectrum(plain.output)
    assert low[near(130)].max() == pytest.approx(high[near(130)].max(), rel=0.02)
    assert low[near(905)].max() < 0.05 * high[near(905)].max()
    assert lengths(loaders.duffing_beam(root, duration=0.5)) == dict.fromkeys(loaders.DUFFING_HITS, 5000)
    with pytest.raises(ValueError, match=r"duration = 20\.0 s must keep between 2 and 100000 samples"):
        loaders.duffing_beam(root, duration=20.0)
    with pytest.raises(ValueError, match=r"lowpass_hz = 6000\.0 must be between 0 and the Nyquist"):
        loaders.duffing_beam(root, lowpass_hz=6000.0)


@pytest.mark.parametrize("name", ["mr_damper_dyke", "mr_damper_labcontrol", "rc_column", "duffing_beam"])
def test_command_line_writes_each_real_dataset(name, tmp_path):
    source = {"mr_damper_dyke": "mr_damper_dyke_nees", "rc_column": "rc_column_cyclic_peer"}
    source = folder({**source, "duffing_beam": "duffing_beam_magnetic"}.get(name, name))
    out = tmp_path / f"{name}.nc"
    assert loaders.main([name, str(out), "--root", str(source)]) == 0
    back = data.load(out)
    built = loaders.LOADERS[name](source)
    assert lengths(back) == lengths(built)
    for v in ("input", "output", *data.input_channels(built), *(("weight",) if "weight" in built else ())):
        np.testing.assert_array_equal(back[v].values, built[v].values)
