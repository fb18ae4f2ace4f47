"""The general Bouc-Wen model against eq. 11, a tight DOP853 reference and the Bouc-Wen benchmark."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pipeline import data, loaders
from pipeline.models import boucwen, boucwen_general, get_model, model_names
from pipeline.models.base import mse


def reference(p, u, dt):
    """DOP853 at rtol 1e-10, restarted at every sample with the input held (zero-order hold)."""
    m, c, k, k3, a, alpha, beta, n = p

    def rhs(t, y, f):
        x, v, z = y
        az = abs(z)
        pw = az ** (n - 1.0) if az > 0 else 0.0
        return [
            v,
            (f - c * v - k * x - k3 * x**3 - z) / m,
            a * v - alpha * abs(v) * z * pw - beta * v * az * pw,
        ]

    y = np.zeros(3)
    out = [0.0]
    for f in u[:-1]:
        y = solve_ivp(rhs, (0.0, dt), y, method="DOP853", rtol=1e-10, atol=1e-13, args=(f,)).y[:, -1]
        out.append(y[0])
    return np.array(out)


def test_registered():
    assert "boucwen_general" in model_names()
    model = get_model("boucwen_general")
    assert model is boucwen_general.MODEL
    assert model.param_names == ("m", "c", "k", "k3", "A", "alpha", "beta", "n")
    assert (model.input_kind, model.output_kind) == ("force", "displacement")


def test_n2_without_springs_is_eq11():
    rng = np.random.default_rng(0)
    u = rng.normal(0.0, 9.92, 1000)
    paper = np.array([boucwen.REFERENCE, [2.0, 10.0, 3.0, -1.0, 5000.0]])
    # [m, c, alpha, beta, A] -> [m, c, k=0, k3=0, A, alpha, beta, n=2]
    general = np.column_stack([paper[:, :2], np.zeros((2, 2)), paper[:, 4], paper[:, 2:4], np.full(2, 2.0)])
    assert np.allclose(general[0], boucwen_general.PAPER_REFERENCE)
    x_paper = boucwen.simulate(paper, u, 0.004)
    x_general = boucwen_general.simulate(general, u, 0.004)
    assert x_general.shape == (2, 1000)
    # same equations, different rounding (division by m against multiplication by 1/m)
    assert np.max(np.abs(x_general - x_paper)) <= 1e-12 * np.max(np.abs(x_paper))


@pytest.mark.parametrize(
    ("params", "dt", "rms", "substeps"),
    [
        # paper-like with a linear spring, cubic stiffness (k3 x^3 ~ k x at the peaks) and n = 1.5
        ([1.0, 20.0, 2000.0, 3e8, 6680.0, 1.5, -0.5, 1.5], 0.004, 9.92, 1),
        # n < 1: the |z|^(n-1) guard at z = 0 is crossed at every reversal
        ([1.0, 20.0, 1000.0, 0.0, 6680.0, 0.5, 0.5, 0.7], 0.004, 9.92, 1),
        # the Bouc-Wen benchmark's nominal system at its 750 Hz; its resonance needs 2 substeps
        (list(boucwen_general.BENCHMARK_NOMINAL), 1 / 750, 50.0, 2),
    ],
)
def test_against_dop853(params, dt, rms, substeps):
    u = np.random.default_rng(1).normal(0.0, rms, 250)
    ref = reference(np.array(params), u, dt)
    x = boucwen_general.simulate(np.array(params), u, dt, substeps=substeps)
    assert mse(ref, x) < 1e-3  # NMSE in percent


@pytest.mark.parametrize("n", [0.3, 0.5, 1.0, 1.5, 2.0, 3.0])
def test_no_nan_at_the_origin(n):
    p = boucwen_general.PAPER_REFERENCE.copy()
    p[7] = n
    dy = boucwen_general._rhs((0.0, 0.0, 0.0), (0.0,), p.reshape(-1, 1), 0)
    assert np.array_equal(dy, np.zeros(3))
    # at rest for a while, then driven: every step passes through z = 0
    u = np.r_[np.zeros(20), np.random.default_rng(2).normal(0.0, 9.92, 200)]
    x = boucwen_general.simulate(p, u, 0.004)
    assert np.isfinite(x).all() and np.all(x[:21] == 0.0)


def test_cost_is_inf_not_nan_when_diverging():
    u = np.random.default_rng(3).normal(0.0, 9.92, 300)
    ref = boucwen_general.simulate(boucwen_general.PAPER_REFERENCE, u, 0.004)
    bad = boucwen_general.PAPER_REFERENCE.copy()
    bad[0] = -1.0  # negative mass with a stiffness: unstable
    costs = boucwen_general.cost(np.array([boucwen_general.PAPER_REFERENCE, bad]), u, ref, 0.004)
    assert costs[0] == 0.0 and costs[1] == np.inf


def test_benchmark_mapping():
    p = boucwen_general.from_benchmark(2.0, 10.0, 5e4, 5e4, 1e3, 0.8, -1.1, 1.0)
    assert np.allclose(p, [2.0, 10.0, 5e4, 0.0, 5e4, 800.0, -1100.0, 1.0])
    assert np.array_equal(p, boucwen_general.BENCHMARK_NOMINAL)


@pytest.fixture(scope="module")
def benchmark_multisine():
    root = loaders.shared_data_root()
    if not (root / "boucwen_benchmark").is_dir():
        pytest.skip(f"shared data not found at {root}; set PIPELINE_SHARED_DATA")
    ds = loaders.boucwen_benchmark(root / "boucwen_benchmark")
    ((_, u, y),) = data.experiment_arrays(ds, "multisine")
    return u, y, ds.attrs["fs"]


def rms(e):
    return float(np.sqrt(np.mean(np.square(e))))


def test_benchmark_multisine_zero_order_hold(benchmark_multisine):
    """Our model as it meets data: the 750 Hz samples held over each interval.

    The record is one period of a periodic steady state, so two periods are simulated from rest and
    the second kept (one period leaves a start-up transient: 1.18e-4 m; three periods change
    nothing). Measured: RMS error 1.09e-4 m, 16.4 % of the output RMS, whatever the substeps
    (1.090e-4 m at 1, 1.092e-4 at 2, 1.093e-4 at 20): the error is the hold, not the integrator.
    A held input lags the band-limited one by half a sample, 0.15 rad at the 35.6 Hz resonance
    (sqrt((k + A) / m) = 224 rad/s); the sine sweep gives the same, 1.06e-4 m (16.0 %).
    """
    u, y, fs = benchmark_multisine
    n = u.size
    p = boucwen_general.BENCHMARK_NOMINAL
    x2 = boucwen_general.simulate(p, np.tile(u, 2), 1 / fs, substeps=2)[n:]
    x3 = boucwen_general.simulate(p, np.tile(u, 3), 1 / fs, substeps=2)[2 * n :]
    assert rms(x3 - x2) < 1e-3 * rms(y)  # two periods reach the periodic steady state
    assert rms(y) == pytest.approx(6.67e-4, rel=1e-3)
    assert rms(x2 - y) < 1.2e-4


def test_benchmark_multisine_band_limited(benchmark_multisine):
    """The benchmark's own check: band-limited input at 20x oversampling, periodic steady state.

    The periodic input is interpolated exactly (its DFT zero-padded) at the midpoints of 20
    sub-intervals per sample and held there, so the hold error is second order; two periods, the
    second kept. Measured RMS error 2.37e-7 m (the README: 2.3e-7 m): the parameter mapping and
    the model are right, and the ZOH figure above is the price of holding the input.
    """
    u, y, fs = benchmark_multisine
    n, over = u.size, 20
    spectrum = np.zeros(n * over // 2 + 1, complex)
    spectrum[: n // 2 + 1] = np.fft.rfft(u) * over
    spectrum[n // 2] *= 0.5  # the old Nyquist bin splits between +-fs/2 once it is no longer the edge
    k = np.arange(spectrum.size)
    u_fine = np.fft.irfft(spectrum * np.exp(1j * np.pi * k / (n * over)), n * over)  # half a sub-step on
    x = boucwen_general.simulate(boucwen_general.BENCHMARK_NOMINAL, np.tile(u_fine, 2), 1 / (fs * over))
    assert rms(x[n * over :: over] - y) < 5e-7


def test_benchmark_multisine_bandlimited_hold(benchmark_multisine):
    """The same check through the model's own band-limited hold of a periodic record: the FFT
    reconstruction at the RK4 stage times, two periods from rest, the last scored."""
    u, y, fs = benchmark_multisine
    model = boucwen_general.MODEL
    p = boucwen_general.BENCHMARK_NOMINAL
    x = model.simulate(p, u, 1 / fs, substeps=4, hold="bandlimited", periodic=True, periods=2)
    assert rms(x - y) < 5e-7
    held = model.simulate(p, u, 1 / fs, substeps=4, hold="zoh", periodic=True, periods=2)
    assert rms(held - y) > 100 * rms(x - y)
