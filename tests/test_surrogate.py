"""The surrogate valve plant: determinism, layout, level contrast, physics and its integrator."""

import numpy as np
import pytest
import xarray as xr
from scipy import integrate
from scipy import signal as sps

from pipeline import data, surrogate
from pipeline.models.base import mse

FS = 500.0
SHORT = 3.0  # seconds: enough strong phase for the checks, a few ms to simulate


def _modal_arx(u: np.ndarray, y: np.ndarray, fs: float) -> tuple[float, float]:
    """Natural frequency (Hz) and damping ratio of a least-squares second-order ARX fit.

    ``y[k] + a1 y[k-1] + a2 y[k-2] = b0 u[k] + b1 u[k-1] + b2 u[k-2]`` is exact for a linear SDOF
    with the relative acceleration out; on the plant it gives the level's effective linear system.
    """
    regressors = np.column_stack([-y[1:-1], -y[:-2], u[2:], u[1:-1], u[:-2]])
    theta, *_ = np.linalg.lstsq(regressors, y[2:], rcond=None)
    pole = np.roots([1.0, theta[0], theta[1]])[0].astype(complex)
    s = np.log(pole) * fs
    return abs(s) / (2 * np.pi), -s.real / abs(s)


def _modal_by_level(ds: xr.Dataset) -> dict[str, tuple[float, float]]:
    return {lab: _modal_arx(u, y, ds.attrs["fs"]) for lab, u, y in data.experiment_arrays(ds)}


def test_deterministic_for_a_seed():
    a = surrogate.valve_surrogate(seed=3, duration=SHORT)
    b = surrogate.valve_surrogate(seed=3, duration=SHORT)
    c = surrogate.valve_surrogate(seed=4, duration=SHORT)
    xr.testing.assert_identical(a, b)
    assert not np.array_equal(a["input"].values, c["input"].values)
    assert not np.array_equal(a["output"].values, c["output"].values)


def test_level_realisation_keyed_by_label_not_position():
    both = surrogate.valve_surrogate(seed=1, duration=SHORT)
    alone = surrogate.valve_surrogate(seed=1, duration=SHORT, levels={"high": 5.0})
    for v in ("input", "output"):
        np.testing.assert_array_equal(alone[v].sel(experiment="high"), both[v].sel(experiment="high"))
    # the two levels are different realisations, not one record scaled
    low, high = both["input"].sel(experiment="low").values, both["input"].sel(experiment="high").values
    assert abs(np.corrcoef(low, high)[0, 1]) < 0.5


def test_layout_valid_and_round_trips(tmp_path):
    ds = surrogate.valve_surrogate(duration=SHORT)
    data.validate(ds)
    assert list(ds["experiment"].values) == ["low", "high"]
    assert ds.sizes["time"] == round(SHORT * FS)
    assert ds.attrs["fs"] == FS
    assert ds.attrs["input_kind"] == "base_acceleration"
    assert ds.attrs["output_kind"] == "acceleration"
    assert "Iwan" in ds.attrs["plant"]
    assert ds.attrs["truth_joint_fraction"] == surrogate.ValvePlant().joint_fraction
    assert ds.attrs["truth_level_high"] == 5.0
    # the command line writes what the function returns
    out = tmp_path / "valve.zarr"
    assert surrogate.main([str(out), "--seed", "0", "--duration", str(SHORT)]) == 0
    back = data.load(out)
    np.testing.assert_array_equal(back["output"].values, ds["output"].values)
    assert back.attrs["truth_slip_max"] == ds.attrs["truth_slip_max"]


def test_high_level_has_larger_rms():
    ds = surrogate.valve_surrogate(duration=SHORT)
    rms = {v: ds[v].std("time") for v in ("input", "output")}
    for v in rms:
        assert float(rms[v].sel(experiment="high")) > 3 * float(rms[v].sel(experiment="low"))


def test_effective_damping_rises_and_frequency_falls_with_level():
    modal = _modal_by_level(surrogate.valve_surrogate(duration=SHORT, noise_nsr=0.0))
    (f_low, zeta_low), (f_high, zeta_high) = modal["low"], modal["high"]
    assert 0.015 < zeta_low < 0.035  # a few per cent at the low level
    assert zeta_high > 1.5 * zeta_low
    assert f_high < f_low - 0.3  # softening: the resonance moves down (Table 5: 15.66 -> 15.12 Hz)
    assert 15.3 < f_low < 16.0


def test_without_joints_the_level_does_not_matter():
    # the check above is a real one: remove the Iwan bank and both levels give the same system
    plant = surrogate.ValvePlant(joint_fraction=0.0)
    modal = _modal_by_level(surrogate.valve_surrogate(duration=SHORT, noise_nsr=0.0, plant=plant))
    (f_low, zeta_low), (f_high, zeta_high) = modal["low"], modal["high"]
    assert zeta_high == pytest.approx(zeta_low, rel=0.01)
    assert zeta_low == pytest.approx(plant.zeta, rel=0.01)
    assert f_high == pytest.approx(f_low, rel=1e-4)
    assert f_low == pytest.approx(plant.f_stick, rel=1e-3)


def test_noise_at_the_requested_ratio():
    clean = surrogate.valve_surrogate(duration=SHORT, noise_nsr=0.0)
    noisy = surrogate.valve_surrogate(duration=SHORT, noise_nsr=35.0)
    xr.testing.assert_identical(clean["input"], noisy["input"])
    for lab in ("low", "high"):
        y0 = clean["output"].sel(experiment=lab).values
        e = noisy["output"].sel(experiment=lab).values - y0
        assert np.std(e) / np.std(y0) == pytest.approx(0.35, rel=0.1)


def _fine_input(n: int, oversample: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return surrogate.base_acceleration((n - 1) * oversample + 1, FS * oversample, n / FS, 5.0, rng)


def test_integrator_linear_case_matches_lsim():
    # no joints: the plant is linear and scipy's lsim (exact for an input linear between samples,
    # as the plant interpolates it) is the reference
    plant = surrogate.ValvePlant(joint_fraction=0.0)
    n, over = 1000, 16
    acc = _fine_input(n, over)
    y = surrogate.simulate_plant(acc, FS, over, plant)
    k0, c0, _, _ = plant.coefficients()
    mu = plant.participation
    # relative acceleration of u'' + c0 u' + k0 u = -mu a: (c0 s + k0) mu / (s^2 + c0 s + k0) - mu
    system = sps.lti([mu * c0, mu * k0], [1.0, c0, k0])
    t = np.arange(acc.size) / (FS * over)
    _, ref, _ = sps.lsim(system, acc, t)
    ref = ref - mu * acc
    assert float(mse(ref[::over], y)) < 1e-10


def test_integrator_with_slip_matches_solve_ivp():
    # a three-element bank integrated as an ODE with the stick/slip switch in the right-hand side
    plant = surrogate.ValvePlant(n_elements=3, slip_min=0.2e-3, slip_max=1.0e-3)
    n, over = 300, 16
    acc = _fine_input(n, over, seed=2)
    y = surrogate.simulate_plant(acc, FS, over, plant)
    k0, c0, k_el, f_el = plant.coefficients()
    mu = plant.participation
    t_fine = np.arange(acc.size) / (FS * over)

    def rhs(t, s):
        u, v, q = s[0], s[1], s[2:]
        a = np.interp(t, t_fine, acc)
        sticking = (np.abs(q) < f_el) | (q * v < 0)
        return np.concatenate([[v, -mu * a - c0 * v - k0 * u - q.sum()], np.where(sticking, k_el * v, 0.0)])

    t_rec = np.arange(n) / FS
    sol = integrate.solve_ivp(
        rhs, (0.0, t_rec[-1]), np.zeros(5), t_eval=t_rec, rtol=1e-9, atol=1e-12, max_step=1 / (FS * over)
    )
    assert sol.success
    u, v, q = sol.y[0], sol.y[1], sol.y[2:]
    a = np.interp(t_rec, t_fine, acc)
    ref = -mu * a - c0 * v - k0 * u - q.sum(axis=0)
    assert np.max(np.abs(sol.y[2:]) / f_el[:, None]) > 0.999  # the elements did slip
    assert float(mse(ref, y)) < 1e-6


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fs": 60.0}, "fs"),
        ({"duration": 0.001}, "duration"),
        ({"levels": {}}, "levels"),
        ({"levels": {"low": -1.0}}, "RMS"),
        ({"noise_nsr": -5.0}, "noise_nsr"),
        ({"oversample": 0}, "oversample"),
    ],
)
def test_bad_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        surrogate.valve_surrogate(**kwargs)


def test_bad_plant_is_refused():
    with pytest.raises(ValueError, match="joint_fraction"):
        surrogate.ValvePlant(joint_fraction=1.0)
