"""The diagnosis's protocol: held-out isolation, converged seeds, stable steps, graded verdicts."""

import numpy as np
import pytest

from pipeline.data import make_dataset
from pipeline.diagnose import core, diagnose, fit_local
from pipeline.diagnose.fitting import FitJob, FitResult
from tests.test_diagnose import DT, SMALL, linear_dataset

CUBIC = {"k3": 0.25 * 6680 / 1.2e-3**2}


def _recording(fit):
    """A FitFn that records every job it runs and its result, in order."""
    seen = []

    def run(jobs):
        out = fit(jobs)
        seen.extend(zip(jobs, out, strict=True))
        return out

    return run, seen


def _perturbed_heldout(ds, label="high"):
    """The same dataset with the held-out output changed beyond recognition (offset, tone, noise)."""
    out = ds.copy(deep=True)
    i = list(out.experiment.values).index(label)
    y = out["output"].values[i]
    rng = np.random.default_rng(99)
    t = np.arange(y.size)
    out["output"].values[i] = 3.0 * y + 5.0 * np.std(y) * (np.sin(0.05 * t) + rng.standard_normal(y.size))
    return out


def test_changing_the_heldout_output_changes_no_fit_and_no_choice():
    ds = linear_dataset("cubic_stiffness", CUBIC)
    other = _perturbed_heldout(ds)
    fit_a, seen_a = _recording(fit_local(ds))
    fit_b, seen_b = _recording(fit_local(other))
    a = diagnose(ds, "linear", "high", fit=fit_a, **SMALL)
    b = diagnose(other, "linear", "high", fit=fit_b, **SMALL)
    # the very same fits, in the same order, to the same parameters and training costs
    assert [j.key for j, _ in seen_a] == [j.key for j, _ in seen_b]
    for (ja, ra), (_jb, rb) in zip(seen_a, seen_b, strict=True):
        np.testing.assert_array_equal(ra.best, rb.best, err_msg=ja.key)
        assert ra.best_cost == rb.best_cost
        assert ra.mse["low"] == rb.mse["low"] and ra.mse["mid"] == rb.mse["mid"]
    # the same choice, on the same training figures
    assert a["effect"] == b["effect"] == "cubic_stiffness"
    assert a["chosen_by"] == b["chosen_by"]
    assert a["chosen_by"]["on"] == "training data only"
    assert a["refit"]["params"] == b["refit"]["params"]
    assert a["baseline"]["params"] == b["baseline"]["params"]
    assert (
        a["fits"]["round1/cubic_stiffness"]["criterion"] == b["fits"]["round1/cubic_stiffness"]["criterion"]
    )
    # only the held-out report moves
    assert a["gap"]["before"] != b["gap"]["before"]
    assert a["gap"]["after"] != b["gap"]["after"]
    assert b["gap"]["after"] > 100 * a["gap"]["after"]


@pytest.mark.parametrize("criterion", ["fpe", "cv"])
def test_the_choice_is_recorded_with_its_criterion_values(criterion):
    from pipeline.models import get_model

    ds = linear_dataset("cubic_stiffness", CUBIC)
    dg = diagnose(ds, "linear", "high", fit=fit_local(ds), criterion=criterion, **SMALL)
    ch = dg["chosen_by"]
    assert ch["training_experiments"] == ["low", "mid"]
    assert (
        ch["best"]
        == "cubic_stiffness"
        == min((e for e, v in ch["values"].items() if v is not None), key=lambda e: ch["values"][e])
    )
    rec = dg["fits"]["round1/cubic_stiffness"]
    k = int(np.argmin(rec["train_cost"]))
    assert ch["values"]["cubic_stiffness"] == pytest.approx(rec["criterion"][k])
    if criterion == "cv":
        # the sum of the fold fits' validation MSEs
        assert ch["folds"] == [{"validate": "low", "fit_on": ["mid"]}, {"validate": "mid", "fit_on": ["low"]}]
        assert "cross-validation" in ch["criterion"]
    else:
        # Akaike's FPE of the training cost, N_eff summed over the training experiments, each
        # deflated by its residual's lag-one autocorrelation; recomputed here from the refit itself
        assert ch["folds"] == [] and "final prediction error" in ch["criterion"]
        model, theta = get_model("linear+cubic_stiffness"), np.array(list(dg["refit"]["params"].values()))
        n_eff = 0.0
        for lab in ("low", "mid"):
            one = ds.sel(experiment=lab)
            e = one["output"].values - model.simulate(
                theta, one["input"].values, DT, substeps=rec["substeps"]
            )
            e = e - e.mean()
            rho = (e[1:] @ e[:-1]) / (e @ e)
            n_eff += e.size * (1 - rho) / (1 + rho)
        cost = min(rec["train_cost"])
        assert rec["criterion"][k] == pytest.approx(cost * (n_eff + 4) / (n_eff - 4), rel=1e-6)
    # the strength is the share of the reference's gap above the criterion floor
    share = (ch["reference"]["value"] - ch["values"]["cubic_stiffness"]) / (
        ch["reference"]["value"] - ch["floor"]
    )
    assert dg["strength"]["share_of_training_gap"] == pytest.approx(share)
    assert share > 0.9
    assert dg["rounds"][0]["ablation"]["refuted"] is True
    assert dg["fits"]["baseline"]["converged"] is True
    assert dg["verdict_help"] == core.VERDICT_HELP["effect"]


# --------------------------------------------------------------------------------------------------
# pieces


def test_robust_spread_ignores_one_stuck_seed():
    from statistics import NormalDist

    normal = 1.0 / NormalDist().inv_cdf(0.75)  # 1.4826: the MAD of a normal sample is 0.6745 sigma
    assert core.robust_spread([1.0, 2.0, 3.0, 100.0]) == pytest.approx(normal * 1.0)
    assert core.robust_spread([5.0]) == 0.0
    assert core.robust_spread([2.0, np.inf, 4.0]) == pytest.approx(normal * 1.0)


def test_credited_needs_the_ablation_to_stay_above_the_candidate():
    assert core.credited(candidate=0.1, ablation=5.0, margin=1.0)
    assert not core.credited(candidate=0.1, ablation=0.9, margin=1.0)


def _fake_result(job: FitJob, cost: float) -> FitResult:
    pop = np.tile(job.fixed, (job.pop_size, 1))
    return FitResult(
        key=job.key,
        model=job.model,
        param_names=job.param_names,
        experiments=job.experiments,
        best=job.fixed.copy(),
        best_cost=cost,
        population=pop,
        costs=np.full(job.pop_size, cost),
        history=np.array([cost]),
        n_evals=1,
        wall_time=0.0,
        mse={},
    )


def _bare_diagnosis(fit, **overrides):
    ds = linear_dataset(None, None, n=300)
    settings = dict(
        key_prefix="",
        seed=0,
        pop_size=6,
        F=0.5,
        CR=0.9,
        strategy="rand1bin",
        hold="zoh",
        polish=False,
        agree_rtol=1e-3,
        max_extensions=2,
        step_tol=0.1,
        max_substeps=8,
        criterion="fpe",
    )
    settings.update(overrides)
    return core._Diagnosis(ds, "linear", "high", fit, settings, lambda msg: None)


def test_converge_extends_disagreeing_seeds_until_they_agree_or_stall():
    # seed 0 is at 1.0; seed 1 improves to 1.0 on its first extension; seed 2 never moves (stalls)
    costs = {"g/s0": 1.0, "g/s1": 3.0, "g/s1/x1": 1.0, "g/s2": 4.0, "g/s2/x1": 4.0}

    def fit(jobs):
        return [_fake_result(j, costs[j.key]) for j in jobs]

    fit_rec, seen = _recording(fit)
    d = _bare_diagnosis(fit_rec)
    spec = core._Spec(
        "linear",
        ("m", "c", "k"),
        np.array([0.1, 2, 668]),
        np.array([10, 200, 66800]),
        np.ones(3, bool),
        np.array([1.0, 20.0, 6680.0]),
    )
    jobs = [d.job(f"g/s{k}", spec, d.train, 5, None, 1) for k in range(3)]
    grp = core._converge(d, {"g": (spec, jobs)}, 1)["g"]
    assert [j.key for j, _ in seen] == ["g/s0", "g/s1", "g/s2", "g/s1/x1", "g/s2/x1"]
    assert grp.agreeing == [0, 1] and not grp.converged and grp.extensions == 1
    assert [r.best_cost for r in grp.seeds] == [1.0, 1.0, 4.0]
    # the continuation starts from the seed's own population, not a fresh one
    assert seen[3][0].init is not None and seen[3][0].init.shape == (6, 3)


def test_step_check_flags_an_unstable_integration_on_the_heldout_input():
    d = _bare_diagnosis(None)
    spec = core._Spec("linear", ("m", "c", "k"), np.zeros(3), np.ones(3) * 1e9, np.ones(3, bool), np.zeros(3))
    stiff = np.array([1.0, 20.0, 6680.0])
    ok = core._Group(
        "g", spec, [_fake_result(d.job("a", replace_fixed(spec, stiff), d.train, 1, None, 1), 1.0)], 1
    )
    assert core._check_step(d, ok)
    assert ok.step["change"]["high"] < d.step_tol
    # k large enough that one RK4 step per sample is beyond the stability limit (h omega > 2.8)
    wild = np.array([1.0, 20.0, (3.0 / d.dt) ** 2])
    bad = core._Group(
        "g", spec, [_fake_result(d.job("b", replace_fixed(spec, wild), d.train, 1, None, 1), 1.0)], 1
    )
    assert not core._check_step(d, bad)
    assert bad.step["change"]["high"] > 1e3  # diverging (inf once past the guard)
    assert bad.step["ok"] is False and bad.step["diverges_at_max_substeps"] is False
    bad.substeps = 2  # h omega = 1.5: stable, though not yet accurate
    core._check_step(d, bad)
    assert np.isfinite(bad.step["change"]["high"]) and bad.step["substeps"] == [2, 4]


def replace_fixed(spec, vec):
    return core._Spec(spec.name, spec.names, spec.lower, spec.upper, spec.free, np.asarray(vec, float))


def test_no_gap_on_training_data_says_none_with_its_meaning():
    ds = linear_dataset(None, None, seed=1)
    dg = diagnose(ds, "linear", "high", fit=fit_local(ds), **SMALL)
    assert dg["effect"] == "none"
    assert dg["chosen_by"]["significant"] is False
    assert dg["verdict_help"] == core.VERDICT_HELP["none"]
    assert dg["strength"]["share_of_training_gap"] is None


def test_refuses_an_empty_candidate_list():
    rng = np.random.default_rng(0)
    ds = make_dataset(
        {"a": rng.standard_normal(200), "b": rng.standard_normal(200)},
        {"a": rng.standard_normal(200), "b": rng.standard_normal(200)},
        250.0,
        "force",
        "displacement",
    )
    with pytest.raises(ValueError, match="candidates is empty"):
        diagnose(ds, "linear", "b", fit=fit_local(ds), candidates=[])


def test_one_sensitivity_routine_serves_the_diagnosis():
    from pipeline import uncertainty
    from pipeline.diagnose import gap
    from pipeline.models import get_model

    rng = np.random.default_rng(8)
    theta = np.array([1.0, 20.0, 6680.0])
    sim = get_model("linear").simulate
    recs = []
    for n, a in ((300, 3.0), (200, 9.0)):
        u = rng.standard_normal(n) * a
        recs.append(("e", u, sim(theta, u, 0.004) + 1e-5 * rng.standard_normal(n)))
    free = np.array([True, False, True])
    J = gap.sensitivity_matrix(sim, theta, free, recs, 0.004)
    blocks = [
        uncertainty.sensitivity_matrix("linear", theta, u, 0.004, free=free)
        * theta[free]
        / np.sqrt(y.size * np.var(y))
        for _, u, y in recs
    ]
    np.testing.assert_allclose(J, np.vstack(blocks), rtol=1e-12)
    # absolute sensitivities with the caller's own step: d y / d k at k, by a 1 % step, agrees to the
    # step's truncation error
    J_abs = gap.sensitivity_matrix(
        sim, theta, [False, False, True], recs[:1], 0.004, relative=False, steps=[66.8]
    )
    dk = np.array([0.0, 0.0, 1e-3])
    ref = (sim(theta + dk, recs[0][1], 0.004) - sim(theta - dk, recs[0][1], 0.004)) / 2e-3
    w = 1.0 / np.sqrt(recs[0][2].size * np.var(recs[0][2]))
    err = np.linalg.norm(J_abs[:, 0] - ref * w) / np.linalg.norm(ref * w)
    assert 1e-5 < err < 5e-3  # the 1 % step's truncation error: the given step is the one taken
    J_fine = gap.sensitivity_matrix(sim, theta, [False, False, True], recs[:1], 0.004, relative=False)
    assert np.linalg.norm(J_fine[:, 0] - ref * w) < 1e-5 * np.linalg.norm(ref * w)


def test_one_training_experiment_chooses_by_final_prediction_error():
    from pipeline.models import get_model

    ds = linear_dataset("cubic_stiffness", CUBIC).sel(experiment=["mid", "high"])
    dg = diagnose(ds, "linear", "high", fit=fit_local(ds), **SMALL)
    ch = dg["chosen_by"]
    assert ch["folds"] == [] and "final prediction error" in ch["criterion"]
    assert dg["effect"] == "cubic_stiffness"
    # the criterion recomputed from the stored fit: C (N_eff + k) / (N_eff - k)
    rec = dg["fits"]["round1/cubic_stiffness"]
    model = get_model(rec["model"])
    p = np.array([rec["params"][n] for n in model.param_names])
    u, y = ds["input"].sel(experiment="mid").values, ds["output"].sel(experiment="mid").values
    r = y - model.simulate(p, u, 0.004, substeps=rec["substeps"])
    n_eff, k = core._n_eff(r), 4
    best = int(np.argmin(rec["train_cost"]))
    expect = rec["train_cost"][best] * (n_eff + k) / (n_eff - k)
    assert ch["values"]["cubic_stiffness"] == pytest.approx(expect, rel=1e-9)
    assert rec["train_cost"][best] == pytest.approx(100 * np.mean(r**2) / np.var(y), rel=1e-9)


def test_a_poorly_converged_reference_cannot_veto_a_refit_at_the_floor():
    spec = core._Spec("linear", ("m", "c", "k"), np.zeros(3), np.ones(3), np.ones(3, bool), np.zeros(3))
    job = FitJob(
        "k", "linear", ("m", "c", "k"), np.zeros(3), np.ones(3), np.ones(3, bool), np.zeros(3), ("a",)
    )
    # reference: two seeds agree at 1.0, two are stuck far away (3 and 9); candidate at the floor
    ref = core._Group("ref", spec, [_fake_result(job, c) for c in (1.0, 1.0, 3.0, 9.0)], 1, agreeing=[0, 1])
    ref.crit = [1.0, 1.0, 5.0, 9.0]
    assert ref.value == 1.0 and ref.spread == 0.0  # the stuck seeds widen nothing
    cand = core._Group("c", spec, [_fake_result(job, c) for c in (0.1, 0.1)], 1, agreeing=[0, 1])
    cand.crit = [0.11, 0.11]
    out = core.acceptance(ref.value, ref.spread, cand.value, cand.spread, 0.1, min_gain=0.5, gap_factor=1.5)
    assert out["passed"] and out["significant"]
    assert out["margin"] == pytest.approx(0.5 * 0.9)
    assert out["strength"] == pytest.approx(0.89 / 0.9)
    # with the plain standard deviation over every seed the margin would be 3 x 3.8 and veto it
    assert 3 * np.std(ref.crit, ddof=1) > ref.value - cand.value
    # graded: a gain of less than half the gap is not enough, and no gap is no verdict
    half = core.acceptance(1.0, 0.0, 0.6, 0.0, 0.1, min_gain=0.5, gap_factor=1.5)
    assert not half["passed"] and half["strength"] == pytest.approx(0.4 / 0.9)
    flat = core.acceptance(0.12, 0.0, 0.1, 0.0, 0.1, min_gain=0.5, gap_factor=1.5)
    assert not flat["significant"] and not flat["passed"]


def test_a_fit_that_diverges_at_every_step_is_reported_diverged_without_refits():
    # every job "finds" a linear model with negative damping: it grows on every input, at any step
    wild = np.array([1.0, -400.0, 6680.0])

    def fit(jobs):
        return [_fake_result(replace_job(j, wild), 1.0) for j in jobs]

    fit_rec, seen = _recording(fit)
    d = _bare_diagnosis(fit_rec, fold_generations=3, criterion="cv")
    spec = core._Spec("linear", ("m", "c", "k"), np.full(3, -1e3), np.full(3, 1e5), np.ones(3, bool), wild)
    grp = core._fit_groups(d, "t", {"g": (spec, [None, None])}, 3, 1)["g"]
    assert grp.diverged and grp.status == "diverged"
    assert grp.step["finite"] is False and grp.step["diverges_at_max_substeps"] is True
    assert grp.record()["status"] == "diverged"
    # two seeds, no refit at more substeps (it could not help), then the cross-validation refits
    keys = [j.key for j, _ in seen]
    assert keys[:2] == ["t/g/s0", "t/g/s1"] and not any("/ss" in k for k in keys)


def replace_job(job, vec):
    from dataclasses import replace

    return replace(job, fixed=np.asarray(vec, float))


def _pink(rng, n: int) -> np.ndarray:
    """1/f (pink) noise of unit variance, by shaping white noise in the frequency domain."""
    f = np.fft.rfftfreq(n)
    spec = np.fft.rfft(rng.standard_normal(n))
    spec[1:] /= np.sqrt(f[1:])
    spec[0] = 0.0
    x = np.fft.irfft(spec, n)
    return x / np.std(x)


def test_a_correct_model_under_pink_noise_says_none():
    """The nominal is right and the noise is 1/f: the residual holds nothing the input explains,
    so the floor is the residual itself (the spectral estimate alone reads it about 3x too low
    and would call the noise a gap)."""
    from pipeline.diagnose import gap
    from pipeline.models import get_model
    from tests.test_diagnose import DT, FS, THETA

    rng = np.random.default_rng(21)
    inputs, outputs = {}, {}
    for lab, a in (("low", 3.0), ("mid", 6.0), ("high", 9.92)):
        u = rng.standard_normal(600) * a
        clean = get_model("linear").simulate(THETA, u, DT, substeps=4)
        inputs[lab], outputs[lab] = u, clean + 0.05 * np.std(clean) * _pink(rng, u.size)
    ds = make_dataset(inputs, outputs, FS, "force", "displacement")
    dg = diagnose(ds, "linear", "high", fit=fit_local(ds), **{**SMALL, "pop_size": 30})
    assert dg["effect"] == "none" and dg["effects"] == []
    y = outputs["high"]
    spectral = gap.noise_floor(y, None, FS)["floor"]
    assert dg["gap"]["floor"] > 2.0 * spectral  # the floor the verdict used is not the spectral one


def test_an_undefined_final_prediction_error_is_refused_by_name():
    """One training experiment of a slow, smooth drive: the nominal's residual is a smooth misfit
    whose lag-one autocorrelation leaves fewer effective samples than free parameters, so Akaike's
    FPE is undefined. The diagnosis says so (it used to call every candidate diverged)."""
    from pipeline.models import get_model

    fs, n = 250.0, 400
    t = np.arange(n) / fs
    truth = get_model("linear+cubic_stiffness")
    p = np.array([1.0, 20.0, 6680.0, CUBIC["k3"]])
    ins, outs = {}, {}
    for lab, a in (("mid", 6.0), ("high", 9.92)):
        u = a * (np.sin(2 * np.pi * 0.7 * t) + 0.3 * np.sin(2 * np.pi * 1.9 * t))
        ins[lab], outs[lab] = u, truth.simulate(p, u, 1 / fs, substeps=4)
    ds = make_dataset(ins, outs, fs, "force", "displacement")
    with pytest.raises(core.Undecidable, match=r"FPE on the one training experiment 'mid' is undefined"):
        diagnose(ds, "linear", "high", fit=fit_local(ds), **SMALL)


def test_an_undefined_fpe_over_several_training_experiments_names_cross_validation():
    """The same smooth drive at three levels, two to train: FPE is refused with the way out named,
    and cross-validation across the two training levels then decides (and finds the cubic)."""
    from pipeline.models import get_model

    fs, n = 250.0, 400
    t = np.arange(n) / fs
    truth = get_model("linear+cubic_stiffness")
    p = np.array([1.0, 20.0, 6680.0, CUBIC["k3"]])
    ins, outs = {}, {}
    for lab, a in (("low", 3.0), ("mid", 6.0), ("high", 9.92)):
        u = a * (np.sin(2 * np.pi * 0.7 * t) + 0.3 * np.sin(2 * np.pi * 1.9 * t))
        ins[lab], outs[lab] = u, truth.simulate(p, u, 1 / fs, substeps=4)
    ds = make_dataset(ins, outs, fs, "force", "displacement")
    with pytest.raises(
        core.Undecidable, match=r"training experiments \['low', 'mid'\].*diagnose\.criterion=cv"
    ):
        diagnose(ds, "linear", "high", fit=fit_local(ds), **SMALL)
    dg = diagnose(ds, "linear", "high", fit=fit_local(ds), criterion="cv", **SMALL)
    assert "cross-validation" in dg["chosen_by"]["criterion"] and dg["effect"] == "cubic_stiffness"


def test_a_training_gap_of_a_third_over_its_floor_names_the_effect():
    """A weak cubic spring leaves the nominal's FPE about 1.3 times its floor (the floor is measured
    on the same residuals, so the no-effect sets of the blind study stay within 1.11): significant at
    the default gap factor 1.2, and `none` at the former 1.5."""
    ds = linear_dataset("cubic_stiffness", {"k3": 0.008 * 6680 / 1.2e-3**2}, n=1500)
    dg = diagnose(ds, "linear", "high", fit=fit_local(ds), **SMALL)
    ch = dg["chosen_by"]
    assert 1.2 < ch["reference"]["value"] / ch["floor"] < 1.5
    assert dg["effect"] == "cubic_stiffness" and ch["significant"] is True
    strict = diagnose(ds, "linear", "high", fit=fit_local(ds), gap_factor=1.5, **SMALL)
    assert strict["effect"] == "none" and strict["chosen_by"]["significant"] is False


def test_a_weighted_heldout_is_simulated_from_its_start_and_scored_on_its_weighted_samples():
    """A held-out score window (weights 0, then 1: the Keio validation part after its estimation
    part) is judged on the weighted samples alone: what the unweighted stretch measured is never
    read, however wrong, and the training choice is unchanged."""
    from pipeline.data import records
    from pipeline.models import get_model
    from tests.test_diagnose import FS

    recs = records(linear_dataset("cubic_stiffness", CUBIC))
    inputs = {r.label: r.input for r in recs}
    n = inputs["high"].size
    w = np.r_[np.zeros(n // 2), np.ones(n - n // 2)]
    outputs = {r.label: r.output for r in recs}
    y = outputs["high"]
    nonsense = y.copy()
    nonsense[: n // 2] = 40.0 * np.std(y) * np.sin(0.05 * np.arange(n // 2))  # never scored
    runs = []
    for held in (y, nonsense):
        ds = make_dataset(inputs, {**outputs, "high": held}, FS, "force", "displacement", weights={"high": w})
        runs.append(diagnose(ds, "linear", "high", fit=fit_local(ds), **SMALL))
    a, b = runs
    assert a["effect"] == b["effect"] == "cubic_stiffness"
    assert a["gap"] == b["gap"] and a["baseline"] == b["baseline"] and a["refit"] == b["refit"]
    # the held-out figure is the baseline's weighted MSE, simulated from the record's start
    base = b["baseline"]
    p = np.array([base["params"][k] for k in ("m", "c", "k")])
    model = get_model("linear")
    on_window = float(model.cost(p, inputs["high"], nonsense, DT, weight=w, substeps=base["substeps"]))
    np.testing.assert_allclose(base["mse"]["high"], on_window, rtol=1e-9)
    # ... and the unweighted figures of the two records differ: a check that reads them can fail
    whole = [float(model.cost(p, inputs["high"], r, DT, substeps=base["substeps"])) for r in (y, nonsense)]
    assert abs(whole[0] - whole[1]) > 1.0
    assert b["gap"]["floor"] < b["gap"]["after"] < b["gap"]["before"]
