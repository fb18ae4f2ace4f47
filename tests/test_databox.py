"""The search box from the data (pipeline/databox.py): against records simulated independently of
the package's kernels (scipy's exact zero-order-hold discretisation), in other units."""

import json

import numpy as np
import pytest
from scipy import signal

from pipeline import databox
from pipeline.config import compose_app
from pipeline.data import make_dataset, save
from pipeline.diagnose.core import NOMINAL_BOUNDS
from pipeline.models import get_model
from pipeline.results import open_results
from pipeline.sweep import run
from pipeline.tables import fits_table

FS = 250.0
M, C, K = 1.0, 20.0, 6680.0
#: the record in other units: force in MN-like units (x 1e-6), displacement in mm (x 1e3), so that
#: every coefficient of m x'' + c x' + k x = f is 1e-9 of its value in N and m
F_UNIT, X_UNIT = 1e-6, 1e3
SCALE = F_UNIT / X_UNIT


def exact_zoh(m: float, c: float, k: float, u: np.ndarray, fs: float, output: str = "displacement"):
    """The linear oscillator driven by ``u`` held over each sample, discretised exactly
    (:func:`scipy.signal.cont2discrete`, zero-order hold): independent of pipeline.models."""
    a = np.array([[0.0, 1.0], [-k / m, -c / m]])
    b = np.array([[0.0], [1.0 / m]])
    cmat = {"displacement": [[1.0, 0.0]], "velocity": [[0.0, 1.0]]}[output]
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, np.array(cmat), np.zeros((1, 1))), 1.0 / fs, "zoh")
    _, y, _ = signal.dlsim((ad, bd, cd, dd, 1.0 / fs), u)
    return y[:, 0]


def linear_record(n: int = 3000, seed: int = 0, nsr: float = 0.02, output: str = "displacement"):
    rng = np.random.default_rng(seed)
    ins, outs = {}, {}
    for lab in ("low", "high"):
        u = 9.92 * (2.0 if lab == "high" else 1.0) * rng.standard_normal(n)
        y = exact_zoh(M, C, K, u, FS, output)
        y = y + nsr * np.std(y) * rng.standard_normal(n)
        ins[lab], outs[lab] = F_UNIT * u, X_UNIT * y
    return make_dataset(ins, outs, FS, "force", output)


def test_the_box_of_a_record_in_other_units_holds_the_true_values():
    ds = linear_record()
    sc = databox.dataset_scales(ds)
    truth = {"m": M * SCALE, "c": C * SCALE, "k": K * SCALE}
    # the linear fit itself is close (the box's factor 10 is a margin, not a tolerance it needs)
    for p in truth:
        assert getattr(sc, p) == pytest.approx(truth[p], rel=0.25), p
    assert sc.x_rms == pytest.approx(
        np.sqrt(np.mean(np.concatenate([ds.output.values[0], ds.output.values[1]]) ** 2)), rel=0.01
    )
    box = databox.data_box("linear", sc)
    for p, value in truth.items():
        lo, hi, scale = box[p]
        assert lo < value < hi and scale == "log"
        assert hi / lo == pytest.approx(databox.FACTOR**2)
        # centred on the estimate, on the log scale
        assert np.sqrt(lo * hi) == pytest.approx(getattr(sc, p))


def test_a_velocity_output_gives_the_same_scales():
    disp = databox.dataset_scales(linear_record(seed=3))
    vel = databox.dataset_scales(linear_record(seed=3, output="velocity"))
    for p in ("m", "c", "k"):
        assert getattr(vel, p) == pytest.approx(getattr(disp, p), rel=0.15), p
    # x_rms of a velocity record is the fitted receptance's: near the displacement record's
    assert vel.x_rms == pytest.approx(disp.x_rms, rel=0.15)


def test_the_hold_is_divided_out():
    """Without the zero-order hold's half-sample lag removed, the damping is off by about k dt / 2
    (the estimate on a zoh record read as band-limited is far worse than read as zoh)."""
    ds = linear_record(nsr=0.0)
    zoh = databox.dataset_scales(ds, hold="zoh")
    raw = databox.dataset_scales(ds, hold="bandlimited")
    assert abs(zoh.c / (C * SCALE) - 1) < 0.25
    assert abs(raw.c / (C * SCALE) - 1) > 0.4


def test_the_paper_system_gives_about_the_paper_box():
    """On the paper's own record (eq. 11 simulated by the package, 9.92 N RMS, 250 Hz), the data box
    holds the reference values and lies within a factor 2 of the model file's box."""
    rng = np.random.default_rng(5)
    ref = np.array([1.0, 20.0, 1.5, -1.5, 6680.0])
    u = {lab: 9.92 * rng.standard_normal(2500) for lab in ("a", "b")}
    y = {lab: get_model("boucwen").simulate(ref, u[lab], 1 / FS) for lab in u}
    ds = make_dataset(u, y, FS, "force", "displacement")
    box = databox.data_box("boucwen", databox.dataset_scales(ds))
    for (p, (lo, hi)), r in zip(NOMINAL_BOUNDS["boucwen"].items(), ref, strict=True):
        b_lo, b_hi, _ = box[p]
        assert b_lo < r < b_hi, p
        assert 0.5 < b_lo / lo < 2 and 0.5 < b_hi / hi < 2, (p, box[p], (lo, hi))


def test_refuses_a_record_without_a_positive_scale():
    ds = linear_record()
    sc = databox.dataset_scales(ds)
    with pytest.raises(ValueError, match=r"positive scale for 'c'.*model\.params\.c\.lower/upper"):
        databox.data_box(
            "linear", databox.LinearScales(sc.m, -sc.c, sc.k, sc.x_rms, sc.v_rms, sc.f_rms, "frf")
        )


def test_the_diagnosis_box_takes_the_training_experiments_and_the_users_bounds():
    ds = linear_record()
    box, source = databox.diagnosis_box("linear", ds, ["low"])
    assert source == {"m": "data", "c": "data", "k": "data"}
    sc = databox.dataset_scales(ds, ["low"])
    assert box["k"] == pytest.approx((sc.k / 10, sc.k * 10))
    # the held-out experiment is not looked at: changing it changes nothing
    changed = ds.copy(deep=True)
    changed["output"][1] = changed["output"][1] * 3.0
    assert databox.diagnosis_box("linear", changed, ["low"])[0] == box
    user, src = databox.diagnosis_box("linear", ds, ["low"], {"k": (1.0, 2.0)})
    assert user["k"] == (1.0, 2.0) and src["k"] == "user" and src["m"] == "data"
    # every bound given: nothing is derived, the record is not even fitted
    full = {p: (1.0, 2.0) for p in ("m", "c", "k")}
    assert databox.diagnosis_box("linear", ds, ["low"], full) == (full, dict.fromkeys(full, "user"))


def test_explicit_bounds_win(tmp_path):
    path = save(linear_record(), tmp_path / "rec.nc")
    base = ["+sweep=identify", f"data.path={path}", "model=linear"]
    ds = linear_record()
    # nothing set: every free parameter from the data
    app = databox.resolve(compose_app(base, tmp_path / "a"), ds)
    assert app.model.box_source == ("data", "data", "data")
    assert app.model.scale == ("log", "log", "log")
    # a command-line bound: that parameter keeps the user's box, the others come from the data
    over = ["model.params.k.lower=1e-7", "model.params.k.upper=1e-4"]
    app = databox.resolve(compose_app([*base, *over], tmp_path / "b"), ds)
    assert app.model.box_source == ("data", "data", "user")
    assert (app.model.lower[2], app.model.upper[2]) == (1e-7, 1e-4)
    assert app.model.scale[2] == "linear"
    # data.box=model: the model file's box throughout
    app = databox.resolve(compose_app([*base, "data.box=model"], tmp_path / "c"), ds)
    assert app.model.lower == (0.1, 2.0, 668.0) and app.model.box_source == ("model",) * 3
    # a sweep file's box is the user's (silverbox.yaml sets every bound of boucwen_general)
    app = compose_app(["+sweep=silverbox", f"data.path={path}"], tmp_path / "d")
    assert all(app.model.user_bounds)
    assert databox.resolve(app, ds).model.lower == app.model.lower
    # a simulated study keeps the paper's box
    app = compose_app(["+sweep=noise"], tmp_path / "e")
    assert databox.resolve(app, None) is app


@pytest.mark.slow
def test_identify_converges_inside_the_data_box_and_the_table_says_so(tmp_path):
    """`+sweep=identify` with no bounds on a record in other units: the fit lands on the truth (its
    default box, the paper's, does not even hold it), and the fits table says `data`."""
    path = save(linear_record(nsr=0.01), tmp_path / "rec.nc")
    truth = np.array([M, C, K]) * SCALE
    assert not np.all((np.array([0.1, 2.0, 668.0]) < truth) & (truth < np.array([10, 200, 66800])))
    app = compose_app(
        ["+sweep=identify", f"data.path={path}", "model=linear", "cluster=sync", "sweep.seeds=2",
         "de.generations=120", "de.pop_size=20"],
        tmp_path / "run",
    )  # fmt: skip
    store = run(app, progress=False)
    ds = open_results(store)
    assert json.loads(ds.attrs["search_box"]) == {"m": "data", "c": "data", "k": "data"}
    lower, upper = ds.lower.values[0], ds.upper.values[0]
    assert np.all((lower < truth) & (truth < upper))
    table = fits_table(ds, "identify")
    assert set(table["box"]) == {"data"}
    est = table.loc["all", ["m", "c", "k"]].to_numpy(float)
    np.testing.assert_allclose(est, truth, rtol=0.02)
    assert table.loc["all", "on_edge"] == ""


def test_the_diagnosis_command_passes_only_the_users_bounds(tmp_path):
    from pipeline.diagnosis_sweep import _diagnose_kwargs

    path = save(linear_record(), tmp_path / "rec.nc")
    base = ["+sweep=diagnose", f"data.path={path}", "model=linear", "diagnose.heldout=high"]
    assert _diagnose_kwargs(compose_app(base, tmp_path / "a"))["bounds"] == {}
    over = ["model.params.k.lower=1e-7", "model.params.k.upper=1e-4"]
    assert _diagnose_kwargs(compose_app([*base, *over], tmp_path / "b"))["bounds"] == {"k": (1e-7, 1e-4)}
    # data.box=model: the model file's box, every parameter given
    kw = _diagnose_kwargs(compose_app([*base, "data.box=model"], tmp_path / "c"))
    assert kw["bounds"] == {"m": (0.1, 10.0), "c": (2.0, 200.0), "k": (668.0, 66800.0)}


def test_the_box_label_names_the_users_parameters():
    import xarray as xr

    from pipeline.tables import box_label

    assert databox.summary({"m": "data", "c": "data", "k": "data"}) == "data"
    assert databox.summary({"m": "data", "c": "user", "k": "user"}) == "data; user: c, k"
    assert databox.summary({"m": "user", "k": "model"}) == "user; model: k"
    ds = xr.Dataset(attrs={"search_box": json.dumps({"m": "data", "k": "user"})})
    assert box_label(ds) == "data; user: k"
    assert box_label(xr.Dataset()) == "config"


def test_the_valve_box_holds_the_base_excited_truth():
    """Eq. 18, u'' + P1 u' + P2 u = -P3 y'', base acceleration in, relative acceleration out,
    simulated by scipy's exact zero-order hold (output u'' = -P3 a - P1 u' - P2 u, a feedthrough)."""
    p1, p2, p3 = 5.42, 9687.0, 1.22
    a_mat = np.array([[0.0, 1.0], [-p2, -p1]])
    b_mat = np.array([[0.0], [-p3]])
    c_mat = np.array([[-p2, -p1]])
    d_mat = np.array([[-p3]])
    dt = 1.0 / 1000.0
    sys_d = signal.cont2discrete((a_mat, b_mat, c_mat, d_mat), dt, "zoh")
    rng = np.random.default_rng(4)
    ins, outs = {}, {}
    for lab in ("low", "high"):
        # the resonance (15.7 Hz, damping ratio 0.028) is 0.9 Hz wide, near the Hann main lobe of
        # 16 s segments: the damping P1 reads about twice too large (4 s records: 4.6 times)
        acc = rng.standard_normal(16000)
        _, y, _ = signal.dlsim((*sys_d[:4], dt), acc)
        ins[lab], outs[lab] = 1e3 * acc, 1e3 * y[:, 0]  # both in mm/s^2: the same coefficients
    ds = make_dataset(ins, outs, 1000.0, "base_acceleration", "acceleration")
    box = databox.data_box("valve_linear", databox.dataset_scales(ds))
    for p, truth in (("P1", p1), ("P2", p2), ("P3", p3)):
        lo, hi, _ = box[p]
        assert lo < truth < hi, (p, box[p])
        assert np.sqrt(lo * hi) == pytest.approx(truth, rel=0.3 if p != "P1" else 2.0), p


def test_a_damper_box_holds_its_reference_values():
    """The Dahl damper (conf/model/dahl.yaml's reference, displacement in mm, force in N): the box
    from the force, displacement and velocity scales holds every free reference value."""
    from pipeline.config import _model_file

    spec = _model_file("dahl")["params"]
    names = list(get_model("dahl").param_names)
    ref = np.array([spec[p]["reference"] for p in names])
    rng = np.random.default_rng(2)
    fs, n = 100.0, 3000
    t = np.arange(n) / fs
    ins, outs = {}, {}
    for lab, amp in (("a", 5.0), ("b", 10.0)):
        x = amp * np.sin(2 * np.pi * 1.0 * t) + 0.2 * amp * rng.standard_normal(n).cumsum() / np.sqrt(n)
        ins[lab] = x
        outs[lab] = get_model("dahl").simulate(
            ref, x, 1 / fs, substeps=8, input_kind="displacement", output_kind="force"
        )
    ds = make_dataset(ins, outs, fs, "displacement", "force")
    sc = databox.dataset_scales(ds)
    assert sc.method == "force"
    box = databox.data_box("dahl", sc)
    for p, r in zip(names, ref, strict=True):
        if spec[p]["free"]:
            lo, hi, _ = box[p]
            assert lo <= r <= hi, (p, r, box[p])


def test_the_bouc_wen_damper_box_spans_the_exponent_range():
    """A Bouc-Wen damper with n = 3.5, a yield displacement a quarter of the stroke's RMS and beta = -0.6
    gamma (a softer loading branch): its gamma and beta lie in the data box built for n in
    [0.5, 4], beta on a signed box, while the box of n = 2 alone misses that gamma."""
    names = list(get_model("boucwen_damper").param_names)
    rng = np.random.default_rng(5)
    fs, n = 200.0, 3000
    t = np.arange(n) / fs
    x = 1.2 * np.sin(2 * np.pi * 1.5 * t) + 0.3 * np.sin(2 * np.pi * 4.1 * t + rng.uniform(0, 6))
    z_u = 0.25 * np.sqrt(np.mean(x**2))
    gamma = z_u**-3.5 / 0.4
    truth = {
        "c0": 2.0,
        "k0": 1.0,
        "x0": 0.0,
        "alpha": 60.0,
        "A": 1.0,
        "beta": -0.6 * gamma,
        "gamma": gamma,
        "n": 3.5,
    }
    f = get_model("boucwen_damper").simulate(
        np.array([truth[p] for p in names]),
        x,
        1 / fs,
        substeps=4,
        input_kind="displacement",
        output_kind="force",
    )
    ds = make_dataset({"a": x}, {"a": f}, fs, "displacement", "force")
    sc = databox.dataset_scales(ds)
    box = databox.data_box("boucwen_damper", sc, exponent=(0.5, 4.0))
    for p in ("c0", "k0", "alpha", "beta", "gamma"):
        lo, hi, _ = box[p]
        assert lo <= truth[p] <= hi, (p, truth[p], box[p])
    assert box["beta"][0] < 0 < box["beta"][1] and box["beta"][2] == "linear"
    assert not databox.data_box("boucwen_damper", sc)["gamma"][1] >= gamma
