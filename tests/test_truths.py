"""The blind study's hidden truths (pipeline/diagnose/truths.py): their integrator against the
package's models where the equations coincide and against scipy, the exact delay, the inputs and
noises, reproducibility, and independence from the effect library's kernel."""

import ast
import inspect

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pipeline.diagnose import blind, truths
from pipeline.models import get_model

FS = 250.0
DT = 1.0 / FS
LIN = np.array([1.1, 18.0, 7000.0])
BW = np.array([0.9, 22.0, 1.6, -1.4, 6300.0])


def _input(n, seed=0, rms=9.92, top=40.0):
    return truths.multisine(n, FS, rms, (0.5, top), np.random.default_rng(seed))


@pytest.mark.parametrize(("nominal", "theta"), [("linear", LIN), ("boucwen", BW)])
def test_the_nominal_truth_is_the_package_model_where_the_equations_coincide(nominal, theta):
    n = 250
    u = _input(n, 1)(np.arange(n) * DT)
    # the same continuous input on both sides: straight lines between the samples (the linear hold)
    ref = get_model(nominal).simulate(theta, u, DT, substeps=64, hold="linear")
    out = truths.Truth(nominal, theta).simulate(truths.Sampled(u, DT, "linear"), n, DT, substeps=64)
    assert np.max(np.abs(out - ref)) < 1e-10 * np.std(ref)  # the same equations, the same step
    # and converged: half the step moves the output by little (Bouc-Wen's |v| kinks cost order)
    half = truths.Truth(nominal, theta).simulate(truths.Sampled(u, DT, "linear"), n, DT, substeps=32)
    assert np.max(np.abs(half - ref)) < 1e-5 * np.std(ref)
    # every mechanism at its off value is the nominal too
    off = truths.Truth(nominal, theta, "hardening", {"k3": 0.0, "k5": 0.0})
    np.testing.assert_allclose(off.simulate(truths.Sampled(u, DT, "linear"), n, DT), half, rtol=0, atol=1e-15)


def _reference(truth: truths.Truth, u, n: int, tau: float = 0.0) -> np.ndarray:
    """solve_ivp (DOP853, rtol 1e-11) of the truth's right-hand side on the continuous input,
    read by its dense output at ``t_i - tau``."""
    p = truth.vector()
    code = truths._CODE[truth.law]
    bw = truth.nominal == "boucwen"

    def rhs(t, y):
        dy = np.empty(5)
        truths._rhs(y, float(u(np.array([t]))[0]), p, code, bw, dy)
        return dy

    t_end = (n - 1) * DT
    sol = solve_ivp(
        rhs, (0.0, t_end), np.zeros(5), method="DOP853", rtol=1e-11, atol=1e-14, dense_output=True
    )
    t = np.arange(n) * DT - tau
    out = np.zeros(n)
    out[t >= 0] = sol.sol(t[t >= 0])[0]
    return out


@pytest.mark.parametrize(
    ("nominal", "law", "params"),
    [
        ("linear", "lugre", {"Fc": 1.0, "Fs": 1.3, "vs": 0.02, "sigma0": 4e4, "sigma1": 2.0}),
        ("linear", "chain", {"m2": 0.08, "k12": 0.08 * 200.0**2, "c12": 2 * 0.03 * 0.08 * 200.0}),
        ("boucwen", "bw_n", {"n": 2.6}),
        ("boucwen", "hertz", {"Kc": 3e4, "gap": -0.6e-3, "lam": 2.0}),
    ],
)
def test_the_truth_integrator_against_scipy(nominal, law, params):
    n = 150
    u = _input(n, 2, top=30.0)
    truth = truths.Truth(nominal, LIN if nominal == "linear" else BW, law, params)
    out = truth.simulate(u, n, DT)
    ref = _reference(truth, u, n)
    # the kinks of |v| (velocity reversals) and of a contact cost RK4 its order there: at 32 steps
    # per sample the error is a few 1e-6 of the output's RMS, four orders below a 2 % noise
    assert np.max(np.abs(out - ref)) < 2e-5 * np.std(ref)
    assert np.std(out - truths.Truth(truth.nominal, truth.theta).simulate(u, n, DT)) > 1e-3 * np.std(ref)


def test_the_sensor_delay_is_exact_in_continuous_time():
    n, tau = 150, 1.37 * DT
    u = _input(n, 3)
    delayed = truths.Truth("linear", LIN, "delay", {"tau": tau}).simulate(u, n, DT)
    ref = _reference(truths.Truth("linear", LIN), u, n, tau)
    assert np.max(np.abs(delayed - ref)) < 1e-7 * np.std(ref)
    assert delayed[0] == 0.0 and delayed[1] == 0.0  # at rest until t = tau


def test_inputs_and_noise_have_the_stated_statistics():
    rng = np.random.default_rng(4)
    ms = truths.multisine(1000, FS, 3.0, (0.5, 40.0), rng)
    t = np.arange(1000) * DT
    assert np.sqrt(np.mean(ms(t) ** 2)) == pytest.approx(3.0, rel=1e-12)
    assert ms.freqs.min() >= 0.5 and ms.freqs.max() <= 40.0
    np.testing.assert_allclose(ms.freqs * 1000 / FS, np.round(ms.freqs * 1000 / FS))  # on the record's lines
    g = truths.filtered_gaussian(1000, FS, 2.0, 30.0, rng)
    np.testing.assert_allclose(g(t), g.u, atol=1e-12)  # the spline passes through the samples
    assert np.sqrt(np.mean(g.u**2)) == pytest.approx(2.0)
    e = truths.coloured_noise("ar1", 20000, rng, phi=0.8)
    assert np.corrcoef(e[1:], e[:-1])[0, 1] == pytest.approx(0.8, abs=0.02)
    assert np.var(e) == pytest.approx(1.0, rel=0.1)
    pink = truths.coloured_noise("pink", 2**14, rng)
    f = np.fft.rfftfreq(pink.size)[1:]
    slope = np.polyfit(np.log(f), np.log(np.abs(np.fft.rfft(pink)[1:]) ** 2), 1)[0]
    assert slope == pytest.approx(-1.0, abs=0.1)


def test_blind_datasets_are_reproducible_by_seed_and_hide_every_mechanism_visibly():
    labels_all = truths.TRUTH_LABELS["boucwen"]
    kw = dict(nominal="boucwen", n_samples=300, none_fraction=0.0)
    dss, labels = blind.make_blind_datasets(len(labels_all), seed=5, **kw)
    assert sorted(lab["effect"] for lab in labels) == sorted(labels_all)
    for ds, lab in zip(dss, labels, strict=True):
        assert np.all(np.isfinite(ds["output"].values))
        if lab["effect"] != "sensor_delay":
            # seen on the held-out level, and on the training levels the diagnosis chooses on, unless
            # the severity reached its cap; weakened only as far as training still shows it
            at_cap = lab["severity"] == truths.SEVERITY_CAP[lab["effect"]]
            assert lab["visibility"] >= 2.0 or at_cap
            assert lab["train_visibility"] >= 1.0 or at_cap
            assert lab["visibility"] <= 40.0 or lab["train_visibility"] <= 1.5
        assert "effect" not in ds.attrs and lab["noise"] in ("white", "ar1", "pink")
    again, labels_again = blind.make_blind_datasets(len(labels_all), seed=5, **kw)
    for a, b in zip(dss, again, strict=True):
        np.testing.assert_array_equal(a["output"].values, b["output"].values)
    assert labels_again == labels
    other, _ = blind.make_blind_datasets(len(labels_all), seed=6, **kw)
    assert not np.array_equal(other[0]["input"].values, dss[0]["input"].values)


def test_the_blind_truths_do_not_use_the_effect_library_kernel():
    tree = ast.parse(inspect.getsource(truths))
    imported = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    imported += [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not any(m and m.startswith("pipeline") for m in imported)
    # blind.py takes only the vocabulary from the effect library, and simulates nothing through it
    src = ast.parse(inspect.getsource(blind))
    used = {
        n.attr
        for n in ast.walk(src)
        if isinstance(n, ast.Attribute) and getattr(n.value, "id", "") == "effects"
    }
    assert used <= {"FAMILIES", "VERDICTS"}
    names = {n.id for n in ast.walk(src) if isinstance(n, ast.Name)}
    assert not names & {"get_model", "get_augmented", "superset_simulate"}


def test_a_mechanism_the_library_cannot_express_is_answered_by_unknown():
    res = [
        {"truth": "contact", "diagnosis": {"effect": "unknown", "gap": {}}},
        {"truth": "contact", "diagnosis": {"effect": "cubic_stiffness", "gap": {"shrink": 0.4}}},
        {"truth": "none", "diagnosis": {"effect": "none", "gap": {}}},
    ]
    s = blind.score_blind(res, expressible=("cubic_stiffness",))
    assert s["per_effect"]["contact"]["correct"] == 1 and s["top1_accuracy"] == pytest.approx(2 / 3)
    assert s["none_rate_on_none"] == 1.0 and s["false_positive_rate"] == 0.0
    assert (
        blind.score_blind(res, expressible=("cubic_stiffness", "contact"))["per_effect"]["contact"]["correct"]
        == 0
    )
