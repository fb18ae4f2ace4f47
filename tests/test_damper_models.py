"""The motion-driven families (displacement or velocity in, force out) against slow independent
references: scipy solve_ivp at tight tolerances, restarted at every sample where the interpolated
motion has a kink, with the readout convention of pipeline.models.inputs (central differences)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pipeline.models import get_model
from pipeline.models.base import mse

DT = 0.01


def motion(n=300, seed=0, dt=DT):
    """A smooth random stroke: sum of a few sines, amplitude about 1."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    f = rng.uniform(0.2, 2.0, 4)
    a = rng.uniform(0.3, 1.0, 4)
    ph = rng.uniform(0, 2 * np.pi, 4)
    return np.sum(a[:, None] * np.sin(2 * np.pi * f[:, None] * t + ph[:, None]), axis=0)


def reference(rhs, readout, y0, x, dt, *, hold, extra=None):
    """Integrate ``y' = rhs(y, x(t), v(t), e(t))`` interval by interval.

    ``hold="linear"``: x the straight line between samples and v its slope; ``"zoh"``: x held at
    x_i, v the same slope. ``extra`` (a voltage) follows ``hold`` too. The readout at sample i takes
    x_i, the mean of the adjacent slopes (one-sided at the ends) and e_i.
    """
    n = x.size
    slopes = np.diff(x) / dt
    vs = np.empty(n)
    vs[0], vs[-1] = slopes[0], slopes[-1]
    vs[1:-1] = 0.5 * (slopes[:-1] + slopes[1:])
    e = np.zeros(n) if extra is None else extra
    y = np.array(y0(x[0], e[0]), dtype=float)
    out = np.empty(n)
    for i in range(n):
        out[i] = readout(y, x[i], vs[i], e[i])
        if i == n - 1:
            break

        def f(t, yy, i=i):
            xt = x[i] + slopes[i] * t if hold == "linear" else x[i]
            et = e[i] + (e[i + 1] - e[i]) * t / dt if hold == "linear" else e[i]
            return rhs(yy, xt, slopes[i], et)

        sol = solve_ivp(f, (0.0, dt), y, method="DOP853", rtol=1e-11, atol=1e-13)
        assert sol.success, sol.message
        y = sol.y[:, -1]
    return out


def wen(z, v, a, beta, gamma, n):
    return a * v - gamma * abs(v) * z * abs(z) ** (n - 1) - beta * v * abs(z) ** n


BW = np.array([2.0, 1.5, 0.1, 8.0, 1.0, 2.0, 4.0, 1.6])  # c0, k0, x0, alpha, A, beta, gamma, n


def bw_case():
    c0, k0, x0, alpha, a, beta, gamma, n = BW
    return (
        lambda y, x, v, e: [wen(y[0], v, a, beta, gamma, n)],
        lambda y, x, v, e: c0 * v + k0 * (x - x0) + alpha * y[0],
        lambda x, e: [0.0],
    )


SP = np.array([1.4, 7.0, 2.1, 0.35, 28.3, 0.3, 4.69, 0.5, 1.43, 3.63, 3.63, 30.1, 2.0, 19.0])


def spencer_case():
    aa, ab, c0a, c0b, c1a, c1b, k0, k1, x0, gamma, beta, a, n, eta = SP

    def inner(y, x, v):
        uf = y[2]
        alpha, c0, c1 = aa + ab * uf, c0a + c0b * uf, c1a + c1b * uf
        return (alpha * y[1] + c0 * v + k0 * (x - y[0])) / (c0 + c1), c1

    def rhs(y, x, v, e):
        yd, _ = inner(y, x, v)
        return [yd, wen(y[1], v - yd, a, beta, gamma, n), -eta * (y[2] - e)]

    def readout(y, x, v, e):
        yd, c1 = inner(y, x, v)
        return c1 * yd + k1 * (x - x0)

    return rhs, readout, lambda x, e: [x, 0.0, e]


DAHL = np.array([3.0, 5.0, 4.0, 0.7, 0.2])  # Kx, Kw, rho, k0, F0


def dahl_case():
    kx, kw, rho, k0, f0 = DAHL
    return (
        lambda y, x, v, e: [rho * (v - abs(v) * y[0])],
        lambda y, x, v, e: kx * v + kw * y[0] + k0 * x + f0,
        lambda x, e: [0.0],
    )


#: k, alpha, A0, beta, gamma, n, dA, dnu, deta, zeta_s, p, q, psi, dpsi, lam
BWBN = np.array([10.0, 0.1, 1.0, 3.0, 2.0, 1.5, 0.05, 0.1, 0.2, 0.8, 2.0, 0.1, 0.3, 0.05, 0.5])


def bwbn_case():
    k, alpha, a0, beta, gamma, n, da, dnu, deta, zs, p, q, psi, dpsi, lam = BWBN

    def rhs(y, x, v, e):
        z, eps = y
        a, nu, eta = a0 - da * eps, 1 + dnu * eps, 1 + deta * eps
        zu = (a / (nu * (beta + gamma))) ** (1 / n)
        z1 = zs * (1 - np.exp(-p * eps))
        z2 = (psi + dpsi * eps) * (lam + z1)
        h = 1 - z1 * np.exp(-((z * np.sign(v) - q * zu) ** 2) / z2**2)
        dz = h / eta * (a * v - nu * (beta * abs(v) * abs(z) ** (n - 1) * z + gamma * v * abs(z) ** n))
        return [dz, z * v]

    return rhs, lambda y, x, v, e: alpha * k * x + (1 - alpha) * k * y[0], lambda x, e: [0.0, 0.0]


CASES = {
    "boucwen_damper": (BW, bw_case),
    "spencer_damper": (SP, spencer_case),
    "dahl": (DAHL, dahl_case),
    "bwbn": (BWBN, bwbn_case),
}


@pytest.mark.parametrize("hold", ["linear", "zoh"])
@pytest.mark.parametrize("name", list(CASES))
def test_against_solve_ivp(name, hold):
    params, case = CASES[name]
    rhs, readout, y0 = case()
    x = motion(seed=1)
    volts = 1.0 + 0.8 * np.sin(np.arange(x.size) * DT * 3.0) if name == "spencer_damper" else None
    kw = {"channels": {"voltage": volts}} if volts is not None else {}
    model = get_model(name)
    ref = reference(rhs, readout, y0, x, DT, hold=hold, extra=volts)
    assert np.std(ref) > 0.1  # a real response
    one = model.simulate(params, x, DT, hold=hold, input_kind="displacement", **kw)
    four = model.simulate(params, x, DT, hold=hold, substeps=4, input_kind="displacement", **kw)
    assert mse(ref, one) < 1e-4, mse(ref, one)
    assert mse(ref, four) < 1e-7, mse(ref, four)


def test_spencer_voltage_matters_and_defaults_to_zero():
    model = get_model("spencer_damper")
    x = motion(seed=2)
    at_zero = model.simulate(SP, x, DT, hold="linear")
    given_zero = model.simulate(SP, x, DT, hold="linear", channels={"voltage": np.zeros(x.size)})
    assert np.array_equal(at_zero, given_zero)
    driven = model.simulate(SP, x, DT, hold="linear", channels={"voltage": np.full(x.size, 2.0)})
    assert mse(driven, at_zero) > 10.0


def test_bwbn_is_rate_independent_and_degrades():
    model = get_model("bwbn")
    x = 0.5 * np.sin(np.linspace(0, 12 * np.pi, 600)) * np.linspace(0.3, 1.0, 600)
    slow = model.simulate(BWBN, x, 1.0, hold="linear", substeps=2)
    fast = model.simulate(BWBN, x, 1e-3, hold="linear", substeps=2)
    np.testing.assert_allclose(fast, slow, rtol=1e-9, atol=1e-12 * np.max(np.abs(slow)))
    plain = BWBN.copy()
    plain[[6, 7, 8, 9]] = 0.0  # no degradation, no pinching
    assert mse(slow, model.simulate(plain, x, 1.0, hold="linear", substeps=2)) > 1.0


def test_velocity_input_derives_the_displacement():
    """A velocity record gives the same force as its displacement record, up to the displacement's
    arbitrary origin (x0 absorbs it) and the integration of a linear velocity (exact here)."""
    model = get_model("boucwen_damper")
    t = np.arange(400) * DT
    x = np.sin(2 * np.pi * 0.7 * t) + 0.3 * np.sin(2 * np.pi * 1.9 * t + 1.0)
    v = 2 * np.pi * 0.7 * np.cos(2 * np.pi * 0.7 * t) + 0.3 * 2 * np.pi * 1.9 * np.cos(
        2 * np.pi * 1.9 * t + 1.0
    )
    p = BW.copy()
    p[1] = 0.0  # no spring: the origin of x does not matter
    from_x = model.simulate(p, x, DT, hold="bandlimited", substeps=2, input_kind="displacement")
    from_v = model.simulate(p, v, DT, hold="bandlimited", substeps=2, input_kind="velocity")
    # the ends of a non-periodic record are reconstructed less well (what lies past them is unknown)
    assert mse(from_x[20:-20], from_v[20:-20]) < 1e-6
    assert mse(from_x, from_v) < 1e-3
    # a given velocity channel beside the displacement is used instead of deriving it
    given = model.simulate(p, x, DT, input_kind="displacement", channels={"velocity": v})
    derived = model.simulate(p, x, DT, input_kind="displacement")
    assert not np.array_equal(given, derived) and mse(given, derived) < 1.0


#: a parameter that makes each family blow up: negative rates integrate exponentially
BAD = {
    "boucwen_damper": ("gamma", -60.0),
    "spencer_damper": ("k0", -3000.0),
    "dahl": ("rho", -80.0),
    "bwbn": ("gamma", -50.0),
}


@pytest.mark.parametrize("name", list(CASES))
def test_divergence_is_inf_not_nan(name):
    params, _ = CASES[name]
    model = get_model(name)
    x = 3.0 * motion(seed=3, n=2000)
    bad = params.copy()
    key, value = BAD[name]
    bad[model.param_names.index(key)] = value
    ref = model.simulate(params, x, DT, hold="linear")
    costs = model.cost(np.array([params, bad]), x, ref, DT, hold="linear")
    assert costs[0] < 1e-20
    assert costs[1] == np.inf
    out = model.simulate(bad, x, DT, hold="linear")
    assert not np.isnan(out).any() and np.isinf(out[-1])
