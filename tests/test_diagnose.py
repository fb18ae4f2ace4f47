"""The gap diagnosis: noise floor, residual tests, score tests, the fitting service, and end to end."""

import json

import numpy as np
import pytest
from scipy.optimize import least_squares

from pipeline.data import make_dataset
from pipeline.diagnose import blind, diagnose, fit_local, gap, priors, where, which
from pipeline.diagnose.fitting import FitJob, job_seed, run_fit
from pipeline.diagnose.report import write_report
from pipeline.models import effects, get_model

DT = 0.004
FS = 250.0
THETA = np.array([1.0, 20.0, 6680.0])


def linear_dataset(effect: str | None, values: dict | None, *, n: int = 600, nsr: float = 2.0, seed: int = 0):
    """Three force levels of the linear oscillator, with an optional hidden effect, noisy output."""
    rng = np.random.default_rng(seed)
    model = get_model("linear" if effect is None else f"linear+{effect}")
    params = THETA if effect is None else np.concatenate([THETA, list(values.values())])
    inputs, outputs = {}, {}
    for lab, a in (("low", 3.0), ("mid", 6.0), ("high", 9.92)):
        u = rng.standard_normal(n) * a
        clean = model.simulate(params, u, DT, substeps=4)
        inputs[lab] = u
        outputs[lab] = clean + rng.standard_normal(n) * nsr / 100.0 * np.std(clean)
    return make_dataset(inputs, outputs, FS, "force", "displacement")


# --------------------------------------------------------------------------------------------------
# preconditions


@pytest.mark.parametrize("nsr", [2.0, 10.0])
def test_noise_floor_recovers_known_noise(nsr):
    rng = np.random.default_rng(11)
    u = rng.standard_normal(4000) * 9.92
    clean = get_model("linear").simulate(THETA, u, DT)
    y = clean + rng.standard_normal(u.size) * nsr / 100.0 * np.std(clean)
    true_floor = 100.0 * (nsr / 100.0 * np.std(clean)) ** 2 / np.var(y)
    # a perfect model: the residual is the noise
    perfect = gap.noise_floor(y, y - clean, FS)
    assert perfect["floor"] == pytest.approx(true_floor, rel=0.15)
    # a wrong model (k off by 5 %): the residual carries model error, the estimate stays near
    wrong = get_model("linear").simulate(THETA * [1.0, 1.0, 1.05], u, DT)
    est = gap.noise_floor(y, y - wrong, FS)
    assert est["floor"] == pytest.approx(true_floor, rel=0.3)
    assert 100.0 * np.mean((y - wrong) ** 2) / np.var(y) > 2 * true_floor  # the misfit is real


def test_integrator_and_identifiability():
    rng = np.random.default_rng(2)
    u = rng.standard_normal(800) * 9.92
    y = get_model("linear").simulate(THETA, u, DT) * (1 + 0.0)
    recs = [("a", u, y)]
    integ = gap.integrator_check(get_model("linear").simulate, THETA, recs, DT)
    assert 0 < integ["max_change"] < 1e-2
    ident = gap.identifiability(
        get_model("linear").simulate, THETA, ("m", "c", "k"), np.ones(3, bool), recs, DT, residual_mse=0.04
    )
    assert 1 < ident["condition_number"] < 1e4
    assert all(v < 0.05 for v in ident["relative_std"].values())
    # k and m are only told apart away from resonance: fixing the input to a pure tone at
    # resonance makes them (nearly) collinear, and the condition number shows it
    t = np.arange(800) * DT
    tone = 9.92 * np.sin(np.sqrt(6680.0) * t)
    ident_tone = gap.identifiability(
        get_model("linear").simulate,
        THETA,
        ("m", "c", "k"),
        np.ones(3, bool),
        [("tone", tone, get_model("linear").simulate(THETA, tone, DT))],
        DT,
    )
    assert ident_tone["condition_number"] > 3 * ident["condition_number"]


def test_shrink():
    assert gap.shrink(10.0, 1.0, 0.0) == pytest.approx(0.9)
    assert gap.shrink(10.0, 2.0, 2.0) == pytest.approx(1.0)
    assert gap.shrink(1.0, 1.0, 1.5) is None


# --------------------------------------------------------------------------------------------------
# residual tests


def test_correlation_tests_hold_their_false_alarm_rate():
    rng = np.random.default_rng(1978)
    trials, n = 400, 500
    lb = acf_flag = ccf_flag = 0
    for _ in range(trials):
        res = where.correlation_tests(rng.standard_normal(n), rng.standard_normal(n))
        lb += res["ljung_box"]["p_value"] < 0.05
        acf_flag += bool(res["acf_flagged_lags"])
        ccf_flag += not res["input_uncorrelated"]
    # nominal 5 %; binomial sd over 400 trials is 1.1 %
    for count in (lb, acf_flag, ccf_flag):
        assert 0.02 <= count / trials <= 0.085, (lb, acf_flag, ccf_flag)


def test_correlation_tests_detect_coloured_and_input_driven_residuals():
    rng = np.random.default_rng(3)
    n = 500
    e = rng.standard_normal(n)
    ar = np.empty(n)
    ar[0] = e[0]
    for i in range(1, n):
        ar[i] = 0.4 * ar[i - 1] + e[i]
    u = rng.standard_normal(n)
    assert not where.correlation_tests(u, ar)["white"]
    leak = rng.standard_normal(n) + 0.4 * np.roll(u, 2)
    res = where.correlation_tests(u, leak)
    assert not res["input_uncorrelated"] and 2 in res["ccf_flagged_lags"]


def test_state_map_locates_friction_near_reversals():
    rng = np.random.default_rng(4)
    t = np.arange(2000) * DT
    v = np.sin(2 * np.pi * 3 * t)
    x = -np.cos(2 * np.pi * 3 * t)
    # a residual living where the velocity changes sign, as an unmodelled friction leaves
    r = 0.05 * rng.standard_normal(t.size) + np.where(np.abs(v) < 0.1, np.sign(v + 1e-12), 0.0)
    sm = where.state_map(x + r, r, x, v)
    assert sm["reversal"]["near"] > 10 * sm["reversal"]["away"]


# --------------------------------------------------------------------------------------------------
# score tests


def _scales(records, theta):
    x = [effects.states("linear", theta, u, DT)["x"] for _, u, _ in records]
    v = [effects.states("linear", theta, u, DT)["v"] for _, u, _ in records]
    s = [effects.states("linear", theta, u, DT)["s"][-1] for _, u, _ in records]
    return priors.Scales(
        x_rms=max(np.std(a) for a in x),
        v_rms=max(np.std(a) for a in v),
        v_rms_min=min(np.std(a) for a in v),
        travel=max(s),
        k_ref=theta[2],
        m_ref=theta[0],
        dt=DT,
    )


def baseline_fit(records) -> np.ndarray:
    """The linear nominal fitted to ``records`` (log-parameters, eq. 8 weighting)."""
    model = get_model("linear")

    def residual(logp):
        p = np.exp(logp)
        return np.concatenate([(y - model.simulate(p, u, DT)) / np.std(y) for _, u, y in records])

    return np.exp(least_squares(residual, np.log(THETA), x_scale=0.1).x)


TRUTHS = {
    "cubic_stiffness": lambda X, V, S: {"k3": 0.2 * 6680 / X**2},
    "quadratic_stiffness": lambda X, V, S: {"k2": 0.15 * 6680 / X},
    "quadratic_damping": lambda X, V, S: {"c2": 0.2 * 6680 * X / V**2},
    "coulomb_friction": lambda X, V, S: {"Fc": 0.15 * 6680 * X, "v_eps": 0.05 * V},
    "stiffness_degradation": lambda X, V, S: {"kd": 0.2 / S},
    "sensor_delay": lambda X, V, S: {"tau": 1.5 * DT},
    "second_mode": lambda X, V, S: {"mu2": 0.08, "w2": 2.3 * np.sqrt(6680), "zeta2": 0.03},
    "hysteresis": lambda X, V, S: {"A_h": 0.3 * 6680, "gamma_h": 0.5 / X**2, "delta_h": 0.5 / X**2},
}


@pytest.mark.parametrize("effect", list(TRUTHS))
def test_score_test_ranks_the_true_effect_first(effect):
    rng = np.random.default_rng(6)
    inputs = [rng.standard_normal(600) * a for a in (6.0, 9.92)]
    st = effects.states("linear", THETA, inputs[1], DT)
    values = TRUTHS[effect](np.std(st["x"]), np.std(st["v"]), st["s"][-1])
    truth = get_model(f"linear+{effect}")
    p = np.concatenate([THETA, list(values.values())])
    records = []
    for i, u in enumerate(inputs):
        clean = truth.simulate(p, u, DT, substeps=4)
        records.append((f"e{i}", u, clean + 0.01 * np.std(clean) * rng.standard_normal(u.size)))
    # the baseline: the nominal fitted by least squares (standing in for the DE baseline)
    theta = baseline_fit(records)
    rows = which.score_tests(
        "linear",
        theta,
        np.ones(3, bool),
        effects.FAMILIES["linear"].effects,
        records,
        DT,
        _scales(records, theta),
    )
    assert rows[0]["effect"] == effect, [(r["effect"], round(r["score"], 3), r["p_value"]) for r in rows[:3]]
    assert rows[0]["p_value"] < 1e-3
    assert rows[0]["p_value"] <= rows[1]["p_value"]


# --------------------------------------------------------------------------------------------------
# fitting service


def test_fit_local_runs_jobs_deterministically():
    ds = linear_dataset(None, None, n=300)
    names = ("m", "c", "k")
    job = FitJob(
        key="t/linear/s0",
        model="linear",
        param_names=names,
        lower=np.array([0.1, 2.0, 668.0]),
        upper=np.array([10.0, 200.0, 66800.0]),
        free=np.array([False, True, True]),
        fixed=np.array([1.0, 0.0, 0.0]),
        experiments=("low", "mid"),
        pop_size=12,
        generations=30,
        seed=job_seed(0, "t/linear/s0"),
    )
    a, b = fit_local(ds)([job, job])
    assert a.key == job.key and a.best[0] == 1.0
    np.testing.assert_array_equal(a.best, b.best)
    assert set(a.mse) == {"low", "mid", "high"}
    assert a.population.shape == (12, 3) and np.all(a.population[:, 0] == 1.0)
    assert a.history.shape == (31,) and a.history[-1] == a.best_cost
    assert a.n_evals == 12 * 31
    assert a.best_cost == pytest.approx(a.mse["low"] + a.mse["mid"])
    with pytest.raises(ValueError, match="init"):
        FitJob(**{**job.__dict__, "init": np.zeros((3, 2))})
    with pytest.raises(ValueError, match="unknown experiment"):
        run_fit(FitJob(**{**job.__dict__, "experiments": ("nope",)}), ds)


# --------------------------------------------------------------------------------------------------
# end to end

SMALL = dict(seeds=2, pop_size=16, generations=60, refit_generations=40, where_generations=15)


def test_diagnose_names_a_hidden_cubic_stiffness(tmp_path):
    rng_x = 1.2e-3  # RMS displacement of the high level, near enough for the severity
    ds = linear_dataset("cubic_stiffness", {"k3": 0.25 * 6680 / rng_x**2})
    dg = diagnose(ds, "linear", "high", fit=fit_local(ds), **SMALL)
    json.dumps(dg)  # plain JSON, no NaN
    for key in ("nominal_model", "heldout", "baseline", "where", "ranking", "effect", "gap"):
        assert key in dg
    assert set(dg["baseline"]) >= {"params", "mse"}
    assert set(dg["gap"]) >= {"before", "after", "floor", "shrink"}
    assert set(dg["ranking"][0]) >= {"effect", "score", "p_value", "heldout_mse"}
    assert dg["effect"] == "cubic_stiffness"
    assert dg["ranking"][0]["effect"] == "cubic_stiffness"
    assert dg["gap"]["shrink"] > 0.5
    assert dg["gap"]["after"] < dg["gap"]["before"]
    # rows: trained on (the held-out experiment is never fitted); columns: tested on, held-out included
    assert set(dg["where"]["mse_matrix"]) == {"low", "mid", "joint"}
    assert set(dg["where"]["mse_matrix"]["low"]) == {"low", "mid", "high"}
    assert dg["where"]["mse"]["high"] > dg["where"]["mse"]["low"]  # the gap grows with level
    report = write_report(dg, tmp_path, ds)
    text = report.read_text()
    assert "cubic_stiffness" in text
    for fig in ("residual_spectra", "residual_amplitude_state", "mse_matrix", "heldout_overlay"):
        assert (tmp_path / "figures" / f"{fig}.png").stat().st_size > 1000


def test_diagnose_says_none_without_an_effect():
    ds = linear_dataset(None, None, seed=1)
    # the DE's default population: with 16 members one of two seeds can stall on the m-k ridge
    # (the data box's seed 0 at a training cost of 42 %), and an unconverged baseline is "unknown"
    dg = diagnose(ds, "linear", "high", fit=fit_local(ds), **{**SMALL, "pop_size": 30})
    assert dg["effect"] == "none"
    assert dg["effects"] == []
    assert dg["gap"]["after"] == dg["gap"]["before"]
    assert dg["gap"]["before"] < 1.5 * dg["gap"]["floor"]


def test_diagnose_refuses_bad_arguments():
    ds = linear_dataset(None, None, n=100)
    fit = fit_local(ds)
    with pytest.raises(ValueError, match="heldout"):
        diagnose(ds, "linear", "nope", fit=fit)
    with pytest.raises(ValueError, match="takes base_acceleration"):
        diagnose(ds, "valve_linear", "high", fit=fit)
    with pytest.raises(KeyError):
        diagnose(ds, "linear", "high", fit=fit, candidates=["bw_exponent"])


# --------------------------------------------------------------------------------------------------
# blind sets


def test_make_blind_datasets_and_score():
    dss, labels = blind.make_blind_datasets(10, seed=3, n_samples=200)
    assert len(dss) == len(labels) == 10
    counts = {e: sum(lab["effect"] == e for lab in labels) for e in {lab["effect"] for lab in labels}}
    assert counts["none"] == 2 and sum(counts.values()) == 10
    for ds, lab in zip(dss, labels, strict=True):
        assert list(ds["experiment"].values) == ["low", "mid", "high"]
        assert "effect" not in ds.attrs and lab["heldout"] == "high"
    again, _ = blind.make_blind_datasets(10, seed=3, n_samples=200)
    np.testing.assert_array_equal(dss[4]["output"].values, again[4]["output"].values)

    fake = [
        {"truth": "cubic_stiffness", "diagnosis": {"effect": "cubic_stiffness", "gap": {"shrink": 0.9}}},
        {"truth": "cubic_stiffness", "diagnosis": {"effect": "hysteresis", "gap": {"shrink": 0.5}}},
        {"truth": "none", "diagnosis": {"effect": "none", "gap": {"shrink": 0.0}}},
        {"truth": "none", "diagnosis": {"effect": "sensor_delay", "gap": {"shrink": 0.1}}},
        {
            "truth": {"effect": "sensor_delay"},
            "diagnosis": {"effect": "sensor_delay", "gap": {"shrink": 0.7}},
        },
    ]
    s = blind.score_blind(fake)
    assert s["top1_accuracy"] == pytest.approx(3 / 5)
    assert s["false_positive_rate"] == pytest.approx(0.5)
    assert s["median_shrink_named"] == pytest.approx(0.8)
    assert s["confusion"]["cubic_stiffness"]["hysteresis"] == 1
    assert "| none |" in blind.confusion_table(s)


def test_diagnose_says_unknown_when_no_candidate_explains_the_gap():
    ds = linear_dataset("cubic_stiffness", {"k3": 0.25 * 6680 / 1.2e-3**2}, seed=2)
    dg = diagnose(
        ds, "linear", "high", fit=fit_local(ds), candidates=["sensor_delay", "second_mode"], **SMALL
    )
    assert dg["effect"] == "unknown"
    assert dg["gap"]["significant"] and dg["gap"]["shrink"] == 0.0
    # graded: a significant training gap, and the best candidate leaves most of it
    assert dg["chosen_by"]["significant"] is True
    assert dg["strength"]["share_of_training_gap"] is None
    assert dg["strength"]["best_candidate"] in ("sensor_delay", "second_mode")
    assert dg["strength"]["best_candidate_share"] < 0.5


def test_diagnose_finds_two_effects_in_turn():
    # a delay and a cubic spring: the canonical order puts the cubic term before the delay, so
    # the second round also checks that parameters are matched by name, not position
    values = {"k3": 0.1 * 6680 / 1.2e-3**2, "tau": 1.5 * DT}
    ds = linear_dataset("cubic_stiffness+sensor_delay", values, n=800, seed=3)
    dg = diagnose(ds, "linear", "high", fit=fit_local(ds), **SMALL)
    assert sorted(dg["effects"]) == ["cubic_stiffness", "sensor_delay"]
    assert dg["model"] == "linear+cubic_stiffness+sensor_delay"
    assert dg["gap"]["shrink"] > 0.9
