"""The effect library against slow independent references (scipy solve_ivp, DOP853, ZOH input).

The reference right-hand side below is written from the equations of
:mod:`pipeline.models.effects` in physical parameters, without the kernel's table or code.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from pipeline.diagnose import priors
from pipeline.models import effects, get_model

DT = 0.004
N = 200
NOMINAL = {
    "linear": np.array([1.0, 20.0, 6680.0]),
    "boucwen": np.array([1.0, 20.0, 1.5, -1.5, 6680.0]),
    "valve_linear": np.array([5.42, 9687.0, 1.22]),
}
INPUT_RMS = {"linear": 9.92, "boucwen": 9.92, "valve_linear": 1.0}


def nmse(ref: np.ndarray, pred: np.ndarray) -> float:
    return float(100.0 * np.sum((ref - pred) ** 2) / (ref.size * np.var(ref)))


def reference(nominal: str, p: dict, u: np.ndarray, dt: float) -> np.ndarray:
    """DOP853 (rtol 1e-10) restarted at every sample with the input held; physical parameters."""
    g = dict(Fc=0.0, v_eps=1.0, k3=0.0, k2=0.0, c2=0.0, dn=0.0, kd=0.0, tau=0.0, mu2=0.0)
    g.update(w2=1.0, zeta2=1.0, A_h=0.0, gamma_h=0.0, delta_h=0.0, kc=0.0, gap=0.0, fd=0.0)
    g.update(p)
    if nominal == "valve_linear":
        mass, c, k = 1.0, g["P1"], g["P2"]
    else:
        mass, c, k = g["m"], g["c"], g.get("k", 0.0)

    def acc(y, f):
        x, v, z, s, w, wd = y
        f = np.sign(f) * max(abs(f) - g["fd"], 0.0)  # the input dead-zone
        # the one-sided contact engages past the gap, on the gap's side
        stop = g["kc"] * (max(x - g["gap"], 0.0) if g["gap"] >= 0.0 else min(x - g["gap"], 0.0))
        force = (
            (-g["P3"] * f if nominal == "valve_linear" else f)
            - c * v
            - k * (1.0 - g["kd"] * s) * x
            - g["k3"] * x**3
            - g["k2"] * x**2
            - g["c2"] * v * abs(v)
            - g["Fc"] * v / np.sqrt(v**2 + g["v_eps"] ** 2)
            - (z if nominal == "boucwen" else g["A_h"] * z)
            - stop
        )
        coupling = g["mu2"] * mass * (2.0 * g["zeta2"] * g["w2"] * wd + g["w2"] ** 2 * w)
        return (force + coupling) / mass

    def rhs(t, y, f):
        _, v, z, s, w, wd = y
        a = acc(y, f)
        if nominal == "boucwen":
            n = 2.0 + g["dn"]
            az = abs(z)
            dz = g["A"] * (1.0 - g["kd"] * s) * v
            if az > 0:
                dz -= g["alpha"] * abs(v) * z * az ** (n - 1.0) + g["beta"] * v * az**n
        else:
            dz = (1.0 - g["kd"] * s) * v - g["gamma_h"] * abs(v) * z * abs(z) - g["delta_h"] * v * z**2
        a_abs = a + (g["P3"] * f if nominal == "valve_linear" else 0.0)
        dwd = -a_abs - 2.0 * g["zeta2"] * g["w2"] * wd - g["w2"] ** 2 * w
        return [v, a, dz, abs(v), wd, dwd]

    y = np.zeros(6)
    out = np.empty(u.size)
    for i in range(u.size):
        out[i] = acc(y, u[i]) if nominal == "valve_linear" else y[0]
        if i == u.size - 1:
            break
        sol = solve_ivp(rhs, (0.0, dt), y, method="DOP853", rtol=1e-10, atol=1e-14, args=(u[i],))
        assert sol.success
        y = sol.y[:, -1]
    t = np.arange(u.size) * dt
    if g["tau"] != 0.0:
        out = np.interp(t - g["tau"], t, out, left=0.0, right=out[-1])
    return out


@pytest.fixture(scope="module")
def scales():
    """Per family: input, nominal response, and RMS displacement, velocity and final travel."""
    rng = np.random.default_rng(2001)
    out = {}
    for nominal, p in NOMINAL.items():
        u = rng.standard_normal(N) * INPUT_RMS[nominal]
        st = effects.states(nominal, p, u, DT)
        out[nominal] = dict(
            u=u,
            X=float(np.std(st["x"])),
            V=float(np.std(st["v"])),
            S=float(st["s"][-1]),
            k=effects.nominal_stiffness(nominal, p)[0],
        )
    return out


def effect_values(effect: str, sc: dict) -> dict:
    """A clearly visible, stable setting of each effect, scaled to the motion."""
    X, V, S, k = sc["X"], sc["V"], sc["S"], sc["k"]
    w1 = np.sqrt(k)
    return {
        "coulomb_friction": dict(Fc=0.15 * k * X, v_eps=0.1 * V),
        "cubic_stiffness": dict(k3=0.1 * k / X**2),
        "quadratic_stiffness": dict(k2=0.1 * k / X),
        "quadratic_damping": dict(c2=0.2 * k * X / V**2),
        "bw_exponent": dict(dn=0.5),
        "linear_stiffness": dict(k=0.3 * k),
        "stiffness_degradation": dict(kd=0.3 / S),
        "sensor_delay": dict(tau=2.5 * DT),
        "second_mode": dict(mu2=0.1, w2=2.0 * w1, zeta2=0.05),
        "hysteresis": dict(A_h=0.3 * k, gamma_h=0.5 / X**2, delta_h=0.3 / X**2),
        "contact": dict(kc=0.5 * k, gap=0.5 * X),
        "input_deadzone": dict(fd=0.5 * INPUT_RMS["linear"]),
    }[effect]


# the force-driven families (the motion-driven ones: tests/test_diagnose_damper.py)
CASES = [(nom, e) for nom, fam in effects.FAMILIES.items() if not fam.motion for e in fam.effects]


@pytest.mark.parametrize(("nominal", "effect"), CASES)
def test_effect_matches_solve_ivp(scales, nominal, effect):
    sc = scales[nominal]
    values = effect_values(effect, sc)
    model = get_model(f"{nominal}+{effect}")
    assert model.param_names == (*effects.FAMILIES[nominal].nominal_params, *values)
    params = np.concatenate([NOMINAL[nominal], list(values.values())])
    ref = reference(
        nominal,
        {**dict(zip(effects.FAMILIES[nominal].nominal_params, NOMINAL[nominal], strict=True)), **values},
        sc["u"],
        DT,
    )
    plain = get_model(nominal).simulate(NOMINAL[nominal], sc["u"], DT)
    # the effect is large enough that the comparison means something
    assert nmse(ref, plain) > 0.3
    got = model.simulate(params, sc["u"], DT, substeps=4)
    assert got.shape == (N,)
    err1 = nmse(ref, model.simulate(params, sc["u"], DT))
    err4 = nmse(ref, got)
    assert err4 < 1e-4
    assert err1 < 0.05
    assert_allclose(model.cost(params, sc["u"], ref, DT, substeps=4), nmse(ref, got), rtol=1e-9)


@pytest.mark.parametrize(("nominal", "effect"), CASES)
def test_effect_at_zero_is_the_nominal(scales, nominal, effect):
    sc = scales[nominal]
    values = effect_values(effect, sc)
    spec = effects.EFFECT_SPECS[effect]
    # switch off; the shape and fixed parameters keep their (non-default) values
    values[spec.switch] = 0.0
    model = get_model(f"{nominal}+{effect}")
    rng = np.random.default_rng(5)
    nom = NOMINAL[nominal] * (1.0 + 0.1 * rng.standard_normal((3, NOMINAL[nominal].size)))
    params = np.column_stack([nom, np.tile(list(values.values()), (3, 1))])
    want = get_model(nominal).simulate(nom, sc["u"], DT)
    got = model.simulate(params, sc["u"], DT)
    scale = np.max(np.abs(want), axis=1, keepdims=True)
    assert np.all(np.abs(got - want) <= 1e-11 * scale)


def test_combined_effects_at_zero_and_names(scales):
    sc = scales["boucwen"]
    name = "boucwen+sensor_delay+cubic_stiffness+bw_exponent"
    model = get_model(name)
    assert model.name == "boucwen+cubic_stiffness+bw_exponent+sensor_delay"
    assert get_model(model.name) is model  # cached
    assert model.param_names == ("m", "c", "alpha", "beta", "A", "k3", "dn", "tau")
    p = np.concatenate([NOMINAL["boucwen"], [0.0, 0.0, 0.0]])
    want = get_model("boucwen").simulate(NOMINAL["boucwen"], sc["u"], DT)
    assert_allclose(model.simulate(p, sc["u"], DT), want, rtol=0, atol=1e-12 * np.max(np.abs(want)))
    for bad in ("linear+bw_exponent", "linear+nonsense", "nonsense+cubic_stiffness", "linear+k3+k3"):
        with pytest.raises(KeyError):
            get_model(bad)


def test_two_effects_match_solve_ivp(scales):
    sc = scales["linear"]
    values = {**effect_values("cubic_stiffness", sc), **effect_values("coulomb_friction", sc)}
    model = get_model("linear+cubic_stiffness+coulomb_friction")
    assert model.param_names == ("m", "c", "k", "Fc", "v_eps", "k3")
    p = dict(zip(("m", "c", "k"), NOMINAL["linear"], strict=True), **values)
    ref = reference("linear", p, sc["u"], DT)
    got = model.simulate(np.array([p[n] for n in model.param_names]), sc["u"], DT, substeps=4)
    assert nmse(ref, got) < 1e-4


def test_divergence_gives_inf(scales):
    sc = scales["linear"]
    model = get_model("linear+cubic_stiffness")
    # a negative cubic spring far beyond the bounds: the spring softens into a runaway
    pop = np.array([[1.0, 20.0, 6680.0, 0.0], [1.0, 20.0, 6680.0, -1e4 * 6680.0 / sc["X"] ** 2]])
    y = model.simulate(pop, sc["u"] * 5, DT)
    assert np.all(np.isfinite(y[0]))
    assert y[1, -1] == np.inf and not np.any(np.isnan(y[1]))
    cost = model.cost(pop, sc["u"] * 5, y[0], DT)
    assert cost[0] == 0.0 and cost[1] == np.inf


def test_bounds_contain_off_and_scale_with_data():
    sc = priors.Scales(x_rms=1e-3, v_rms=0.1, v_rms_min=0.05, travel=2.0, k_ref=6680.0, m_ref=1.0, dt=DT)
    for effect in effects.EFFECTS:
        spec = effects.EFFECT_SPECS[effect]
        b = priors.effect_bounds(effect, sc)
        assert set(b) == set(spec.params)
        lo, hi = b[spec.switch]
        assert lo < 0.0 < hi
        for point in priors.score_grid(effect, sc):
            for name, value in point.items():
                assert b[name][0] <= value <= b[name][1]
    doubled = priors.Scales(x_rms=2e-3, v_rms=0.1, v_rms_min=0.05, travel=2.0, k_ref=6680.0, m_ref=1.0, dt=DT)
    assert priors.effect_bounds("cubic_stiffness", doubled)["k3"][1] == pytest.approx(
        priors.effect_bounds("cubic_stiffness", sc)["k3"][1] / 4
    )


@pytest.mark.parametrize("nominal", ["linear", "valve_linear"])
def test_linear_input_hold_at_zero_is_the_nominal(scales, nominal):
    """With the input interpolated between samples the superset still reduces to the nominal."""
    sc = scales[nominal]
    model = get_model(f"{nominal}+cubic_stiffness")
    p = np.concatenate([NOMINAL[nominal], [0.0]])
    want = get_model(nominal).simulate(NOMINAL[nominal], sc["u"], DT, hold="linear")
    got = model.simulate(p, sc["u"], DT, hold="linear")
    assert_allclose(got, want, rtol=0, atol=1e-11 * np.max(np.abs(want)))
    # and the hold matters (else the comparison proves nothing)
    assert nmse(want, model.simulate(p, sc["u"], DT)) > 0.1
