"""Loaders of the shared real data sets: shapes, rates, finiteness and figures quoted in their READMEs."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline import data, loaders

REPO = Path(loaders.__file__).resolve().parents[1]


def folder(name):
    root = loaders.shared_data_root()
    if not (root / name).is_dir():
        pytest.skip(f"shared data not found at {root}; set PIPELINE_SHARED_DATA")
    return root / name


@pytest.fixture(scope="module")
def silverbox():
    return loaders.silverbox(folder("silverbox"))


def test_shared_data_root(monkeypatch, tmp_path):
    monkeypatch.delenv(loaders.ENV_VAR, raising=False)
    assert loaders.shared_data_root() == REPO.parent / "shared" / "data"
    monkeypatch.setenv(loaders.ENV_VAR, "")
    assert loaders.shared_data_root() == REPO.parent / "shared" / "data"
    monkeypatch.setenv(loaders.ENV_VAR, str(tmp_path))
    assert loaders.shared_data_root() == tmp_path
    with pytest.raises(FileNotFoundError, match=f"data set folder not found: .*set {loaders.ENV_VAR}"):
        loaders.boucwen_benchmark()


def test_silverbox_experiments(silverbox):
    ds = silverbox
    assert ds.attrs["fs"] == 1e7 / 2**14  # 10 MHz / 2^14 = 610.3515625 Hz
    assert (ds.attrs["input_kind"], ds.attrs["output_kind"]) == ("force", "displacement")
    assert ds.attrs["input_hold"] == "bandlimited"  # anti-aliased records of a continuous input
    lengths = {lab: int(n) for lab, n in zip(ds["experiment"].values, ds["n_samples"].values, strict=True)}
    assert lengths == {
        "multisine": 105712 - 40650,
        "multisine_test": 127400 - 105712,
        "arrow_full": 40575 - 100,
        "arrow_no_extrapolation": 32000,
        "schroeder": 1024,
    }
    arrays = {lab: (u, y) for lab, u, y in data.experiment_arrays(ds)}
    for u, y in arrays.values():
        assert np.isfinite(u).all() and np.isfinite(y).all()
    # the no-extrapolation arrow is the start of the full one and stays in the estimation input range
    u_arrow, _ = arrays["arrow_no_extrapolation"]
    assert np.array_equal(u_arrow, arrays["arrow_full"][0][:32000])
    assert np.abs(u_arrow).max() <= np.abs(arrays["multisine"][0]).max()
    assert np.abs(arrays["arrow_full"][0]).max() > 1.4 * np.abs(arrays["multisine"][0]).max()
    # offsets removed as the official README does; about 6 mV on the input (its zero sections)
    assert 0.005 < ds.attrs["input_offset"] < 0.007
    # Schroeder multisine: "only the odd frequency bins are excited", f0 = fs / 1024
    power = np.abs(np.fft.rfft(arrays["schroeder"][0])) ** 2
    assert power[1::2].sum() > 100 * power[2::2].sum()


def test_boucwen_benchmark():
    ds = loaders.boucwen_benchmark(folder("boucwen_benchmark"))
    assert ds.attrs["fs"] == 750.0
    assert (ds.attrs["input_kind"], ds.attrs["output_kind"]) == ("force", "displacement")
    assert ds.attrs["input_hold"] == "bandlimited"
    (_, u_ms, y_ms), (_, u_sw, y_sw) = data.experiment_arrays(ds, ["multisine", "sinesweep"])
    assert u_ms.shape == y_ms.shape == (8192,) and u_sw.shape == y_sw.shape == (153000,)
    assert all(np.isfinite(a).all() for a in (u_ms, y_ms, u_sw, y_sw))
    rms = lambda a: np.sqrt(np.mean(a**2))  # noqa: E731
    assert rms(y_ms) == pytest.approx(6.67e-4, rel=1e-3)  # README: output RMS 6.67e-4 m
    assert rms(u_ms) == pytest.approx(49.9998, abs=1e-4)  # README: measured input RMS 49.9998 N
    assert np.abs(u_sw).max() == pytest.approx(40.0, rel=1e-3)  # README: sweep amplitude 40 N
    # the sweep is 40 sin(2 pi (18 t + t^2 / 12)) N: 18 Hz rising by 1/6 Hz per second
    t = np.arange(u_sw.size) / 750.0
    assert np.abs(u_sw - 40.0 * np.sin(2 * np.pi * (18.0 * t + t**2 / 12.0))).max() < 1e-8
    # the multisine is one period of a steady state: scored on the last of data.periods periods
    assert ds["periodic"].sel(experiment="multisine").item() is True
    assert ds["periodic"].sel(experiment="sinesweep").item() is False


def test_mr_damper_keio():
    ds = loaders.mr_damper_keio(folder("mr_damper_keio"))
    assert ds.attrs["fs"] == 200.0  # Ts = 0.005 s
    assert (ds.attrs["input_kind"], ds.attrs["output_kind"]) == ("velocity", "force")
    # a smooth velocity estimated from a 1 kHz displacement: the record declares its hold
    assert ds.attrs["input_hold"] == "bandlimited"
    assert data.resolve_hold("auto", ds) == "bandlimited" and data.resolve_hold("zoh", ds) == "zoh"
    est, val = data.records(ds)
    assert (est.label, val.label) == ("estimation", "validation")
    assert est.input.shape == (2000,) and val.input.shape == (3499,)
    # the validation view is the whole record, scored on the 1499 samples after the estimation part
    assert est.weight is None
    assert np.array_equal(val.weight, np.r_[np.zeros(2000), np.ones(1499)])
    assert np.array_equal(val.input[:2000], est.input) and np.array_equal(val.output[:2000], est.output)
    v, f = val.input, val.output
    f_val = f[2000:]
    assert np.isfinite(v).all() and np.isfinite(f).all()
    # README: V within about +-15.5 cm/s, F about +-86 N, validation F std 55.5 N, correlation -0.81
    assert np.abs(v).max() == pytest.approx(15.5, abs=0.1)
    assert np.abs(f).max() == pytest.approx(86.0, abs=0.5)
    assert np.std(f_val) == pytest.approx(55.5, abs=0.05)
    # the loader flips the recorded force (correlation -0.81) to follow the velocity
    assert np.corrcoef(v, f)[0, 1] == pytest.approx(0.81, abs=0.005)
    assert ds.attrs["force_sign"] == -1
    recorded = loaders.mr_damper_keio(folder("mr_damper_keio"), flip_force=False)
    assert np.array_equal(recorded["output"].values, -ds["output"].values, equal_nan=True)
    assert list(ds["start_index"].values) == [0, 0]


def test_command_line_writes_a_loadable_dataset(tmp_path):
    source = folder("mr_damper_keio")
    assert loaders.main(["mr_damper_keio", str(tmp_path / "mr.zarr"), "--root", str(source)]) == 0
    back = data.load(tmp_path / "mr.zarr")
    assert back.identical(loaders.mr_damper_keio(source))
    assert loaders.main(["mr_damper_keio", str(tmp_path / "mr.txt")]) == 2
    # the real entry point, through the environment setting
    env = {**os.environ, loaders.ENV_VAR: str(source.parent)}
    out = tmp_path / "mr.csv"
    done = subprocess.run(
        [sys.executable, "-m", "pipeline.loaders", "mr_damper_keio", str(out)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    assert "wrote mr_damper_keio" in done.stdout and "data.input_kind=velocity" in done.stdout
    csv = data.load(out, input_kind="velocity", output_kind="force")
    assert list(csv["n_samples"].values) == [2000, 3499]


def test_cut_segment():
    rng = np.random.default_rng(0)
    u, y = rng.normal(size=50), rng.normal(size=50)
    ds = data.make_dataset({"a": u, "b": u[:20]}, {"a": y, "b": y[:20]}, 10.0, "force", "displacement")
    out = loaders.cut_segment(ds, "a", 5, 30)
    assert list(out["experiment"].values) == ["a", "b", "a_5_30"]
    assert list(out["n_samples"].values) == [50, 20, 25]
    assert list(out["start_index"].values) == [0, 0, 5]
    (_, us, ys), (_, ua, _) = data.experiment_arrays(out, ["a_5_30", "a"])
    assert np.array_equal(us, u[5:30]) and np.array_equal(ys, y[5:30]) and np.array_equal(ua, u)
    assert out.attrs["segments"] == "a_5_30=a[5:30]" and out.attrs["fs"] == 10.0
    # a second cut, of a dataset whose experiments carry their start in the record already
    again = loaders.cut_segment(out, "a_5_30", 10, 12, name="tiny")
    assert list(again["start_index"].values) == [0, 0, 5, 15]
    assert again.attrs["segments"] == "a_5_30=a[5:30]; tiny=a_5_30[10:12]"
    for args, match in (
        (("c", 0, 10), "unknown experiment 'c'"),
        (("b", 0, 21), r"n_samples = 20"),
        (("b", 5, 6), r"start \+ 2 <= stop"),
        (("a", -1, 10), "0 <= start"),
        (("a", 0, 2.5), "must be an integer"),
    ):
        with pytest.raises(ValueError, match=match):
            loaders.cut_segment(ds, *args)
    with pytest.raises(ValueError, match="exists already"):
        loaders.cut_segment(out, "a", 5, 30)
    # a segment of one period of a steady state is no period: only the whole record stays periodic
    per = data.make_dataset({"a": u}, {"a": y}, 10.0, "force", "displacement", periodic=["a"])
    part, whole = loaders.cut_segment(per, "a", 0, 25), loaders.cut_segment(per, "a", 0, 50, name="all")
    assert list(part["periodic"].values) == [True, False]
    assert list(whole["periodic"].values) == [True, True]


def test_command_line_segment(tmp_path, capsys):
    source = folder("boucwen_benchmark")
    out = tmp_path / "bw.zarr"
    args = ["boucwen_benchmark", str(out), "--root", str(source)]
    assert loaders.main([*args, "--segment", "sinesweep:100:400"]) == 0
    assert "sinesweep_100_400 300" in capsys.readouterr().out
    back = data.load(out)
    full = loaders.boucwen_benchmark(source)
    ((_, u, y),) = data.experiment_arrays(back, "sinesweep_100_400")
    ((_, u_sw, y_sw),) = data.experiment_arrays(full, "sinesweep")
    assert np.array_equal(u, u_sw[100:400]) and np.array_equal(y, y_sw[100:400])
    assert list(back["start_index"].values) == [0, 0, 100]
    for bad in ("sinesweep:100", "sinesweep:a:400", ":1:400"):
        assert loaders.main([*args, "--segment", bad]) == 2
    assert "expected EXPERIMENT:START:STOP" in capsys.readouterr().err
    assert loaders.main([*args, "--segment", "x:0:10"]) == 2
