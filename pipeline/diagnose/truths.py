"""Hidden truths of the blind study, simulated independently of the effect library.

The blind study (:mod:`pipeline.diagnose.blind`) asks whether the diagnosis names the mechanism
behind a misfit when the data were *not* made with its own formulas. This module therefore shares
no code with :mod:`pipeline.models.effects` (nor with the package's integrators): each mechanism
is written with *another* law than the library's, the input is a continuous-time signal (an exact
multisine or a cubic spline through a band-limited record) evaluated at every integration stage,
and the equations are integrated by a classical RK4 of its own at ``substeps`` (default 32) steps
per sample, the output then sampled (and, for a delay, read between the steps by cubic Hermite
interpolation, exact to the integrator's accuracy).

Nominal systems (state ``x, v``; output the displacement ``x``)
----------------------------------------------------------------
``linear``   ``m x'' + c x' + D k x + F_e = f_e``
``boucwen``  ``m x'' + c x' + z + k_l x + F_e = f_e``,
             ``z' = D A v - alpha |v| z |z|^(n-1) - beta v |z|^n`` (paper eq. 11 at ``n = 2``,
             ``k_l = 0``, ``D = 1``)

with ``F_e`` the hidden mechanism's force, ``f_e`` the input after the input path and ``D`` a
stiffness-degradation factor (1 unless degradation is hidden). With every mechanism off these are
the package's ``linear`` and ``boucwen`` models exactly, which ``tests/test_truths.py`` checks.

Hidden mechanisms (the label is what the diagnosis should name; ``law`` is recorded in the label)
-------------------------------------------------------------------------------------------------
``coulomb_friction``      law ``stribeck``: ``F = (F_c + (F_s - F_c) e^{-(v/v_s)^2}) tanh(v / v_e)``
    with a sharp ``v_e`` (0.3-1 % of the RMS velocity; the library smooths at 10 %); or law
    ``lugre``: bristle state ``q``, ``q' = v - sigma_0 |v| q / g(v)``, ``F = sigma_0 q + sigma_1 q'``,
    ``g`` the Stribeck curve above (stick-slip with pre-sliding compliance).
``cubic_stiffness``       ``F = k_3 x^3 + k_5 x^5`` (hardening polynomial, both terms > 0).
``quadratic_stiffness``   ``F = sigma K_2 2 (e^{sigma b x} - 1 - sigma b x) / b^2``: an exponential
    asymmetric spring (stiffer on the ``sigma`` side, softer on the other), ``K_2 x^2`` near 0.
``quadratic_damping``     ``F = c_p |v|^p v``, ``p`` in 0.8-1.3 (the library's ``p = 1``).
``bw_exponent``           Bouc-Wen nominal with ``n = 2 +- s`` (``boucwen`` only).
``linear_stiffness``      an added linear spring ``k_l x`` (``boucwen`` only).
``stiffness_degradation`` ``D = exp(-d E)`` with ``E' = c v^2`` the energy the damper has
    dissipated (the library loses stiffness with travel ``int |v|``).
``sensor_delay``          ``y(t_i) = x(t_i - tau)``, an exact continuous-time delay (``x = 0``
    before the start).
``second_mode``           a 2-DOF chain in absolute coordinates: a second mass ``m_2`` tied to the
    measured one by ``k_12, c_12``, ``F = k_12 (x - x_2) + c_12 (v - v_2)``,
    ``m_2 x_2'' = F``.
``hysteresis``            an ``n = 1`` Bouc-Wen (Dahl-like) element on the linear nominal
    (``linear`` only): ``F = r``, ``r' = k_h v - gamma |v| r - beta v |r|``, ``k_h / (gamma + beta)``
    its yield force.
``contact``               a one-sided Hertzian stop with Hunt-Crossley damping past a signed gap
    ``g``: ``delta = sigma (x - g)``, ``F = sigma K_c delta_+^{3/2} max(1 + lambda sigma v, 0)``
    (the library's contact is piecewise linear).
``input_deadzone``        a smooth asymmetric dead-zone on the force path,
    ``f_e = f - d_+- tanh(f / d_+-)`` with ``d_+`` for ``f > 0`` and ``d_-`` for ``f < 0``
    (the library's is hard and symmetric).
``none``                  the nominal alone.

Severities (:data:`SEVERITY`) are relative to the truth's own motion on the held-out input, as in
the library-made study: ``X``, ``V`` RMS displacement and velocity, ``k`` the nominal's
stiffness (``k`` or ``A``), ``F`` the input RMS, ``E`` the damper's dissipated energy and ``dt`` the
sample interval; :func:`draw_mechanism` documents each. Every shape parameter is drawn from a range
of its own, not from the diagnosis's score-test grids.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.interpolate import CubicSpline
from scipy.signal import butter, sosfilt

#: the mechanism labels each nominal's truths can hide (``none`` aside)
TRUTH_LABELS = {
    "linear": (
        "coulomb_friction",
        "cubic_stiffness",
        "quadratic_stiffness",
        "quadratic_damping",
        "stiffness_degradation",
        "sensor_delay",
        "second_mode",
        "hysteresis",
        "contact",
        "input_deadzone",
    ),
    "boucwen": (
        "coulomb_friction",
        "cubic_stiffness",
        "quadratic_stiffness",
        "quadratic_damping",
        "bw_exponent",
        "linear_stiffness",
        "stiffness_degradation",
        "sensor_delay",
        "second_mode",
        "contact",
        "input_deadzone",
    ),
}
NOMINAL_PARAMS = {"linear": ("m", "c", "k"), "boucwen": ("m", "c", "alpha", "beta", "A")}
#: severity ranges (log-uniform), units in :func:`draw_mechanism`
SEVERITY = {
    "coulomb_friction": (0.01, 0.2),
    "cubic_stiffness": (0.02, 0.3),
    "quadratic_stiffness": (0.015, 0.12),
    "quadratic_damping": (0.03, 0.4),
    "bw_exponent": (0.1, 0.8),
    "linear_stiffness": (0.03, 0.4),
    "stiffness_degradation": (0.03, 0.3),
    "sensor_delay": (0.2, 2.5),
    "second_mode": (0.02, 0.12),
    "hysteresis": (0.05, 0.4),
    "contact": (0.1, 1.5),
    "input_deadzone": (0.03, 0.3),
}
#: the largest severity a draw may be rescaled to (to be seen, :mod:`pipeline.diagnose.blind`):
#: three times its range, and ``n >= 1`` for the Bouc-Wen exponent (``n = 2 - s`` turns the loop
#: inside out at ``s >= 2``)
SEVERITY_CAP = {label: 3.0 * hi for label, (_lo, hi) in SEVERITY.items()} | {"bw_exponent": 1.0}

# mechanism codes of the kernel
_NONE, _STRIBECK, _LUGRE, _HARDEN, _EXPSPRING, _DRAG = 0, 1, 2, 3, 4, 5
_DEGRADE, _TWODOF, _DAHL, _HERTZ, _DEADZONE = 6, 7, 8, 9, 10
_CODE = {
    "none": _NONE,
    "stribeck": _STRIBECK,
    "lugre": _LUGRE,
    "hardening": _HARDEN,
    "exponential": _EXPSPRING,
    "power_drag": _DRAG,
    "bw_n": _NONE,
    "added_spring": _NONE,
    "energy": _DEGRADE,
    "delay": _NONE,
    "chain": _TWODOF,
    "bw_n1": _DAHL,
    "hertz": _HERTZ,
    "smooth_deadzone": _DEADZONE,
}
#: per law, its parameters in the kernel's effect slots ``p[8:]``
LAW_PARAMS = {
    "none": (),
    "stribeck": ("Fc", "Fs", "vs", "ve"),
    "lugre": ("Fc", "Fs", "vs", "sigma0", "sigma1"),
    "hardening": ("k3", "k5"),
    "exponential": ("K2", "b", "side"),
    "power_drag": ("cp", "p"),
    "bw_n": ("n",),
    "added_spring": ("kl",),
    "energy": ("d",),
    "delay": ("tau",),
    "chain": ("m2", "k12", "c12"),
    "bw_n1": ("kh", "gamma", "beta_h"),
    "hertz": ("Kc", "gap", "lam"),
    "smooth_deadzone": ("d_pos", "d_neg"),
}
_N_STATES = 5
_E = 8  # first effect slot of the parameter vector


# --------------------------------------------------------------------------------------------------
# continuous-time inputs


@dataclass(frozen=True)
class Multisine:
    """``f(t) = sum_k a_k cos(2 pi f_k t + phi_k)``, exact at every time."""

    freqs: np.ndarray
    amps: np.ndarray
    phases: np.ndarray

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        out = np.zeros_like(t)
        for f, a, p in zip(self.freqs, self.amps, self.phases, strict=True):
            out += a * np.cos(2.0 * np.pi * f * t + p)
        return out


@dataclass(frozen=True)
class Sampled:
    """A sampled record read in continuous time: a cubic spline through the samples
    (``kind="cubic"``, not-a-knot) or straight lines between them (``kind="linear"``, the
    package's linear hold; used by the tests)."""

    u: np.ndarray
    dt: float
    kind: str = "cubic"
    _spline: CubicSpline | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind == "cubic":
            t = np.arange(self.u.size) * self.dt
            object.__setattr__(self, "_spline", CubicSpline(t, self.u))
        elif self.kind != "linear":
            raise ValueError(f"kind must be 'cubic' or 'linear'; got {self.kind!r}")

    def __call__(self, t: np.ndarray) -> np.ndarray:
        if self._spline is not None:
            return self._spline(t)
        return np.interp(t, np.arange(self.u.size) * self.dt, self.u)


def multisine(
    n_samples: int, fs: float, rms: float, band: tuple[float, float], rng: np.random.Generator
) -> Multisine:
    """A random-phase multisine of flat amplitude on the record's frequency lines ``j fs / N``
    inside ``band`` (Hz), scaled so that its samples have RMS ``rms`` (exact: the lines are
    orthogonal over the record)."""
    lines = np.arange(1, n_samples // 2) * fs / n_samples
    freqs = lines[(lines >= band[0]) & (lines <= band[1])]
    if freqs.size == 0:
        raise ValueError(f"no frequency line of a {n_samples}-sample record at {fs} Hz in {band} Hz")
    amps = np.full(freqs.size, rms * np.sqrt(2.0 / freqs.size))
    return Multisine(freqs, amps, rng.uniform(0.0, 2.0 * np.pi, freqs.size))


def filtered_gaussian(
    n_samples: int, fs: float, rms: float, cutoff: float, rng: np.random.Generator, *, order: int = 4
) -> Sampled:
    """Gaussian white noise through a Butterworth low-pass at ``cutoff`` Hz (its start-up transient
    discarded), scaled to RMS ``rms``, read in continuous time through a cubic spline."""
    warm = 400
    sos = butter(order, cutoff / (0.5 * fs), output="sos")
    u = sosfilt(sos, rng.standard_normal(n_samples + warm))[warm:]
    return Sampled(u * (rms / np.sqrt(np.mean(u**2))), 1.0 / fs)


# --------------------------------------------------------------------------------------------------
# measurement noise


def coloured_noise(kind: str, n: int, rng: np.random.Generator, *, phi: float = 0.7) -> np.ndarray:
    """Unit-variance measurement noise: ``white``; ``ar1``, ``e_t = phi e_{t-1} + sqrt(1 - phi^2) w_t``
    started stationary; ``pink``, a 1/f power spectrum (white noise shaped by ``f^{-1/2}`` in the
    frequency domain, no DC), scaled to unit sample variance."""
    w = rng.standard_normal(n)
    if kind == "white":
        return w
    if kind == "ar1":
        e = np.empty(n)
        e[0] = w[0]
        s = np.sqrt(1.0 - phi**2)
        for i in range(1, n):
            e[i] = phi * e[i - 1] + s * w[i]
        return e
    if kind == "pink":
        spec = np.fft.rfft(w)
        f = np.arange(spec.size, dtype=float)
        spec[0] = 0.0
        spec[1:] /= np.sqrt(f[1:])
        e = np.fft.irfft(spec, n)
        return e / np.std(e)
    raise ValueError(f"unknown noise kind {kind!r}; known: white, ar1, pink")


# --------------------------------------------------------------------------------------------------
# kernel: the equations of the module docstring, RK4 on a fixed step


@njit(cache=True)
def _rhs(y, f, p, code, bw, dy):
    x, v = y[0], y[1]
    m, c = p[0], p[1]
    # the input path
    if code == _DEADZONE:
        d = p[_E] if f > 0.0 else p[_E + 1]
        f = f - d * np.tanh(f / d)
    # stiffness degradation with the damper's dissipated energy y[3]
    deg = np.exp(-p[_E] * y[3]) if code == _DEGRADE else 1.0
    force = c * v
    if bw:
        z = y[2]
        n = p[6]
        az = abs(z)
        if n == 2.0:
            dz = deg * p[3] * v - p[4] * abs(v) * z * az - p[5] * v * z * z
        elif az > 0.0:
            pw = az ** (n - 1.0)
            dz = deg * p[3] * v - p[4] * abs(v) * z * pw - p[5] * v * az * pw
        else:
            dz = deg * p[3] * v
        dy[2] = dz
        force += z + p[7] * x
    else:
        dy[2] = 0.0
        force += deg * p[2] * x
    dy[3] = 0.0
    dy[4] = 0.0
    if code == _STRIBECK:
        g = p[_E] + (p[_E + 1] - p[_E]) * np.exp(-((v / p[_E + 2]) ** 2))
        force += g * np.tanh(v / p[_E + 3])
    elif code == _LUGRE:
        g = p[_E] + (p[_E + 1] - p[_E]) * np.exp(-((v / p[_E + 2]) ** 2))
        s0 = p[_E + 3]
        dq = v - s0 * abs(v) * y[3] / g
        dy[3] = dq
        force += s0 * y[3] + p[_E + 4] * dq
    elif code == _HARDEN:
        xx = x * x
        force += x * xx * (p[_E] + p[_E + 1] * xx)
    elif code == _EXPSPRING:
        side = p[_E + 2]
        b = p[_E + 1]
        arg = min(side * b * x, 50.0)  # a diverging record is caught by the caller, not by overflow
        force += side * p[_E] * 2.0 * (np.exp(arg) - 1.0 - arg) / (b * b)
    elif code == _DRAG:
        force += p[_E] * abs(v) ** p[_E + 1] * v
    elif code == _DEGRADE:
        dy[3] = c * v * v
    elif code == _TWODOF:
        link = p[_E + 1] * (x - y[3]) + p[_E + 2] * (v - y[4])
        force += link
        dy[3] = y[4]
        dy[4] = link / p[_E]
    elif code == _DAHL:
        r = y[3]
        dy[3] = p[_E] * v - p[_E + 1] * abs(v) * r - p[_E + 2] * v * abs(r)
        force += r
    elif code == _HERTZ:
        gap = p[_E + 1]
        side = 1.0 if gap >= 0.0 else -1.0
        pen = side * (x - gap)
        if pen > 0.0:
            force += side * p[_E] * pen**1.5 * max(1.0 + p[_E + 2] * side * v, 0.0)
    dy[0] = v
    dy[1] = (f - force) / m


@njit(cache=True)
def _integrate(p, code, bw, us, n_samples, substeps, dt, xs, vs):
    # us: the input at every half step, us[j] = f(j h / 2); xs, vs: x and v at every step
    h = dt / substeps
    y = np.zeros(_N_STATES)
    k1 = np.empty(_N_STATES)
    k2 = np.empty(_N_STATES)
    k3 = np.empty(_N_STATES)
    k4 = np.empty(_N_STATES)
    yt = np.empty(_N_STATES)
    xs[0] = 0.0
    vs[0] = 0.0
    n_steps = (n_samples - 1) * substeps
    for j in range(n_steps):
        _rhs(y, us[2 * j], p, code, bw, k1)
        for s in range(_N_STATES):
            yt[s] = y[s] + 0.5 * h * k1[s]
        _rhs(yt, us[2 * j + 1], p, code, bw, k2)
        for s in range(_N_STATES):
            yt[s] = y[s] + 0.5 * h * k2[s]
        _rhs(yt, us[2 * j + 1], p, code, bw, k3)
        for s in range(_N_STATES):
            yt[s] = y[s] + h * k3[s]
        _rhs(yt, us[2 * j + 2], p, code, bw, k4)
        for s in range(_N_STATES):
            y[s] += h / 6.0 * (k1[s] + 2.0 * k2[s] + 2.0 * k3[s] + k4[s])
        xs[j + 1] = y[0]
        vs[j + 1] = y[1]
        if not (abs(y[0]) < 1e6 and abs(y[1]) < 1e8 and abs(y[2]) < 1e12 and abs(y[3]) < 1e12):
            for i in range(j + 1, n_steps + 1):
                xs[i] = np.inf
                vs[i] = np.inf
            return


# --------------------------------------------------------------------------------------------------
# the truth


@dataclass(frozen=True)
class Truth:
    """One hidden system: a nominal, its parameters, and a mechanism law with its parameters.

    Attributes
    ----------
    nominal : ``"linear"`` or ``"boucwen"``.
    theta : nominal parameters in the order of :data:`NOMINAL_PARAMS`.
    law : a key of :data:`LAW_PARAMS` (``"none"``: the nominal alone).
    params : the law's parameters by name.
    """

    nominal: str
    theta: np.ndarray
    law: str = "none"
    params: Mapping[str, float] = field(default_factory=dict)

    def vector(self) -> np.ndarray:
        """The kernel's parameter vector: ``[m, c, k, A, alpha, beta, n, k_l, effect slots...]``."""
        p = np.zeros(_E + 6)
        th = np.asarray(self.theta, float)
        if self.nominal == "linear":
            p[0], p[1], p[2] = th
            p[6] = 2.0
        elif self.nominal == "boucwen":
            p[0], p[1] = th[0], th[1]
            p[4], p[5], p[3] = th[2], th[3], th[4]
            p[6] = 2.0
        else:
            raise ValueError(f"truths exist for nominal 'linear' or 'boucwen'; got {self.nominal!r}")
        if self.law == "bw_n":
            p[6] = float(self.params["n"])
        elif self.law == "added_spring":
            p[7] = float(self.params["kl"])
        elif self.law not in ("none", "delay"):
            for i, name in enumerate(LAW_PARAMS[self.law]):
                p[_E + i] = float(self.params[name])
        return p

    def simulate(
        self, u: Multisine | Sampled, n_samples: int, dt: float, *, substeps: int = 32
    ) -> np.ndarray:
        """The output at ``t_i = i dt``, ``i < n_samples``, from rest, for the continuous input ``u``;
        ``+inf`` from where the motion diverges."""
        return self.simulate_stages(stage_values(u, n_samples, dt, substeps), n_samples, dt, substeps)

    def simulate_stages(self, us: np.ndarray, n_samples: int, dt: float, substeps: int) -> np.ndarray:
        """:meth:`simulate` from the input already evaluated at every half step
        (:func:`stage_values`; one evaluation serves many truths on one input)."""
        h = dt / substeps
        n_steps = (n_samples - 1) * substeps
        if us.shape != (2 * n_steps + 1,):
            raise ValueError(f"us must hold the input at {2 * n_steps + 1} half steps; got {us.shape}")
        xs, vs = np.empty(n_steps + 1), np.empty(n_steps + 1)
        bw = self.nominal == "boucwen"
        _integrate(self.vector(), _CODE[self.law], bw, us, n_samples, substeps, dt, xs, vs)
        if self.law != "delay":
            return xs[::substeps].copy()
        return hermite_at(xs, vs, h, np.arange(n_samples) * dt - float(self.params["tau"]))


def stage_values(u: Multisine | Sampled, n_samples: int, dt: float, substeps: int) -> np.ndarray:
    """The continuous input at every half step ``j h / 2`` of the integration, ``h = dt / substeps``."""
    j = np.arange(2 * (n_samples - 1) * substeps + 1)
    return np.ascontiguousarray(u(j * (0.5 * dt / substeps)), float)


def hermite_at(x: np.ndarray, v: np.ndarray, h: float, t: np.ndarray) -> np.ndarray:
    """``x(t)`` from its values and slopes ``v = x'`` on the grid ``j h`` by cubic Hermite
    interpolation (0 before the start: the system rests until the input starts at ``t = 0``)."""
    t = np.asarray(t, float)
    out = np.zeros_like(t)
    inside = t >= 0.0
    pos = np.minimum(t[inside] / h, x.size - 1 - 1e-12)
    j = np.floor(pos).astype(int)
    s = pos - j
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    out[inside] = h00 * x[j] + h10 * h * v[j] + h01 * x[j + 1] + h11 * h * v[j + 1]
    return out


def nominal_stiffness(nominal: str, theta: np.ndarray) -> float:
    """The nominal's elastic scale: ``k`` (linear) or ``A`` (Bouc-Wen)."""
    return float(theta[2] if nominal == "linear" else theta[4])


def draw_mechanism(
    label: str, severity: float, motion: Mapping[str, float], nominal: str, rng: np.random.Generator
) -> tuple[str, dict]:
    """The law and physical parameters of mechanism ``label`` at ``severity``.

    ``motion`` holds the nominal truth's ``X``, ``V`` (RMS displacement and velocity on the
    held-out input), ``k`` (its stiffness scale), ``m``, ``c``, ``F`` (the held-out input's RMS),
    ``E`` (the energy its damper dissipates over the held-out record) and ``dt``. Severity ``s``:

    - ``coulomb_friction``: ``F_c = s k X``, ``F_s`` 1-1.5 ``F_c``, ``v_s`` 0.05-0.3 ``V``; Stribeck
      ``v_e`` 0.3-1 % of ``V``; LuGre bristle deflection ``F_c / sigma_0`` 3-6 % of ``X``,
      ``sigma_1`` 5-20 % of ``c``;
    - ``cubic_stiffness``: ``k_3 = s w k / X^2``, ``k_5 = s (1 - w) k / (5 X^4)``, ``w`` 0.3-1;
    - ``quadratic_stiffness``: ``K_2 = s k / X``, ``b`` 0.3-1 per ``X``, side +-1;
    - ``quadratic_damping``: ``c_p = s k X / V^{p+1}``, ``p`` 0.8-1.3;
    - ``bw_exponent``: ``n = 2 +- s``;  ``linear_stiffness``: ``k_l = s k``;
    - ``stiffness_degradation``: ``d = -ln(1 - s) / E`` (the fraction ``s`` lost by the end of the
      held-out record);
    - ``sensor_delay``: ``tau = s dt``;
    - ``second_mode``: ``m_2 = s m``, ``k_12 = m_2 w_2^2`` with ``w_2`` 1.6-3 times the nominal's
      ``omega``, ``c_12 = 2 zeta m_2 w_2``, ``zeta`` 0.01-0.05;
    - ``hysteresis``: ``k_h = s k``, yield displacement ``x_y`` 0.7-1.5 ``X`` (``gamma + beta =
      1 / x_y``, ``gamma`` 50-100 % of it);
    - ``contact``: ``K_c = s k / sqrt(X)`` (a force ``s k X`` at a penetration ``X``), gap 0.5-1.5
      ``X`` on a random side, ``lambda`` 0-0.5 per ``V``;
    - ``input_deadzone``: ``d_+ = s F``, ``d_-`` 0.6-1.4 ``d_+``.
    """
    X, V, k, m, c, F, E, dt = (motion[key] for key in ("X", "V", "k", "m", "c", "F", "E", "dt"))
    sign = 1.0 if rng.random() < 0.5 else -1.0
    if label == "none":
        return "none", {}
    if label == "coulomb_friction":
        base = {"Fc": severity * k * X, "Fs": 0.0, "vs": rng.uniform(0.05, 0.3) * V}
        base["Fs"] = base["Fc"] * rng.uniform(1.0, 1.5)
        if rng.random() < 0.5:
            return "stribeck", {**base, "ve": rng.uniform(0.003, 0.01) * V}
        # pre-sliding deflection 3-6 % of X: stiffer bristles would need a finer step than 32 per sample
        s0 = base["Fc"] / (rng.uniform(0.03, 0.06) * X)
        return "lugre", {**base, "sigma0": s0, "sigma1": rng.uniform(0.05, 0.2) * c}
    if label == "cubic_stiffness":
        w = rng.uniform(0.3, 1.0)
        return "hardening", {"k3": severity * w * k / X**2, "k5": severity * (1 - w) * k / (5 * X**4)}
    if label == "quadratic_stiffness":
        return "exponential", {"K2": severity * k / X, "b": rng.uniform(0.3, 1.0) / X, "side": sign}
    if label == "quadratic_damping":
        p = rng.uniform(0.8, 1.3)
        return "power_drag", {"cp": severity * k * X / V ** (p + 1), "p": p}
    if label == "bw_exponent":
        if nominal != "boucwen":
            raise ValueError("bw_exponent hides in the boucwen nominal only")
        return "bw_n", {"n": 2.0 + sign * severity}
    if label == "linear_stiffness":
        if nominal != "boucwen":
            raise ValueError("linear_stiffness hides in the boucwen nominal only")
        return "added_spring", {"kl": severity * k}
    if label == "stiffness_degradation":
        return "energy", {"d": -np.log1p(-min(severity, 0.9)) / E}
    if label == "sensor_delay":
        return "delay", {"tau": severity * dt}
    if label == "second_mode":
        w2 = rng.uniform(1.6, 3.0) * np.sqrt(k / m)
        m2 = severity * m
        return "chain", {"m2": m2, "k12": m2 * w2**2, "c12": 2 * rng.uniform(0.01, 0.05) * m2 * w2}
    if label == "hysteresis":
        if nominal != "linear":
            raise ValueError("hysteresis hides in the linear nominal only")
        xy = rng.uniform(0.7, 1.5) * X
        share = rng.uniform(0.5, 1.0)
        return "bw_n1", {"kh": severity * k, "gamma": share / xy, "beta_h": (1 - share) / xy}
    if label == "contact":
        return "hertz", {
            "Kc": severity * k / np.sqrt(X),
            "gap": sign * rng.uniform(0.5, 1.5) * X,
            "lam": rng.uniform(0.0, 0.5) / V,
        }
    if label == "input_deadzone":
        d = severity * F
        return "smooth_deadzone", {"d_pos": d, "d_neg": d * rng.uniform(0.6, 1.4)}
    raise KeyError(f"unknown mechanism {label!r}")


def motion_of(nominal: str, theta: np.ndarray, x: np.ndarray, u: np.ndarray, dt: float) -> dict:
    """The scales of :func:`draw_mechanism` from the nominal truth's sampled output ``x`` on the
    held-out input (sampled: ``u``): RMS displacement and velocity (velocity by central differences
    of the samples: a scale, not a measurement), stiffness, mass, damping, input RMS and the energy
    the damper dissipates, ``E = int c v^2 dt``."""
    v = np.gradient(x, dt)
    m, c = float(theta[0]), float(theta[1])
    return {
        "X": float(np.sqrt(np.mean(x**2))),
        "V": float(np.sqrt(np.mean(v**2))),
        "k": nominal_stiffness(nominal, theta),
        "m": m,
        "c": c,
        "F": float(np.sqrt(np.mean(u**2))),
        "E": float(np.sum(c * v**2) * dt),
        "dt": dt,
    }
