"""The simulators against slow independent references (scipy solve_ivp, exact ZOH discretisation)."""

import itertools

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete

from pipeline.models import boucwen, get_model

DT = 0.004
REF = np.array([1.0, 20.0, 1.5, -1.5, 6680.0])
#: a member that blows up (light mass, alpha + beta < 0, stiff): the kind the guard must catch
DIVERGING = np.array([0.1, 2.0, 0.15, -15.0, 66800.0])


def nmse(ref: np.ndarray, pred: np.ndarray) -> float:
    """Eq. 8 written out independently of the package: 100 sum(e^2) / (N var(ref)), percent."""
    return float(100.0 * np.sum((ref - pred) ** 2) / (ref.size * np.var(ref)))


def zoh_reference(rhs, n_states, u, dt, readout, *, method="DOP853", rtol=1e-10, atol=1e-14):
    """Integrate ``y' = rhs(y, f)`` sample by sample with ``f = u[i]`` held over ``[t_i, t_i+1]``.

    Zero initial state; the output at sample ``i`` is ``readout(y_i, u[i])``.
    """
    y = np.zeros(n_states)
    out = np.empty(u.size)
    for i in range(u.size):
        out[i] = readout(y, u[i])
        if i == u.size - 1:
            break
        sol = solve_ivp(lambda t, s, f=u[i]: rhs(s, f), (0.0, dt), y, method=method, rtol=rtol, atol=atol)
        assert sol.success, sol.message
        y = sol.y[:, -1]
    return out


def boucwen_rhs(p):
    m, c, alpha, beta, a = p

    def rhs(y, f):
        _, v, z = y
        return [v, (f - c * v - z) / m, -alpha * abs(v) * z * abs(z) - beta * v * z**2 + a * v]

    return rhs


def linear_rhs(p):
    m, c, k = p
    return lambda y, f: [y[1], (f - c * y[1] - k * y[0]) / m]


def valve_linear_rhs(p):
    p1, p2, p3 = p
    return lambda y, f: [y[1], -p3 * f - p1 * y[1] - p2 * y[0]]


def valve_boucwen_rhs(p):
    p1, p2, p3, p4, p5, p6 = p

    def rhs(y, f):
        u, du, z = y
        return [du, -p3 * f - p1 * du - p2 * u - z, p4 * du - (p5 * abs(du) * z * abs(z) + p6 * du * z**2)]

    return rhs


@pytest.fixture
def bw_reference(force):
    """Eq. 11 at the paper's parameters, integrated to DOP853 rtol 1e-10 with the input held."""
    return zoh_reference(boucwen_rhs(REF), 3, force, DT, lambda y, f: y[0])


def test_boucwen_matches_solve_ivp(force, bw_reference):
    x = boucwen.simulate(REF, force, DT)
    assert x.shape == force.shape
    assert x[0] == 0.0
    assert np.std(bw_reference) > 1e-4  # a real response, not a trivially small one
    assert nmse(bw_reference, x) < 1e-3


def test_boucwen_substeps_get_closer(force, bw_reference):
    err1 = nmse(bw_reference, boucwen.simulate(REF, force, DT))
    err4 = nmse(bw_reference, boucwen.simulate(REF, force, DT, substeps=4))
    # |v| and |z| make eq. 11 non-smooth where v or z cross zero, so RK4 converges less cleanly
    # than h^4 (measured: err1 / err4 from about 45 to 900 over records); 20 is a safe floor
    assert err4 < err1 / 20
    assert err4 < 1e-5


def test_population_kernel_equals_scalar_kernel(force, box):
    lower, upper = box
    rng = np.random.default_rng(7)
    # 37 members: not a multiple of the vector width, so the padding is exercised too
    pop = lower + rng.random((37, 5)) * (upper - lower)
    pop[5] = DIVERGING
    pop[11] = REF
    fast = boucwen.simulate(pop, force, DT)
    slow = boucwen.simulate_scalar(pop, force, DT)
    assert fast.shape == slow.shape == (37, force.size)
    finite = np.all(np.isfinite(slow), axis=1)
    assert not finite[5] and finite[11]
    assert_array_equal(np.all(np.isfinite(fast), axis=1), finite)
    for s in np.flatnonzero(finite):
        scale = np.max(np.abs(slow[s]))
        assert_allclose(fast[s], slow[s], rtol=1e-12, atol=1e-12 * scale, err_msg=f"member {s}")


@pytest.mark.parametrize("substeps", [1, 3])
def test_the_hand_written_sse_path_equals_the_generated_kernel(force, box, substeps):
    """boucwen's zero-order-hold cost takes the hand-written fused kernel (``fast_sse``); the
    generated kernel of every other case must give the same SSE to rounding, divergence alike."""
    lower, upper = box
    rng = np.random.default_rng(8)
    pop = lower + rng.random((37, 5)) * (upper - lower)
    pop[5] = DIVERGING
    ref = boucwen.simulate(REF, force, DT) + 1e-3 * rng.standard_normal(force.size)
    prepared = boucwen.MODEL.prepare(force, DT, ref=ref, substeps=substeps)
    assert prepared.fast is not None
    fast = prepared.sse(pop)
    prepared.fast = None
    generated = prepared.sse(pop)
    assert_array_equal(np.isfinite(fast), np.isfinite(generated))
    assert np.isfinite(fast).sum() >= 30
    if substeps == 1:
        assert not np.isfinite(fast[5])
    ok = np.isfinite(fast)
    assert_allclose(fast[ok], generated[ok], rtol=1e-12)
    # the other cases keep the generated kernel
    assert boucwen.MODEL.prepare(force, DT, ref=ref, hold="linear").fast is None
    assert boucwen.MODEL.prepare(force, DT, ref=ref, output_kind="velocity").fast is None
    assert boucwen.MODEL.prepare(force, DT, ref=ref, weight=np.r_[0.0, np.ones(force.size - 1)]).fast is None


def test_simulate_keeps_leading_shape(force):
    pop = np.broadcast_to(REF, (2, 3, 5)) * np.linspace(0.9, 1.1, 6).reshape(2, 3, 1)
    x = boucwen.simulate(pop, force, DT)
    assert x.shape == (2, 3, force.size)
    assert_array_equal(x[..., 0], 0.0)
    assert_allclose(x[1, 2], boucwen.simulate(pop[1, 2], force, DT), rtol=1e-14, atol=0)


def test_fused_cost_is_eq8_of_simulate(force):
    rng = np.random.default_rng(3)
    clean = boucwen.simulate(REF, force, DT)
    ref = clean + 0.05 * np.std(clean) * rng.standard_normal(force.size)
    pop = REF * (1.0 + 0.2 * rng.standard_normal((13, 5)))
    pop[0] = REF
    pop[4] = DIVERGING
    got = boucwen.cost(pop, force, ref, DT)
    x = boucwen.simulate(pop, force, DT)
    with np.errstate(over="ignore", invalid="ignore"):
        want = 100.0 * np.sum((ref - x) ** 2, axis=1) / (force.size * np.var(ref))
    assert got.shape == (13,)
    assert got[4] == np.inf
    ok = np.isfinite(want)
    assert ok.sum() == 12
    assert_allclose(got[ok], want[ok], rtol=1e-10)
    # the noise floor: the true parameters leave only the added noise, r^2 / (1 + r^2) of it
    assert 0.1 < got[0] < 0.4


@pytest.mark.parametrize(
    ("name", "params", "rhs", "n_states", "readout", "input_rms"),
    [
        ("linear", [1.0, 20.0, 6680.0], linear_rhs, 2, lambda p: lambda y, f: y[0], 9.92),
        (
            "valve_linear",
            [20.0, 4000.0, 1.0],
            valve_linear_rhs,
            2,
            lambda p: lambda y, f: -p[2] * f - p[0] * y[1] - p[1] * y[0],
            1.0,
        ),
        (
            "valve_boucwen",
            [20.0, 4000.0, 1.0, 2000.0, 30.0, 300.0],
            valve_boucwen_rhs,
            3,
            lambda p: lambda y, f: -p[2] * f - p[0] * y[1] - p[1] * y[0] - y[2],
            1.0,
        ),
    ],
)
def test_other_models_match_solve_ivp(force, name, params, rhs, n_states, readout, input_rms):
    model = get_model(name)
    p = np.array(params)
    u = force * (input_rms / 9.92)
    ref = zoh_reference(rhs(p), n_states, u, DT, readout(p))
    got = model.simulate(p, u, DT)
    assert got.shape == u.shape
    assert np.std(ref) > 0
    assert nmse(ref, got) < 1e-3
    assert nmse(ref, model.simulate(p, u, DT, substeps=4)) < 1e-6
    # its cost is eq. 8 of that output
    assert_allclose(model.cost(p, u, ref, DT), nmse(ref, got), rtol=1e-10)


def test_valve_boucwen_hysteresis_matters(force):
    """The z element changes the valve response (else the reference test above proves little)."""
    model = get_model("valve_boucwen")
    u = force / 9.92
    with_z = model.simulate(np.array([20.0, 4000.0, 1.0, 2000.0, 30.0, 300.0]), u, DT)
    without = get_model("valve_linear").simulate(np.array([20.0, 4000.0, 1.0]), u, DT)
    assert nmse(without, with_z) > 1.0


def test_valve_linear_matches_exact_zoh_discretisation(force):
    p1, p2, p3 = 20.0, 4000.0, 1.0
    a = np.array([[0.0, 1.0], [-p2, -p1]])
    b = np.array([[0.0], [-p3]])
    c = np.array([[-p2, -p1]])
    d = np.array([[-p3]])
    ad, bd, cd, dd, _ = cont2discrete((a, b, c, d), DT, method="zoh")
    u = force / 9.92
    y = np.zeros(2)
    exact = np.empty(u.size)
    for i in range(u.size):
        exact[i] = (cd @ y + dd[:, 0] * u[i])[0]
        y = ad @ y + bd[:, 0] * u[i]
    model = get_model("valve_linear")
    assert nmse(exact, model.simulate(np.array([p1, p2, p3]), u, DT)) < 1e-3
    assert nmse(exact, model.simulate(np.array([p1, p2, p3]), u, DT, substeps=8)) < 1e-8


def test_box_corners_never_nan(force, box):
    lower, upper = box
    corners = np.array([np.where(bits, upper, lower) for bits in itertools.product([0, 1], repeat=5)])
    assert corners.shape == (32, 5)
    ref = boucwen.simulate(REF, force, DT)
    costs = boucwen.cost(corners, force, ref, DT)
    assert costs.shape == (32,)
    assert not np.any(np.isnan(costs))
    assert np.all((costs == np.inf) | (np.isfinite(costs) & (costs >= 0)))
    # the corner that blows up is among them, and the guard turned it into +inf
    i = int(np.flatnonzero(np.all(corners == DIVERGING, axis=1))[0])
    assert costs[i] == np.inf
    assert np.isfinite(costs).sum() > 0


@pytest.mark.parametrize(
    "wild",
    [
        [-1.0, 20.0, 1.5, -1.5, 6680.0],  # negative mass
        [0.0, 20.0, 1.5, -1.5, 6680.0],  # zero mass: 1/m = inf
        [1e-300, 20.0, 1.5, -1.5, 6680.0],
        [1.0, -200.0, 1.5, -1.5, 6680.0],  # negative damping
        [1.0, 20.0, -15.0, -15.0, 6680.0],
        [1.0, 20.0, 1.5, -1.5, 1e300],
        [1e300, 1e300, 1e300, -1e300, 1e300],
        [1.0, 1e200, 1e200, 1e200, 1e200],
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [np.nan, 20.0, 1.5, -1.5, 6680.0],
    ],
)
def test_wild_points_give_inf_or_finite(force, wild):
    ref = boucwen.simulate(REF, force, DT)
    cost = boucwen.cost(np.array(wild), force, ref, DT)
    assert cost.shape == ()
    assert not np.isnan(cost)
    assert cost == np.inf or (np.isfinite(cost) and cost >= 0)


def test_diverging_member_is_inf_and_does_not_contaminate(force):
    rng = np.random.default_rng(11)
    ref = boucwen.simulate(REF, force, DT)
    healthy = REF * (1.0 + 0.3 * rng.standard_normal((12, 5)))
    alone = np.array([boucwen.cost(h, force, ref, DT) for h in healthy])
    assert np.all(np.isfinite(alone))
    assert not np.all(np.isfinite(boucwen.simulate(DIVERGING, force, DT)))
    # healthy and diverging members interleaved, in one call
    pop = np.insert(
        healthy,
        [0, 3, 3, 7, 12],
        [DIVERGING, [-1.0, 20, 1.5, -1.5, 6680], DIVERGING, [0.0, 20, 1.5, -1.5, 6680], DIVERGING],
        axis=0,
    )
    bad = np.array([0, 4, 5, 10, 16])
    costs = boucwen.cost(pop, force, ref, DT)
    assert_array_equal(costs[bad], np.inf)
    good = np.setdiff1d(np.arange(pop.shape[0]), bad)
    assert_allclose(costs[good], alone, rtol=1e-13)
    # and the same with every member diverging (the kernel stops early)
    assert_array_equal(boucwen.cost(np.tile(DIVERGING, (9, 1)), force, ref, DT), np.inf)


def test_wide_vectors_flag_tells_the_truth():
    """``_kernels.WIDE_VECTORS`` says whether numba emits 512-bit code in this process."""
    from numba import njit

    from pipeline.models import _kernels

    @njit(fastmath=_kernels.FASTMATH)
    def axpy(x, a, b):
        for s in range(x.shape[0]):
            x[s] = x[s] * a + b

    axpy(np.ones(64), 0.5, 1.0)
    asm = next(iter(axpy.inspect_asm().values()))
    assert ("zmm" in asm) == _kernels.WIDE_VECTORS


def test_linear_input_hold_matches_solve_ivp_with_an_interpolated_input():
    """hold='linear': the input interpolated linearly between samples, as solve_ivp sees it."""
    model = get_model("linear")
    p = np.array([1.0, 20.0, 6680.0])
    dt = 0.004
    u = np.random.default_rng(5).standard_normal(200) * 9.92
    t = np.arange(u.size) * dt

    def rhs(tt, y):
        f = np.interp(tt, t, u)
        return [y[1], (f - p[1] * y[1] - p[2] * y[0]) / p[0]]

    ref = np.zeros(u.size)
    y = np.zeros(2)
    for i in range(u.size - 1):  # sample by sample, so the kink at each sample is respected
        y = solve_ivp(rhs, (t[i], t[i + 1]), y, method="DOP853", rtol=1e-10, atol=1e-14).y[:, -1]
        ref[i + 1] = y[0]
    linear = model.simulate(p, u, dt, hold="linear")
    held = model.simulate(p, u, dt, hold="zoh")
    nmse = lambda a: 100 * np.sum((a - ref) ** 2) / (ref.size * np.var(ref))  # noqa: E731
    assert nmse(linear) < 1e-3
    assert nmse(held) > 100 * nmse(linear)  # the two holds really differ
    with pytest.raises(ValueError, match="input hold 'cubic'"):
        model.simulate(p, u, dt, hold="cubic")


def test_vectorising_pow_exp_log_match_the_c_library():
    """pow_pos, exp_any and log_pos (plain arithmetic on the bits, so kernels calling them vectorise)
    against numpy over many decades, and their special values."""
    from numba import njit

    from pipeline.models._kernels import FASTMATH, exp_any, log_pos, pow_pos

    @njit(fastmath=FASTMATH, error_model="numpy")
    def run(x, y, out):
        for i in range(x.size):
            out[0, i] = pow_pos(x[i], y[i])
            out[1, i] = exp_any(y[i] * 300.0)
            out[2, i] = log_pos(x[i])

    rng = np.random.default_rng(0)
    x = 10.0 ** rng.uniform(-150, 150, 20000)
    y = rng.uniform(-2.0, 2.0, 20000)
    out = np.empty((3, x.size))
    run(x, y, out)
    want = x**y
    ok = (want > 1e-300) & (want < 1e300)
    assert np.max(np.abs(out[0, ok] / want[ok] - 1)) < 3e-13
    e = np.exp(y * 300.0)
    assert np.max(np.abs(out[1] / e - 1)) < 3e-14
    assert np.max(np.abs(out[2] - np.log(x))) < 1e-13
    special = np.array([0.0, -1.0, np.nan, np.inf, np.inf, 1.0])
    ys = np.array([2.0, 2.0, 2.0, 1.5, -1.5, 0.3])
    run(special, ys, out[:, :6])
    assert np.isnan(out[0, :3]).all() and out[0, 3] == np.inf and out[0, 4] == 0.0 and out[0, 5] == 1.0
    run(np.ones(3), np.array([800.0, -800.0, np.nan]) / 300.0, out[:, :3])
    assert out[1, 0] == np.inf and out[1, 1] == 0.0 and np.isnan(out[1, 2])
