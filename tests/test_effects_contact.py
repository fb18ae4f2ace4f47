"""The one-sided contact and the input dead-zone: kernel against DOP853, off is the nominal, priors,
and end-to-end diagnoses that name each one hidden in a linear oscillator.

The slow reference is :func:`tests.test_effects.reference` (DOP853 at rtol 1e-10, restarted at every
sample with the input held, written from the equations in physical parameters with branches
where the kernel has ``max``/``copysign``).
"""

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from scipy.integrate import solve_ivp

from pipeline.diagnose import diagnose, fit_local, priors, which
from pipeline.models import effects, get_model
from tests.test_diagnose import SMALL, THETA, _scales, baseline_fit, linear_dataset
from tests.test_effects import DT, INPUT_RMS, NOMINAL, N, nmse, reference

FORCE_FAMILIES = ("linear", "boucwen")


@pytest.fixture(scope="module")
def motion():
    """Per force-driven family: an input, and the nominal's RMS displacement and stiffness on it."""
    rng = np.random.default_rng(77)
    out = {}
    for nominal in FORCE_FAMILIES:
        u = rng.standard_normal(N) * INPUT_RMS[nominal]
        x = effects.states(nominal, NOMINAL[nominal], u, DT)["x"]
        out[nominal] = dict(
            u=u, X=float(np.std(x)), k=effects.nominal_stiffness(nominal, NOMINAL[nominal])[0]
        )
    return out


def _check_against_reference(nominal, effect, values, u, *, tol1):
    model = get_model(f"{nominal}+{effect}")
    params = np.concatenate([NOMINAL[nominal], [values[p] for p in effects.EFFECT_SPECS[effect].params]])
    phys = {**dict(zip(effects.FAMILIES[nominal].nominal_params, NOMINAL[nominal], strict=True)), **values}
    ref = reference(nominal, phys, u, DT)
    visible = nmse(ref, get_model(nominal).simulate(NOMINAL[nominal], u, DT))
    err1 = nmse(ref, model.simulate(params, u, DT))
    err4 = nmse(ref, model.simulate(params, u, DT, substeps=4))
    print(f"{nominal}+{effect} {values}: effect {visible:.3g} %, RK4 x1 {err1:.2g} %, x4 {err4:.2g} %")
    assert visible > 1.0  # the effect is large enough that the comparison means something
    assert err4 < 1e-4
    assert err1 < tol1


@pytest.mark.parametrize("nominal", FORCE_FAMILIES)
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_contact_matches_solve_ivp(motion, nominal, side):
    # a stiff stop (three times the nominal's stiffness past the gap) on either side: the kink is
    # crossed often, and RK4 at one step per sample stays within 0.01 % of the output variance
    mo = motion[nominal]
    _check_against_reference(
        nominal, "contact", {"kc": 3.0 * mo["k"], "gap": side * 0.4 * mo["X"]}, mo["u"], tol1=0.01
    )


@pytest.mark.parametrize("nominal", FORCE_FAMILIES)
@pytest.mark.parametrize("share", [0.4, -0.2])
def test_input_deadzone_matches_solve_ivp(motion, nominal, share):
    # a dead-zone of 40 % of the input's RMS, and an over-compensated one (fd < 0)
    mo = motion[nominal]
    _check_against_reference(
        nominal, "input_deadzone", {"fd": share * INPUT_RMS[nominal]}, mo["u"], tol1=0.01
    )


def test_combined_with_every_kernel_variant(motion):
    # contact and dead-zone together, with a cubic spring (n = 2 kernel) or a free Bouc-Wen
    # exponent (general-n kernel): each compiled variant against the reference
    mo = motion["boucwen"]
    common = {"kc": 2.0 * mo["k"], "gap": -0.4 * mo["X"], "fd": 0.3 * INPUT_RMS["boucwen"]}
    for name, extra in (
        ("cubic_stiffness", {"k3": 0.1 * mo["k"] / mo["X"] ** 2}),
        ("bw_exponent", {"dn": 0.5}),
    ):
        model = get_model(f"boucwen+{name}+contact+input_deadzone")
        values = {**extra, **common}
        phys = {
            **dict(zip(effects.FAMILIES["boucwen"].nominal_params, NOMINAL["boucwen"], strict=True)),
            **values,
        }
        ref = reference("boucwen", phys, mo["u"], DT)
        p = np.r_[NOMINAL["boucwen"], [values[n] for n in model.param_names[5:]]]
        err4 = nmse(ref, model.simulate(p, mo["u"], DT, substeps=4))
        print(f"{model.name}: RK4 x4 {err4:.2g} %")
        assert err4 < 1e-4


def test_linear_hold_applies_the_deadzone_to_the_interpolated_input(motion):
    # under the linear hold the input is a ramp over each sample and the dead-zone acts on it at
    # every instant: DOP853 over each sample on the ramp, a contact engaged as well
    mo = motion["linear"]
    u, (m, c, k) = mo["u"], NOMINAL["linear"]
    kc, gap, fd = 2.0 * k, 0.4 * mo["X"], 0.4 * INPUT_RMS["linear"]

    def rhs(t, y, f0, f1):
        f = f0 + (f1 - f0) * t / DT
        f = np.sign(f) * max(abs(f) - fd, 0.0)
        return [y[1], (f - c * y[1] - k * y[0] - kc * max(y[0] - gap, 0.0)) / m]

    y, ref = np.zeros(2), np.empty(N)
    for i in range(N):
        ref[i] = y[0]
        if i < N - 1:
            sol = solve_ivp(rhs, (0.0, DT), y, method="DOP853", rtol=1e-10, atol=1e-14, args=(u[i], u[i + 1]))
            y = sol.y[:, -1]
    model = get_model("linear+contact+input_deadzone")
    p = np.r_[NOMINAL["linear"], kc, gap, fd]
    err = {s: nmse(ref, model.simulate(p, u, DT, substeps=s, hold="linear")) for s in (1, 4, 8)}
    zoh = nmse(ref, model.simulate(p, u, DT, substeps=4))
    print(f"linear hold: RK4 {err} %, the zero-order hold instead {zoh:.2g} %")
    # the ramp crosses +-fd inside RK4 steps (a kink in time the stages do not see): about first
    # order in the step, 0.25 % at one substep (the diagnosis's step check raises substeps), and
    # converging to the reference
    assert err[1] < 0.5 and err[4] < 5e-4 and err[8] < 1e-4
    assert err[8] < err[4] / 3 < err[1] / 100
    assert zoh > 1.0


@pytest.mark.parametrize("nominal", FORCE_FAMILIES)
@pytest.mark.parametrize("hold", ["zoh", "linear"])
def test_switches_at_zero_are_the_nominal(motion, nominal, hold):
    mo = motion[nominal]
    rng = np.random.default_rng(8)
    nom = NOMINAL[nominal] * (1.0 + 0.1 * rng.standard_normal((3, NOMINAL[nominal].size)))
    want = effects.superset_simulate(nominal, nom, mo["u"], DT, hold=hold)
    registered = get_model(nominal).simulate(nom, mo["u"], DT, hold=hold)
    assert np.max(np.abs(want - registered)) <= 1e-11 * np.max(np.abs(registered))
    both = get_model(f"{nominal}+contact+input_deadzone")
    assert both.param_names[-3:] == ("kc", "gap", "fd")
    # switches at zero: the nominal to rounding (this model runs the kernel variant with the extra
    # terms, compiled apart from the nominal's, so the operations may be ordered differently) ...
    off = both.simulate(np.column_stack([nom, np.zeros((3, 3))]), mo["u"], DT, hold=hold)
    assert np.max(np.abs(off - want)) <= 1e-12 * np.max(np.abs(want))
    # ... and the shape parameter at any value, either side, changes not a bit once kc = 0
    for gap in (0.5 * mo["X"], -0.5 * mo["X"]):
        p = np.column_stack([nom, np.tile([0.0, gap, 0.0], (3, 1))])
        assert_array_equal(both.simulate(p, mo["u"], DT, hold=hold), off)


def test_contact_and_deadzone_act_where_they_should(motion):
    mo = motion["linear"]
    u, X, k = mo["u"], mo["X"], mo["k"]
    nominal = get_model("linear").simulate(NOMINAL["linear"], u, DT)
    contact = get_model("linear+contact")
    # a gap beyond the whole motion never engages: the nominal to rounding
    far = contact.simulate(np.r_[NOMINAL["linear"], 5.0 * k, 1.01 * np.max(nominal)], u, DT)
    assert np.max(np.abs(far - nominal)) <= 1e-11 * np.max(np.abs(nominal))
    # a stiff stop at 0.5 X on the positive side holds the excursions (2 X without it) near the
    # gap and leaves the negative ones about as they were (-2.2 X)
    stop = contact.simulate(np.r_[NOMINAL["linear"], 20.0 * k, 0.5 * X], u, DT, substeps=4)
    assert np.max(stop) < 0.9 * X < 0.5 * np.max(nominal)
    assert np.min(stop) == pytest.approx(np.min(nominal), rel=0.1)
    # an input wholly inside the dead-zone moves nothing; one beyond it moves as f - fd sign(f)
    dz = get_model("linear+input_deadzone")
    assert_array_equal(dz.simulate(np.r_[NOMINAL["linear"], 1.01 * np.max(np.abs(u))], u, DT), 0.0)
    fd = 0.3
    big = np.where(u >= 0, 1.0, -1.0) * (np.abs(u) + 5.0)
    shifted = big - fd * np.sign(big)
    want = get_model("linear").simulate(NOMINAL["linear"], shifted, DT)
    got = dz.simulate(np.r_[NOMINAL["linear"], fd], big, DT)
    assert np.max(np.abs(got - want)) <= 1e-11 * np.max(np.abs(want))


def test_priors_of_contact_and_deadzone():
    sc = priors.Scales(
        x_rms=1e-3, v_rms=0.1, v_rms_min=0.05, travel=2.0, k_ref=6680.0, m_ref=1.0, dt=DT, f_rms=9.92
    )
    b = priors.effect_bounds("contact", sc)
    assert b["kc"] == pytest.approx((-0.5 * 6680.0, 10.0 * 6680.0))
    assert b["gap"] == pytest.approx((-3e-3, 3e-3))
    grid = priors.score_grid("contact", sc)
    gaps = sorted(point["gap"] for point in grid)
    assert len(grid) == 10 and gaps[0] == pytest.approx(-2e-3) and gaps[-1] == pytest.approx(2e-3)
    assert min(abs(g) for g in gaps) == pytest.approx(3e-4)
    assert priors.effect_bounds("input_deadzone", sc) == {"fd": pytest.approx((-0.3 * 9.92, 9.92))}
    assert priors.score_grid("input_deadzone", sc) == [{}]
    # without a measured input scale, the elastic force at one RMS displacement stands in for it
    no_f = priors.Scales(x_rms=1e-3, v_rms=0.1, v_rms_min=0.05, travel=2.0, k_ref=6680.0, m_ref=1.0, dt=DT)
    assert priors.effect_bounds("input_deadzone", no_f)["fd"][1] == pytest.approx(6.68)
    # a coarse sampling caps the contact's stiffness where RK4 would go unstable
    coarse = priors.Scales(
        x_rms=1e-3, v_rms=0.1, v_rms_min=0.05, travel=2.0, k_ref=6680.0, m_ref=1.0, dt=0.02
    )
    assert priors.effect_bounds("contact", coarse)["kc"][1] == pytest.approx(
        (0.6 * np.pi / 0.02) ** 2 - 6680.0
    )
    # the measured input scale: the largest RMS over the experiments
    u = np.random.default_rng(1).standard_normal((2, 300)) * np.array([[3.0], [9.0]])
    fitted = priors.fit_scales("linear", NOMINAL["linear"], list(u), DT)
    assert fitted.f_rms == pytest.approx(float(np.sqrt(np.mean(u[1] ** 2))))


@pytest.mark.parametrize(
    ("effect", "values"),
    [
        ("contact", lambda X: {"kc": 0.5 * 6680.0, "gap": 0.5 * X}),
        ("contact", lambda X: {"kc": 0.5 * 6680.0, "gap": -1.2 * X}),
        ("input_deadzone", lambda X: {"fd": 1.0}),
    ],
    ids=["contact+", "contact-", "input_deadzone"],
)
def test_score_test_ranks_contact_and_deadzone_first(effect, values):
    # as tests/test_diagnose.py's score tests: two force levels, 1 % noise, a least-squares baseline
    rng = np.random.default_rng(6)
    inputs = [rng.standard_normal(600) * a for a in (6.0, 9.92)]
    X = float(np.std(effects.states("linear", THETA, inputs[1], DT)["x"]))
    vals = values(X)
    truth = get_model(f"linear+{effect}")
    p = np.concatenate([THETA, list(vals.values())])
    records = []
    for i, u in enumerate(inputs):
        clean = truth.simulate(p, u, DT, substeps=4)
        records.append((f"e{i}", u, clean + 0.01 * np.std(clean) * rng.standard_normal(u.size)))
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
    print(effect, vals, [(r["effect"], round(r["score"], 3), f"{r['p_value']:.1e}") for r in rows[:3]])
    assert rows[0]["effect"] == effect
    assert rows[0]["p_value"] < 1e-3
    assert rows[0]["p_value"] <= rows[1]["p_value"]
    if effect == "contact":  # the best grid point is on the true side
        assert np.sign(rows[0]["grid_point"]["gap"]) == np.sign(vals["gap"])


# --------------------------------------------------------------------------------------------------
# end to end: the linear oscillator at three force levels, 2 % output noise, ``high`` held out

X_HIGH = 1.2e-3  # RMS displacement of the high level (9.92 N RMS), near enough to place a gap


@pytest.mark.parametrize(
    ("effect", "values"),
    [
        # (the negative side is covered by the score-test ranking above; a third diagnosis here,
        # gap -1.0 X_HIGH, was also named contact with shrink 1.0, left out to keep the file fast)
        ("contact", {"kc": 6680.0, "gap": 0.5 * X_HIGH}),
        ("input_deadzone", {"fd": 1.5}),
    ],
    ids=["contact", "input_deadzone"],
)
def test_diagnose_names_a_hidden_mechanism(effect, values):
    ds = linear_dataset(effect, values)
    dg = diagnose(ds, "linear", "high", fit=fit_local(ds), **SMALL)
    print(
        effect, values, "->", dg["effect"], [(r["effect"], round(r["score"], 3)) for r in dg["ranking"][:3]]
    )
    print({key: dg["gap"][key] for key in ("before", "after", "floor", "shrink")})
    assert dg["effect"] == effect
    assert dg["ranking"][0]["effect"] == effect
    assert dg["gap"]["shrink"] > 0.8
