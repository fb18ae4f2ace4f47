"""The noise floor from the part of the residual the input cannot explain
(:mod:`pipeline.diagnose.explained`): right under coloured noise, and model error still found."""

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from pipeline.diagnose import explained, gap
from pipeline.models import get_model

FS, N = 250.0, 3000
THETA = np.array([1.0, 20.0, 6680.0])


def force(rng) -> np.ndarray:
    b, a = signal.butter(4, 40 / (FS / 2))
    return signal.lfilter(b, a, rng.standard_normal(N)) * 10.0


def coloured(kind: str, rng, n: int = N) -> np.ndarray:
    w = rng.standard_normal(n)
    if kind == "white":
        return w
    if kind == "ar1":  # AR(1), coefficient 0.5 (the mild case) and 0.9
        return signal.lfilter([1.0], [1.0, -0.5], w)
    if kind == "ar1_strong":
        return signal.lfilter([1.0], [1.0, -0.9], w)
    f = np.fft.rfftfreq(n)  # pink: density 1/f
    s = np.fft.rfft(w)
    s[1:] /= np.sqrt(f[1:])
    s[0] = 0.0
    return np.fft.irfft(s, n)


def truth_with(extra, u: np.ndarray) -> np.ndarray:
    """An independent simulation (scipy's adaptive RK45, linear input interpolation) of the linear
    oscillator with one more force term ``extra(x, v)``."""
    t = np.arange(N) / FS
    m, c, k = THETA

    def rhs(tt, s):
        return [s[1], (np.interp(tt, t, u) - c * s[1] - k * s[0] - extra(s[0], s[1])) / m]

    return solve_ivp(rhs, (0, t[-1]), [0.0, 0.0], t_eval=t, max_step=0.25 / FS, rtol=1e-8).y[0]


@pytest.mark.parametrize("kind", ["white", "ar1", "ar1_strong", "pink"])
def test_a_correct_model_under_coloured_noise_reads_the_true_floor(kind):
    rng = np.random.default_rng(11)
    u = force(rng)
    clean = get_model("linear").simulate(THETA, u, 1 / FS)
    noise = coloured(kind, rng)
    noise *= 0.1 * np.std(clean) / np.std(noise)
    y = clean + noise
    true_floor = 100.0 * np.mean(noise**2) / np.var(y)
    est = gap.noise_floor(y, y - clean, FS, input=u)
    assert not est["input_correlated"]
    assert est["floor"] == pytest.approx(true_floor, rel=1e-9)
    spectral = min(est["from_output"], est["from_residual"])
    if kind in ("ar1_strong", "pink"):  # what the spectral estimate alone gets wrong
        assert spectral < 0.3 * true_floor
    assert spectral == pytest.approx(gap.noise_floor(y, y - clean, FS)["floor"])


def test_the_test_keeps_its_size_under_ar_noise():
    """Nulls under AR(1) 0.9 noise: GLS rejects at about its level (tested at 5 %, where a broken
    whitening shows), plain OLS would reject nearly always."""
    rejected = 0
    for seed in range(30):
        rng = np.random.default_rng(100 + seed)
        u = force(rng)
        y_hat = get_model("linear").simulate(THETA, u, 1 / FS)
        e = coloured("ar1_strong", rng) * 0.1 * np.std(y_hat)
        rejected += explained.input_correlation(u, y_hat, e, FS)["p_value"] < 0.05
    assert rejected <= 5  # 30 x 5 % expected 1.5; 6 or more has probability < 1 %


@pytest.mark.parametrize(
    "name, extra",
    [
        ("cubic_stiffness", lambda x, v: 6680.0 * 0.3 * x**3 / 2.3e-3**2),
        ("coulomb_friction", lambda x, v: 0.5 * np.tanh(v / 0.01)),
    ],
)
def test_model_error_is_input_correlated_even_under_pink_noise(name, extra):
    rng = np.random.default_rng(5)
    u = force(rng)
    lin = get_model("linear").simulate(THETA, u, 1 / FS)
    y_true = truth_with(extra, u)
    noise = coloured("pink", rng)
    noise *= 0.1 * np.std(y_true) / np.std(noise)
    y = y_true + noise
    est = gap.noise_floor(y, y - lin, FS, input=u)
    mse = 100.0 * np.mean((y - lin) ** 2) / np.var(y)
    assert est["input_correlated"] and est["p_value"] < 1e-6
    assert est["floor"] < 0.5 * mse  # the gap stays visible


def test_lags_and_whitener_against_slow_references():
    x = np.arange(1.0, 8.0)
    lagged = explained._lagged(x, 3)
    slow = np.array([[x[i - j] if i - j >= 0 else 0.0 for j in range(3)] for i in range(x.size)])
    np.testing.assert_array_equal(lagged, slow)
    rng = np.random.default_rng(0)
    r = signal.lfilter([1.0], [1.0, -0.6, 0.2], rng.standard_normal(200_000))
    w = explained._ar_whitener(r, 2)
    np.testing.assert_allclose(w, [1.0, -0.6, 0.2], atol=0.01)


def test_short_records_fall_back_to_the_spectral_floor_and_direct_calls_say_why():
    rng = np.random.default_rng(1)
    n = explained.min_samples_for_test() - 1
    u, e = rng.standard_normal(n), rng.standard_normal(n)
    y = u + e
    est = gap.noise_floor(y, e, FS, input=u)
    assert "input_correlated" not in est
    with pytest.raises(ValueError, match=f"{n} samples is too short"):
        explained.input_correlation(u, u, e, FS)


def test_a_residual_the_input_does_not_explain_sets_the_floor_under_red_noise():
    """The floor of one record from two models' residuals under AR(1) 0.9 noise: the linear model
    misses a cubic spring (input-correlated: only the spectral estimate, far too low), the right
    model leaves the noise. The combined floor is the measured noise, not the smaller number."""
    rng = np.random.default_rng(7)
    u = force(rng)
    k3 = 6680.0 * 0.3 / 2.3e-3**2
    y_true = truth_with(lambda x, v: k3 * x**3, u)
    noise = coloured("ar1_strong", rng)
    noise *= 0.1 * np.std(y_true) / np.std(noise)
    y = y_true + noise
    true_floor = 100.0 * np.mean(noise**2) / np.var(y)
    wrong = gap.noise_floor(y, y - get_model("linear").simulate(THETA, u, 1 / FS), FS, input=u)
    right = gap.noise_floor(y, noise, FS, input=u)
    assert wrong["input_correlated"] and wrong["floor"] < 0.3 * true_floor
    assert not right["input_correlated"] and right["floor"] == pytest.approx(true_floor)
    assert gap.combined_floor([wrong, right]) == right["floor"]
    # with no measured-noise estimate, the smallest upper bound, as before
    assert gap.combined_floor([wrong, {"floor": 9.0}]) == wrong["floor"]
    with pytest.raises(ValueError, match="no noise floor"):
        gap.combined_floor([])
