"""Input holds: the prepared stage inputs, the band-limited reconstruction against a known
continuous input, every family under every hold, and zoh bit for bit as before."""

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.integrate import solve_ivp

from pipeline.models import _kernels, boucwen, effects, get_model, model_names
from pipeline.models.base import mse
from pipeline.models.inputs import HOLDS, bandlimited_grid, channel_inputs

DT = 0.004


def sines(freqs, amps, phases):
    """A continuous input and its derivative: a sum of sines (frequencies in Hz)."""
    f, a, p = (np.asarray(v, float)[:, None] for v in (freqs, amps, phases))

    def u(t):
        return np.sum(a * np.sin(2 * np.pi * f * np.atleast_1d(t) + p), axis=0)

    def du(t):
        return np.sum(a * 2 * np.pi * f * np.cos(2 * np.pi * f * np.atleast_1d(t) + p), axis=0)

    return u, du


def test_zoh_and_linear_stage_values_by_hand():
    u = np.array([1.0, 3.0, -1.0])
    us, st = channel_inputs(u, DT, 2, "zoh")
    assert_array_equal(us, u)
    assert_array_equal(st, [[1, 1, 1], [1, 1, 1], [3, 3, 3], [3, 3, 3]])
    _, st = channel_inputs(u, DT, 2, "linear")
    # steps of half a sample: start, middle and end of each on the line between samples
    assert_array_equal(st, [[1, 1.5, 2], [2, 2.5, 3], [3, 2, 1], [1, 0, -1]])


def test_periodic_linear_wraps_into_the_next_period():
    u = np.array([0.0, 2.0, 4.0])
    us, st = channel_inputs(u, DT, 1, "linear", periodic=True, periods=2)
    assert_array_equal(us, np.tile(u, 2))
    assert_array_equal(st[2], [4.0, 2.0, 0.0])  # the last sample of a period runs into the first


def test_bandlimited_periodic_is_exact_for_a_trigonometric_polynomial():
    n = 256
    t = np.arange(n) * DT
    u, du = sines(np.array([3, 17, 60]) / (n * DT), [1.0, 0.5, 0.2], [0.3, 1.0, -2.0])
    for factor in (2, 6):
        fine = np.arange(n * factor) * DT / factor
        assert np.max(np.abs(bandlimited_grid(u(t), factor, periodic=True) - u(fine))) < 1e-12
        d = bandlimited_grid(u(t), factor, periodic=True, derivative=True) / DT
        assert np.max(np.abs(d - du(fine))) < 1e-9 * np.max(np.abs(du(fine)))


def test_bandlimited_record_matches_a_continuous_input_inside():
    """Windowed sinc on a record that is not periodic: content up to 0.8 of the Nyquist frequency."""
    n = 800
    t = np.arange(n) * DT
    rng = np.random.default_rng(4)
    nyq = 0.5 / DT
    u, du = sines(rng.uniform(0.02, 0.8, 10) * nyq, rng.uniform(0.2, 1, 10), rng.uniform(0, 6, 10))
    factor = 4
    fine = np.arange((n - 1) * factor + 1) * DT / factor
    grid = bandlimited_grid(u(t), factor, periodic=False)
    inner = slice(100 * factor, -100 * factor)
    assert np.max(np.abs(grid - u(fine))[inner]) < 1e-7
    assert_array_equal(grid[::factor], u(t))  # through the samples exactly
    lin = np.interp(fine, t, u(t))
    assert np.max(np.abs(lin - u(fine))[inner]) > 0.1  # what the linear hold would miss
    d = bandlimited_grid(u(t), factor, periodic=False, derivative=True) / DT
    assert np.max(np.abs(d - du(fine))[inner]) < 1e-6 * np.max(np.abs(du(fine)))


def forced_linear(p, u_of_t, t_end):
    m, c, k = p
    sol = solve_ivp(
        lambda t, y: [y[1], (u_of_t(t)[0] - c * y[1] - k * y[0]) / m],
        (0.0, t_end),
        [0.0, 0.0],
        method="DOP853",
        rtol=1e-11,
        atol=1e-13,
        dense_output=True,
    )
    assert sol.success
    return sol


@pytest.mark.parametrize("periodic", [False, True])
def test_bandlimited_hold_simulates_the_continuous_input(periodic):
    """The linear oscillator driven by a known continuous input: the band-limited hold comes within
    RK4's error of the exact response, far closer than the linear and zero-order holds."""
    n = 500
    p = np.array([1.0, 20.0, 6680.0])  # 13 Hz; the input reaches 0.7 of the Nyquist frequency
    nyq = 0.5 / DT
    rng = np.random.default_rng(2)
    if periodic:  # whole numbers of cycles per record
        freqs = rng.integers(2, int(0.7 * n / 2), 8) / (n * DT)
    else:
        freqs = rng.uniform(0.02, 0.7, 8) * nyq
    u, _ = sines(freqs, rng.uniform(5, 10, 8), rng.uniform(0, 6, 8))
    t = np.arange(n) * DT
    periods = 2 if periodic else 1
    sol = forced_linear(p, u, periods * n * DT)
    exact = sol.sol(t + (periods - 1) * n * DT)[0]
    model = get_model("linear")
    kw = {"periodic": True, "periods": periods} if periodic else {}
    errors = {h: mse(exact, model.simulate(p, u(t), DT, substeps=4, hold=h, **kw)) for h in HOLDS}
    # a record's start is reconstructed less well (what lies before it is unknown), and the
    # oscillator remembers it for a while (decay rate c / 2m = 10 / s)
    edge = slice(0, n) if periodic else slice(100, -20)
    band = mse(exact[edge], model.simulate(p, u(t), DT, substeps=4, hold="bandlimited", **kw)[edge])
    assert band < (1e-8 if periodic else 1e-5), errors
    assert errors["linear"] > 100 * band and errors["zoh"] > 100 * errors["linear"] / 10


@pytest.mark.parametrize("name", model_names())
def test_every_family_takes_every_hold(name):
    model = get_model(name)
    lo, hi = _box(name)
    p = np.sqrt(lo * hi) if np.all(lo > 0) else 0.5 * (lo + hi)
    u = np.sin(np.arange(300) * 0.05) + 0.3 * np.sin(np.arange(300) * 0.31)
    if name == "bwbn":  # its default box is for a column test in metres: a stroke of centimetres
        u = 0.02 * u
    outs = {h: model.simulate(p, u, 0.01, substeps=2, hold=h) for h in HOLDS}
    for h, y in outs.items():
        assert y.shape == u.shape and np.isfinite(y).all(), h
    assert not np.array_equal(outs["linear"], outs["bandlimited"])
    if "displacement" not in model.input_kinds:
        # a motion-driven family whose dynamics read only the velocity sees the same slope under
        # both (pipeline.models.inputs): the holds differ in the displacement alone
        assert not np.array_equal(outs["zoh"], outs["linear"])


def _box(name):
    from pathlib import Path

    from pipeline.config import compose_app

    app = compose_app([f"model={name}"], Path("."))
    return np.array(app.model.reference) * 0.9, np.array(app.model.reference) * 1.1 + 1e-9


def test_boucwen_zoh_is_the_hand_written_kernels(force, box):
    """The generated kernel's trajectories equal the hand-written kernel's to rounding (bit for bit
    on some CPUs only: with fastmath, LLVM may contract the two kernels' arithmetic differently),
    and the zero-order-hold cost is the hand-written fused kernel's, bit for bit."""
    lower, upper = box
    rng = np.random.default_rng(11)
    pop = lower + rng.random((37, 5)) * (upper - lower)
    for substeps in (1, 3):
        n = pop.shape[0]
        pt = np.empty((5, n + (-n % _kernels.LANES)))
        pt[:, :n] = pop.T
        pt[:, n:] = pop[-1:].T
        out = np.empty((force.size, pt.shape[1]))
        _kernels.boucwen_simulate_population(pt, force, DT, substeps, out)
        x = boucwen.simulate(pop, force, DT, substeps=substeps)
        finite = np.all(np.isfinite(out[:, :n]), axis=0)
        assert_allclose(x[finite], out[:, :n].T[finite], rtol=1e-12, atol=1e-12 * np.max(np.abs(x[finite])))
        ref = x[0] + 0.01 * rng.standard_normal(force.size)
        sse = np.empty(pt.shape[1])
        _kernels.boucwen_sse_population(pt, force, ref, DT, substeps, sse)
        var = np.var(ref)
        want = 100.0 * sse[:n] / (force.size * var)
        want[~np.isfinite(want)] = np.inf
        assert_array_equal(boucwen.cost(pop, force, ref, DT, substeps=substeps), want)


def test_boucwen_readouts_and_holds(force):
    p = boucwen.REFERENCE
    smooth = 10.0 * np.sin(2 * np.pi * 2.0 * np.arange(600) * DT)
    x, v, a = (
        boucwen.simulate(p, smooth, DT, substeps=2, hold="linear", output_kind=k)
        for k in ("displacement", "velocity", "acceleration")
    )
    # the readouts are one trajectory: differences of x follow v, and of v follow a
    assert mse(np.gradient(x, DT)[5:-5], v[5:-5]) < 1e-3
    assert mse(np.gradient(v, DT)[5:-5], a[5:-5]) < 5e-2  # the free response at 13 Hz: coarser differences
    general = get_model("boucwen_general")
    gp = np.array([1.0, 20.0, 0.0, 0.0, 6680.0, 1.5, -1.5, 2.0])
    for hold in HOLDS:
        for kind in ("displacement", "velocity", "acceleration"):
            ours = boucwen.simulate(p, force, DT, hold=hold, output_kind=kind)
            theirs = general.simulate(gp, force, DT, hold=hold, output_kind=kind)
            assert np.max(np.abs(ours - theirs)) <= 1e-10 * np.max(np.abs(theirs)), (hold, kind)


@pytest.mark.parametrize("nominal", sorted(effects.FAMILIES))
def test_every_diagnosis_nominal_takes_every_hold(nominal):
    """The effect library's superset kernel, an effect switched off, is its nominal family under
    every hold (the registered family's own kernel), and the holds differ."""
    model = get_model(nominal)
    lo, hi = _box(nominal)
    p = np.sqrt(lo * hi) if np.all(lo > 0) else 0.5 * (lo + hi)
    u = np.sin(np.arange(300) * 0.05) + 0.3 * np.sin(np.arange(300) * 0.31)
    record = {"input_kind": "displacement"} if effects.FAMILIES[nominal].motion else {}
    if record:
        u = 0.02 * u
    augmented = get_model(f"{nominal}+cubic_stiffness")
    outs = {}
    for h in HOLDS:
        want = model.simulate(p, u, 0.01, substeps=2, hold=h, **record)
        outs[h] = augmented.simulate(np.append(p, 0.0), u, 0.01, substeps=2, hold=h, **record)
        assert_allclose(outs[h], want, rtol=0, atol=1e-10 * np.max(np.abs(want)), err_msg=h)
    assert mse(outs["linear"], outs["bandlimited"]) > 1e-8


def test_effect_kernel_under_the_bandlimited_hold_simulates_the_continuous_input():
    """A Duffing oscillator (linear + cubic_stiffness, k3 x^3 at 30 % of k x) driven by a known
    continuous multisine, against DOP853 on the continuous input: the band-limited hold within
    RK4's error, the linear hold far from it."""
    n, p = 600, np.array([1.0, 20.0, 6680.0])
    rng = np.random.default_rng(5)
    u, _ = sines(rng.uniform(0.02, 0.6, 8) * 0.5 / DT, rng.uniform(5, 10, 8), rng.uniform(0, 6, 8))
    t = np.arange(n) * DT
    x_rms = np.std(get_model("linear").simulate(p, u(t), DT, substeps=4, hold="bandlimited"))
    k3 = 0.3 * p[2] / x_rms**2
    sol = solve_ivp(
        lambda s, y: [y[1], (u(s)[0] - p[1] * y[1] - p[2] * y[0] - k3 * y[0] ** 3) / p[0]],
        (0.0, n * DT),
        [0.0, 0.0],
        method="DOP853",
        rtol=1e-11,
        atol=1e-13,
        dense_output=True,
    )
    exact = sol.sol(t)[0]
    model = get_model("linear+cubic_stiffness")
    edge = slice(100, -20)  # the record's start and end are reconstructed less well
    err = {h: mse(exact[edge], model.simulate([*p, k3], u(t), DT, substeps=4, hold=h)[edge]) for h in HOLDS}
    assert err["bandlimited"] < 1e-5 and err["linear"] > 100 * err["bandlimited"], err
