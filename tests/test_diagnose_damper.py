"""Motion-driven nominals of the gap diagnosis (pipeline/models/effects_motion.py): the kernel
against a slow reference, the nominal at switch zero, the priors and data box, and end to end."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import butter, sosfiltfilt

from pipeline.data import make_dataset
from pipeline.databox import data_box, dataset_scales
from pipeline.diagnose import diagnose, fit_local, priors
from pipeline.models import effects, get_model

FS = 100.0
DT = 1.0 / FS
#: a Bouc-Wen damper: c0, k0, x0, alpha, A, beta, gamma, n (yield displacement 0.03, about X / 3)
BW_TRUTH = np.array([1.0, 0.5, 0.0, 33.0, 1.0, 300.0, 800.0, 2.0])


def random_velocity(n: int, rms: float, seed: int) -> np.ndarray:
    """Gaussian velocity low-passed at 3 Hz (zero phase), scaled to ``rms``."""
    rng = np.random.default_rng(seed)
    v = sosfiltfilt(butter(4, 3.0, fs=FS, output="sos"), rng.standard_normal(n + 200))[100:-100]
    return v * rms / np.std(v)


def reference_force(nominal: str, params: dict, v: np.ndarray) -> np.ndarray:
    """The superset force of ``effects_motion`` for a velocity record held over each sample (zero-
    order hold), integrated interval by interval with ``solve_ivp`` (tight tolerances); the
    displacement the cumulated velocity with its least-squares line removed; the delay by
    ``np.interp`` (held at the ends)."""
    p = {"x0": 0.0, "f0": 0.0, "k3": 0.0, "k2": 0.0, "c2": 0.0, "Fc": 0.0, "v_eps": 1.0, "kd": 0.0}
    p.update({"dn": 0.0, "tau": 0.0, "A_h": 0.0, "gamma_h": 0.0, "delta_h": 0.0})
    p.update(params)
    if nominal == "boucwen_damper":
        bz, az, g, b, n = p["alpha"], p["A"], p["gamma"], p["beta"], p["n"] + p["dn"]
    else:
        bz, az, g, b, n = p["A_h"], 1.0, p["gamma_h"], p["delta_h"], 2.0
    x = np.concatenate([[0.0], np.cumsum(v[:-1] * DT)])
    t = np.arange(v.size) * DT
    x = x - np.polyval(np.polyfit(t, x, 1), t)
    z = np.zeros(v.size)
    s = np.zeros(v.size)
    for i in range(v.size - 1):
        vi = v[i]

        def rhs(_t, y, vi=vi):
            zz, ss = y
            return [
                az * (1 - p["kd"] * ss) * vi - g * abs(vi) * zz * abs(zz) ** (n - 1) - b * vi * abs(zz) ** n,
                abs(vi),
            ]

        sol = solve_ivp(rhs, (0.0, DT), [z[i], s[i]], rtol=1e-11, atol=1e-13, method="DOP853")
        z[i + 1], s[i + 1] = sol.y[:, -1]
    xr = x - p["x0"]
    force = (
        p["c0"] * v
        + p["k0"] * (1 - p["kd"] * s) * xr
        + p["k3"] * xr**3
        + p["k2"] * xr**2
        + p["c2"] * v * np.abs(v)
        + p["Fc"] * v / np.sqrt(v**2 + p["v_eps"] ** 2)
        + bz * z
        + p["f0"]
    )
    return np.interp(t - p["tau"], t, force)  # np.interp holds the end values


CASES = {
    "viscous_damper+coulomb_friction+cubic_stiffness+quadratic_stiffness+quadratic_damping"
    "+stiffness_degradation+sensor_delay+hysteresis": {
        "c0": 1.0,
        "k0": 2.0,
        "f0": 0.3,
        "Fc": 0.2,
        "v_eps": 0.1,
        "k3": 40.0,
        "k2": -3.0,
        "c2": 0.4,
        "kd": 0.02,
        "tau": 0.023,
        "A_h": 30.0,
        "gamma_h": 700.0,
        "delta_h": 200.0,
    },
    "boucwen_damper+coulomb_friction+cubic_stiffness+quadratic_damping+bw_exponent"
    "+stiffness_degradation+sensor_delay": {
        **dict(zip(effects.FAMILIES["boucwen_damper"].nominal_params, BW_TRUTH, strict=True)),
        "x0": 0.01,
        "Fc": 0.2,
        "v_eps": 0.1,
        "k3": 40.0,
        "c2": 0.4,
        "dn": -0.5,
        "kd": 0.02,
        "tau": -0.017,
    },
}


@pytest.mark.parametrize("name", list(CASES))
def test_motion_kernel_matches_a_slow_reference(name):
    v = random_velocity(300, 1.0, seed=3)
    values = CASES[name]
    model = get_model(name)
    params = np.array([values[p] for p in model.param_names])
    ref = reference_force(name.split("+")[0], values, v)
    # 16 substeps: n = 1.5 makes |z|^(n - 1) non-smooth at z = 0, where RK4 loses its order
    pred = model.simulate(params, v, DT, substeps=16, input_kind="velocity")
    assert np.max(np.abs(pred - ref)) < 1e-6 * np.max(np.abs(ref))
    # the population path (several members at once) gives each member's own trajectory
    both = model.simulate(np.stack([params, params * 1.01]), v, DT, substeps=16, input_kind="velocity")
    np.testing.assert_array_equal(both[0], pred)
    # its cost is eq. 8 of that trajectory
    y = ref + 0.01 * np.std(ref) * np.random.default_rng(0).standard_normal(ref.size)
    cost = model.cost(params, v, y, DT, substeps=16, input_kind="velocity")
    assert cost == pytest.approx(100 * np.mean((y - pred) ** 2) / np.var(y), rel=1e-10)


@pytest.mark.parametrize("nominal", ["viscous_damper", "boucwen_damper"])
def test_switch_zero_gives_the_nominal_exactly(nominal):
    fam = effects.FAMILIES[nominal]
    theta = BW_TRUTH if nominal == "boucwen_damper" else np.array([1.0, 2.0, 0.3])
    x = np.cumsum(random_velocity(400, 1.0, seed=5)) * DT
    nominal_out = effects.superset_simulate(nominal, theta, x, DT, hold="linear", input_kind="displacement")
    # the superset kernel is the registered model (boucwen_damper's own kernel; viscous_damper is it)
    registered = get_model(nominal).simulate(theta, x, DT, hold="linear", input_kind="displacement")
    np.testing.assert_allclose(nominal_out, registered, rtol=1e-12, atol=1e-12 * np.max(np.abs(registered)))
    for effect in fam.effects:
        spec = effects.EFFECT_SPECS[effect]
        model = get_model(f"{nominal}+{effect}")
        # switch off, every other parameter of the effect away from its off value
        vals = [0.0] + [0.37 + off for off in spec.off[1:]]
        out = model.simulate(np.concatenate([theta, vals]), x, DT, hold="linear", input_kind="displacement")
        np.testing.assert_array_equal(out, nominal_out, err_msg=effect)


def test_derived_motion_and_states():
    v = random_velocity(500, 1.0, seed=7)
    st = effects.states(
        "viscous_damper+hysteresis", [1.0, 0.0, 0.0, 5.0, 100.0, 0.0], v, DT, input_kind="velocity"
    )
    np.testing.assert_array_equal(st["v"], v)  # the given channel is read as given
    t = np.arange(v.size) * DT
    assert abs(np.polyfit(t, st["x"], 1)[0]) < 1e-9  # the integrated displacement is detrended
    # zero-order hold: each step the held velocity's, less the one slope the detrending removed
    assert np.ptp(np.diff(st["x"]) - v[:-1] * DT) < 1e-12
    np.testing.assert_allclose(st["s"][-1], np.sum(np.abs(v[:-1])) * DT, rtol=1e-9)
    assert np.max(np.abs(st["z"])) < 0.1  # w_h bounded by its yield displacement 1 / sqrt(100)
    # with only the hysteretic force on, the force is A_h w_h
    np.testing.assert_allclose(st["force"], 1.0 * v + 5.0 * st["z"], rtol=1e-12)
    # the velocity record of a displacement record is its slopes (central at the samples)
    x = np.cumsum(v) * DT
    st2 = effects.states("viscous_damper", [1.0, 0.0, 0.0], x, DT, input_kind="displacement")
    np.testing.assert_allclose(st2["v"][1:-1], 0.5 * (v[1:-1] + v[2:]), rtol=1e-9)


def damper_dataset(truth: str, params: np.ndarray, *, n: int = 300, nsr: float = 2.0, seed: int = 0):
    """Three velocity levels of a motion-driven damper, noisy force."""
    rng = np.random.default_rng(seed)
    model = get_model(truth)
    inputs, outputs = {}, {}
    for k, (lab, a) in enumerate((("low", 0.6), ("mid", 1.0), ("high", 1.5))):
        v = random_velocity(n, a, seed=seed * 10 + k)
        clean = model.simulate(params, v, DT, substeps=4, input_kind="velocity")
        inputs[lab] = v
        outputs[lab] = clean + rng.standard_normal(n) * nsr / 100.0 * np.std(clean)
    return make_dataset(inputs, outputs, FS, "velocity", "force")


def test_priors_and_data_box_of_a_damper_record():
    ds = damper_dataset("viscous_damper", np.array([2.0, 3.0, 0.5]), nsr=0.0)
    sc = dataset_scales(ds, ["low", "mid"])
    # the damping and the offset from the fit F ~ c v + k x + b; its k is rougher (the fit's
    # displacement is integrated on FFT lines, which a non-periodic record leaks), a scale only
    assert (sc.c, sc.f0) == pytest.approx((2.0, 0.5), rel=0.15)
    assert 1.0 < sc.k < 9.0
    box = data_box("viscous_damper", sc)
    for p, true in zip(("c0", "k0", "f0"), (2.0, 3.0, 0.5), strict=True):
        assert box[p][0] < true < box[p][1]
    inputs = [u for u in ds.input.values]
    scales = priors.fit_scales("viscous_damper", np.array([2.0, 3.0, 0.5]), inputs, DT, input_kind="velocity")
    # the secant stiffness: the nominal's force at the RMS motion over the RMS displacement
    assert scales.k_ref == pytest.approx((2.0 * scales.v_rms + 3.0 * scales.x_rms) / scales.x_rms)
    assert scales.m_ref == 1.0
    b = priors.effect_bounds("hysteresis", scales)
    assert scales.motion and b["A_h"] == pytest.approx((-10 * scales.k_ref, 10 * scales.k_ref))


#: small budgets (the nominal has three parameters) and one round: the verdict is the first effect
SMALL = dict(seeds=2, pop_size=16, generations=40, refit_generations=30, where_generations=10, max_effects=1)
#: the effects nearest a hysteretic loop (a static force-velocity curve, a lag) and the loop itself
CANDIDATES = ["coulomb_friction", "quadratic_damping", "sensor_delay", "hysteresis"]


def test_diagnose_names_hysteresis_on_a_boucwen_damper():
    ds = damper_dataset("boucwen_damper", BW_TRUTH)
    dg = diagnose(ds, "viscous_damper", "high", fit=fit_local(ds), candidates=CANDIDATES, **SMALL)
    assert dg["effect"] == "hysteresis"
    # at small amplitude a loop scores like a lag (sensor_delay may rank first); the refits tell
    assert dg["chosen_by"]["best"] == "hysteresis"
    assert dg["gap"]["shrink"] > 0.8
    assert dg["gap"]["after"] < 0.2 * dg["gap"]["before"]


def test_diagnose_says_none_on_a_viscous_damper():
    ds = damper_dataset("viscous_damper", np.array([1.0, 2.0, 0.3]), seed=1)
    dg = diagnose(ds, "viscous_damper", "high", fit=fit_local(ds), candidates=CANDIDATES, **SMALL)
    assert dg["effect"] == "none"
    assert dg["gap"]["before"] < 1.5 * dg["gap"]["floor"]
