"""Unmodelled effects as augmentations of a nominal model, for the sim-to-real gap diagnosis.

A model named ``"NOMINAL+EFFECT[+EFFECT...]"`` (for instance ``"linear+cubic_stiffness"``) is the
nominal model with the effects' terms added. Every effect has one *switch* parameter whose zero
turns it off exactly, so the nominal model is the augmented one with the effect parameters at zero
(tested), and the score test of :mod:`pipeline.diagnose.which` is a derivative at zero.

Nominal families (:data:`FAMILIES`)
-----------------------------------
``linear``        ``m x'' + c x' + k x = f``, params ``[m, c, k]``, output ``x``.
``boucwen``       paper eq. 11, params ``[m, c, alpha, beta, A]``, output ``x``.
``valve_linear``  eq. 18, ``u'' + P1 u' + P2 u = -P3 y''``, params ``[P1, P2, P3]``, base
                  acceleration in, relative acceleration ``u''`` out; every effect acts on the
                  relative motion ``u`` and is written per unit mass.
``viscous_damper``, ``boucwen_damper``  motion in, force out (``F = c0 v + k0 x + f0``; the
                  registered Bouc-Wen damper): the motion is given and only the hysteretic and
                  travel states are integrated, by :mod:`pipeline.models.effects_motion` (its own
                  superset force and kernel; ``motion=True`` in :data:`FAMILIES`). What follows
                  is the force-driven kernel of the other three.

One superset equation serves all three force-driven families and every combination of effects: with ``x`` the
(relative) displacement, ``v = x'``, ``z`` a hysteretic variable, ``s`` the travelled distance and
``w`` the relative displacement of a second mass,

.. math::

    \\ddot x = g \\tilde f - c' v - k'(1 - k_d s) x - k_3' x^3 - k_2' x^2 - c_2' v|v|
               - F_c' \\frac{v}{\\sqrt{v^2 + v_\\epsilon^2}} - b_z z
               + \\mu (2 \\zeta_2 \\omega_2 \\dot w + \\omega_2^2 w)
               - k_c' \\sigma \\max(\\sigma (x - g_c), 0),

    \\dot z = a_z (1 - k_d s) v - \\alpha |v| z |z|^{n-1} - \\beta v |z|^n, \\qquad
    \\dot s = |v|, \\qquad
    \\ddot w = -(\\ddot x - h \\tilde f) - 2 \\zeta_2 \\omega_2 \\dot w - \\omega_2^2 w , \\qquad
    \\tilde f = \\mathrm{sign}(f) \\max(|f| - f_d, 0), \\qquad
    \\sigma = \\mathrm{sign}(g_c) \\ (+1 \\text{ at } g_c = 0),

primes meaning "per unit mass" (divided by ``m``; the valve model is per unit mass already). The
force-driven families have ``g = 1/m``, ``h = 0``; the valve ``g = h = -P3`` (so ``x'' - h f`` is
the absolute acceleration of the mass). Integration is classical RK4 from a zero state, the input
at every RK4 stage time given by any input hold of the package (zero-order, the default; linear;
band-limited), prepared once by :func:`pipeline.models.inputs.channel_inputs` as for every family.

Effects (:data:`EFFECTS`; the switch parameter first)
-----------------------------------------------------
``coulomb_friction``       ``Fc v / sqrt(v^2 + v_eps^2)``, params ``Fc, v_eps``. A smoothed sign:
    the algebraic sigmoid rather than ``tanh(v / v_eps)`` because it has the same limits and
    slope ``1/v_eps`` at zero but compiles to vector instructions (a ``tanh`` call does not, here,
    without SVML), which keeps the kernel SIMD. ``v_eps`` is a fixed smoothing constant, not a
    fitted parameter: the diagnosis sets it to 10 % of the smallest experiment's RMS velocity of
    the baseline fit (:func:`pipeline.diagnose.priors.effect_bounds`); smaller values make RK4 at
    one substep unstable near ``v = 0`` (the smoothed friction acts as a damper ``Fc / v_eps`` there).
``cubic_stiffness``        ``k3 x^3``.
``quadratic_stiffness``    ``k2 x^2`` (not ``k2 x |x|``): an asymmetric spring, stiffer on one
    side (a contact, a preload, a bent guide). Chosen because ``x |x|`` is odd like ``x^3`` and
    nearly collinear with it under Gaussian motion, so the two could hardly be told apart, while
    the even ``x^2`` is orthogonal to every odd term and leaves its own fingerprint (even
    harmonics, a mean offset).
``quadratic_damping``      ``c2 v |v|``.
``bw_exponent``            ``n = 2 + dn`` in the Bouc-Wen element (``boucwen`` only).
``linear_stiffness``       ``k x`` (``boucwen`` only: eq. 11 has no linear spring).
``stiffness_degradation``  ``k(1 - kd s)`` and ``A(1 - kd s)``, with ``s(t) = int_0^t |v| dt``
    the travelled distance: stiffness lost in proportion to accumulated travel, a first-order wear
    or fatigue law (Miner-like, linear in cumulative motion). Travel rather than dissipated
    energy because it needs no extra parameter (energy needs a damping law to define it) and
    ``kd`` is then the only one; ``kd`` is the fraction lost per metre (per unit of ``x``).
    The elastic terms ``k x`` and the hysteretic stiffness ``A`` (``a_z``) degrade, ``k3`` and
    ``k2`` do not.
``sensor_delay``           the output read ``tau`` seconds late, ``y_d(t_i) = y(t_i - tau)``
    by linear interpolation between samples (``y = 0`` for ``t < 0``, the rest state before the
    input starts, and held at the last sample past the end, for a negative ``tau``); a readout
    effect.
``second_mode``            a second mass ``mu m`` on a spring and damper attached to the main
    mass (a tuned-mass-like appendage), params ``mu2, w2, zeta2``: its relative displacement
    ``w`` obeys the last equation above and pushes back with ``mu m (2 zeta2 w2 w' + w2^2 w)``.
    ``mu2 = 0`` decouples it (``w`` is still integrated but feeds nothing back).
``hysteresis``             a Bouc-Wen element added to a linear nominal (``linear`` and
    ``valve_linear``), params ``A_h, gamma_h, delta_h``: force ``A_h w_h`` with
    ``w_h' = v - gamma_h |v| w_h |w_h| - delta_h v w_h^2`` (paper eq. 11 with ``z = A_h w_h``,
    ``alpha = gamma_h / A_h``, ``beta = delta_h / A_h``, n = 2). Written with ``w_h`` in
    displacement units so that ``A_h = 0`` turns it off while ``w_h`` stays informative: the
    derivative at ``A_h = 0`` is the hysteretic loop ``w_h`` itself, not ``x`` (which the
    paper's form gives, indistinguishable from a change of ``k``). ``1 / sqrt(gamma_h + delta_h)``
    is the yield displacement.
``contact``                a one-sided contact (an end stop, a snubber, a bumper meeting the mass
    after a clearance), params ``kc, gap``: a spring ``kc`` that engages once the displacement
    passes the signed gap ``gap`` on the gap's side, force ``kc (x - gap)_+`` for ``gap >= 0`` and
    ``kc min(x - gap, 0)`` for ``gap < 0``, i.e. ``kc sigma max(sigma (x - gap), 0)``: a
    piecewise-linear stiffness, ``k`` until the contact, ``k + kc`` past it. ``kc = 0`` is the
    nominal (whatever ``gap``; to rounding, as the variant of the kernel differs, Speed);
    ``gap`` is a shape parameter (gridded in the score test, free in a refit), and one signed
    parameter rather than a side flag keeps it continuous for the DE. A negative
    ``kc`` is a spring that goes slack past the gap. One side rather than a symmetric clearance
    ``kc [(x - g)_+ + (x + g)_-]``: that odd form is a hardening of both sides like the cubic
    spring already in the library, while a one-sided stop is what neither the odd terms nor the
    even ``k2 x^2`` reproduce (a kink at one point, a mean offset growing with level). A
    symmetric clearance is therefore named ``cubic_stiffness`` (seen once: ``kc = k``,
    ``g = 0.7 X``, shrink 0.81). A one-sided stop and ``quadratic_stiffness`` are both
    asymmetric stiffenings: the score test can rank either first when the effect is strong (a
    ``k2`` of 0.15 ``k / X`` ranks ``contact`` first, 0.82 against 0.77, at its best of ten
    gaps), and the refits tell them apart. Not smoothed: the force is continuous with a jump of slope at
    the gap, which RK4 passes with a local first-order error in the step that crosses it (at
    four substeps the kernel matches a DOP853 reference to 1e-4 % of the output's variance,
    ``tests/test_effects_contact.py``), and the score test differentiates only with respect to
    ``kc``, in which the model is smooth. Acts on the relative displacement in the valve model
    (a stop between the mass and the base).
``input_deadzone``         a dead-zone on the input path (a backlash in a drive, a threshold of an
    amplifier or a servo valve's overlap), param ``fd``: the structure receives
    ``f_eff = sign(f) max(|f| - fd, 0)``, nothing of an input below ``fd``, the rest less ``fd``.
    ``fd = 0`` is the nominal (to rounding, as for ``contact``). ``fd < 0`` continues the same formula to
    ``f + |fd| sign(f)``, an over-compensated dead-zone (the inverse dead-zone a controller adds
    to cancel a drive's), so the switch has both signs about zero like every other switch. The
    score test's direction at ``fd = 0`` is the response to ``-sign(f)``, which is not the
    response to a Coulomb term ``-sign(v)``. The kink is in the input, not in a state: under the
    zero-order hold the input is constant over each sample and the dead-zone applies to the
    held value, so RK4 sees a smooth right-hand side (one substep matches a DOP853 reference to
    4e-5 % of the output's variance). Under the linear and band-limited holds it is applied at each
    RK4 stage, and the ramp crosses ``+-fd`` inside a step, a kink in time the stages do not
    resolve: with ``fd`` at 0.4 input RMS, 0.25 % at one substep, 2e-4 % at four, 4e-5 % at eight
    (``tests/test_effects_contact.py``). Not smoothed: a smoothing narrow enough to keep the
    dead-zone's shape would not be resolved by the stages either; the diagnosis's step check
    (each fit against twice its substeps) raises the substeps where the difference matters.
    Not in ``valve_linear``: its input is the measured base acceleration, a
    kinematic input the rig imposes through a stiff mount, not a force through a drive with a
    threshold; a lost motion between base and mass is a clearance of displacement
    (``contact``), not a threshold on acceleration.

Speed: the kernel loops over members innermost and vectorises. Measured on the project's 2-core
machine with 32 members: 6 to 16 ns per member-step, depending on the load of the shared
machine, for all six states and every effect term, against 40 ns (90 ns loaded) for the two-state
``linear`` nominal through :func:`pipeline.models._kernels.generic_simulate` and about 250 ns for
this six-state right-hand side through it. It is compiled with numba's ``error_model="numpy"``:
with the default Python error model every division carries a zero check that stops LLVM from
vectorising the loop. Divergence is guarded like the other kernels (a state beyond
:data:`~pipeline.models._kernels.DIVERGED` or NaN makes the rest of that member's output
``+inf``). ``bw_exponent`` needs ``|z|^(n-1)``, a ``pow`` call that does not
vectorise, so models with it use a second, scalar variant of the kernel (about 180 ns per
member-step loaded). The terms of ``contact`` and ``input_deadzone`` (four more table rows in
the member loop) stop LLVM from vectorising the n = 2 kernel, read from its assembly (386 packed
double instructions without them, 67 with; the cause is not established: reading the four
values from one member-major block instead of four rows did not restore it), so they live in separate compiled
variants used only by models with one of these effects (:class:`_Augmented`); every other model
runs the same vectorised code as before they were added. The speed of those variants was not
measured.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from pipeline.models import _kernels
from pipeline.models._kernels import DIVERGED, FASTMATH, delay_columns
from pipeline.models.base import Model, check_params, check_signal, check_step, mse_from_sse
from pipeline.models.boucwen_damper import PARAM_NAMES as _BOUCWEN_DAMPER_PARAMS
from pipeline.models.inputs import channel_inputs, check_hold

#: the effect vocabulary (DESIGN.md section 2), in the canonical order of augmented model names
EFFECTS = (
    "coulomb_friction",
    "cubic_stiffness",
    "quadratic_stiffness",
    "quadratic_damping",
    "bw_exponent",
    "linear_stiffness",
    "stiffness_degradation",
    "sensor_delay",
    "second_mode",
    "hysteresis",
    "contact",
    "input_deadzone",
)
#: the diagnosis verdicts that are not effects
VERDICTS = ("none", "unknown")


@dataclass(frozen=True)
class Effect:
    """One unmodelled effect.

    Attributes
    ----------
    name : a name of :data:`EFFECTS`.
    params : its parameter names, switch first.
    off : the superset value of each parameter when the effect is absent (switch 0; the others
        any harmless value: with the switch at zero they change nothing).
    shape : parameters that set the effect's shape (nuisance parameters: free in a refit,
        gridded in the score test, see :func:`pipeline.diagnose.priors.score_grid`).
    fixed : constants set from the data and never fitted (``v_eps``).
    """

    name: str
    params: tuple[str, ...]
    off: tuple[float, ...]
    shape: tuple[str, ...] = ()
    fixed: tuple[str, ...] = ()

    @property
    def switch(self) -> str:
        """The parameter whose zero turns the effect off."""
        return self.params[0]


EFFECT_SPECS: dict[str, Effect] = {
    e.name: e
    for e in (
        Effect("coulomb_friction", ("Fc", "v_eps"), (0.0, 1.0), fixed=("v_eps",)),
        Effect("cubic_stiffness", ("k3",), (0.0,)),
        Effect("quadratic_stiffness", ("k2",), (0.0,)),
        Effect("quadratic_damping", ("c2",), (0.0,)),
        Effect("bw_exponent", ("dn",), (0.0,)),
        Effect("linear_stiffness", ("k",), (0.0,)),
        Effect("stiffness_degradation", ("kd",), (0.0,)),
        Effect("sensor_delay", ("tau",), (0.0,)),
        # off: a critically damped 1 rad/s appendage, which stays bounded and feeds nothing back
        Effect("second_mode", ("mu2", "w2", "zeta2"), (0.0, 1.0, 1.0), shape=("w2", "zeta2")),
        Effect("hysteresis", ("A_h", "gamma_h", "delta_h"), (0.0, 0.0, 0.0), shape=("gamma_h", "delta_h")),
        Effect("contact", ("kc", "gap"), (0.0, 0.0), shape=("gap",)),
        Effect("input_deadzone", ("fd",), (0.0,)),
    )
}


@dataclass(frozen=True)
class Family:
    """A nominal model and the effects it can be augmented with.

    Attributes
    ----------
    nominal : registry name of the nominal model.
    nominal_params : its parameter names (same order as the registered model).
    effects : the applicable effects, canonical order.
    input_kind, output_kind : as the nominal model.
    readout : the kernel's output selector (0 displacement, 6 relative acceleration).
    input_kinds : every input kind it takes (default: ``input_kind`` alone).
    motion : motion in, force out: simulated by :mod:`pipeline.models.effects_motion`, not by
        this module's force-driven kernel.
    """

    nominal: str
    nominal_params: tuple[str, ...]
    effects: tuple[str, ...]
    input_kind: str
    output_kind: str
    readout: int
    input_kinds: tuple[str, ...] = ()
    motion: bool = False
    superset: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        if not self.input_kinds:
            object.__setattr__(self, "input_kinds", (self.input_kind,))
        names = list(self.nominal_params)
        for e in self.effects:
            names.extend(EFFECT_SPECS[e].params)
        object.__setattr__(self, "superset", tuple(names))

    def off_vector(self) -> np.ndarray:
        """The superset vector with every effect off (nominal entries NaN: they must be given)."""
        vals = [np.nan] * len(self.nominal_params)
        for e in self.effects:
            vals.extend(EFFECT_SPECS[e].off)
        return np.array(vals)


_COMMON = (
    "coulomb_friction",
    "cubic_stiffness",
    "quadratic_stiffness",
    "quadratic_damping",
    "stiffness_degradation",
    "sensor_delay",
    "second_mode",
    "contact",
)
#: effects of the force-driven families only (the valve's input is a base acceleration)
_FORCE = ("input_deadzone",)
#: effects of the motion-driven families (pipeline.models.effects_motion's force law)
_MOTION_COMMON = (
    "coulomb_friction",
    "cubic_stiffness",
    "quadratic_stiffness",
    "quadratic_damping",
    "stiffness_degradation",
    "sensor_delay",
)
FAMILIES: dict[str, Family] = {
    f.nominal: f
    for f in (
        Family(
            "linear",
            ("m", "c", "k"),
            tuple(sorted((*_COMMON, *_FORCE, "hysteresis"), key=EFFECTS.index)),
            "force",
            "displacement",
            0,
        ),
        Family(
            "boucwen",
            ("m", "c", "alpha", "beta", "A"),
            tuple(sorted((*_COMMON, *_FORCE, "bw_exponent", "linear_stiffness"), key=EFFECTS.index)),
            "force",
            "displacement",
            0,
        ),
        Family(
            "valve_linear",
            ("P1", "P2", "P3"),
            tuple(sorted((*_COMMON, "hysteresis"), key=EFFECTS.index)),
            "base_acceleration",
            "acceleration",
            6,
        ),
        # motion in, force out (pipeline.models.effects_motion): the motion is given, so only the
        # hysteretic and travel states are integrated; no mass, hence no second_mode
        Family(
            "viscous_damper",
            ("c0", "k0", "f0"),
            (*_MOTION_COMMON, "hysteresis"),
            "velocity",
            "force",
            0,
            ("velocity", "displacement"),
            True,
        ),
        Family(
            "boucwen_damper",
            _BOUCWEN_DAMPER_PARAMS,
            tuple(sorted((*_MOTION_COMMON, "bw_exponent"), key=EFFECTS.index)),
            "displacement",
            "force",
            0,
            ("displacement", "velocity"),
            True,
        ),
    )
}
#: names of the kernel's states, for :func:`states`
STATE_NAMES = ("x", "v", "z", "s", "w", "w_dot")
#: kernel table rows (see :func:`_table`)
_ROWS = (
    "g",
    "h",
    "c",
    "k",
    "k3",
    "k2",
    "c2",
    "fc",
    "ve2",
    "kd",
    "bz",
    "az",
    "alpha",
    "beta",
    "n",
    "mu",
    "cw",
    "kw",
    "tau",
    "kc",
    "gap",
    "gsign",
    "fd",
)
_R = {name: i for i, name in enumerate(_ROWS)}


# --------------------------------------------------------------------------------------------------
# kernel


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _input(f, q, m):
    # the input past the dead-zone, sign(f) max(|f| - fd, 0); exactly f at fd = 0 (copysign and
    # max compile to vector instructions, a branch on |f| < fd would not)
    return math.copysign(max(abs(f) - q[22, m], 0.0), f)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _acc(x, v, z, s, w, wd, f, q, m, extra):
    # the (relative) acceleration of the main mass: the first superset equation, ``f`` the input
    # past the dead-zone (:func:`_input`); ``extra`` (a constant of each compiled kernel) adds the
    # contact term
    xx = x * x
    friction = q[7, m] * v / np.sqrt(v * v + q[8, m])
    # one-sided contact: sigma (sigma (x - gap))_+ with sigma the side of the gap (+-1)
    contact = q[19, m] * q[21, m] * max(q[21, m] * (x - q[20, m]), 0.0) if extra else 0.0
    return (
        q[0, m] * f
        - q[2, m] * v
        - q[3, m] * (1.0 - q[9, m] * s) * x
        - (q[4, m] * x + q[5, m]) * xx
        - q[6, m] * v * abs(v)
        - friction
        - q[10, m] * z
        + q[15, m] * (q[16, m] * wd + q[17, m] * w)
        - contact
    )


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _state(x, v, z, s, w, wd, which):
    if which == 1:
        return v
    if which == 2:
        return z
    if which == 3:
        return s
    if which == 4:
        return w
    if which == 5:
        return wd
    return x


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _rhs(x, v, z, s, w, wd, f, q, m, general_n, extra):
    if extra:
        f = _input(f, q, m)
    a = _acc(x, v, z, s, w, wd, f, q, m, extra)
    if general_n:
        az = abs(z)
        if az > 0.0:
            # |z|^(n-1) once; z |z|^(n-1) and |z|^n follow by products (guarded at z = 0 where
            # 0^(n-1) is inf for n < 1)
            pw = az ** (q[14, m] - 1.0)
            dz = q[11, m] * (1.0 - q[9, m] * s) * v - q[12, m] * abs(v) * z * pw - q[13, m] * v * az * pw
        else:
            dz = q[11, m] * (1.0 - q[9, m] * s) * v
    else:
        # n = 2, written as the paper kernel does: v (A - beta z^2) - alpha z |v z|
        dz = v * (q[11, m] * (1.0 - q[9, m] * s) - q[13, m] * (z * z)) - q[12, m] * (z * abs(v * z))
    dwd = -(a - q[1, m] * f) - q[16, m] * wd - q[17, m] * w
    return v, a, dz, abs(v), wd, dwd


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _simulate(q, u, st, dt, substeps, which, out, dead_at, general_n, extra):
    n_members = q.shape[1]
    n_samples = u.shape[0]
    h = dt / substeps
    hh = 0.5 * h
    h6 = h / 6.0
    x = np.zeros(n_members)
    v = np.zeros(n_members)
    z = np.zeros(n_members)
    s = np.zeros(n_members)
    w = np.zeros(n_members)
    wd = np.zeros(n_members)
    for m in range(n_members):
        dead_at[m] = n_samples
    for i in range(n_samples):
        f = u[i]
        if which == 6:
            for m in range(n_members):
                fe = _input(f, q, m) if extra else f
                out[i, m] = _acc(x[m], v[m], z[m], s[m], w[m], wd[m], fe, q, m, extra)
        elif which == 0:
            for m in range(n_members):
                out[i, m] = x[m]
        else:
            for m in range(n_members):
                out[i, m] = _state(x[m], v[m], z[m], s[m], w[m], wd[m], which)
        if i == n_samples - 1:
            break
        for sub in range(substeps):
            # the input at the step's start, midpoint and end (st: the hold's stage values)
            k = i * substeps + sub
            f0 = st[k, 0]
            fm = st[k, 1]
            f1 = st[k, 2]
            for m in range(n_members):
                x0, v0, z0, s0, w0, d0 = x[m], v[m], z[m], s[m], w[m], wd[m]
                k1 = _rhs(x0, v0, z0, s0, w0, d0, f0, q, m, general_n, extra)
                k2 = _rhs(
                    x0 + hh * k1[0],
                    v0 + hh * k1[1],
                    z0 + hh * k1[2],
                    s0 + hh * k1[3],
                    w0 + hh * k1[4],
                    d0 + hh * k1[5],
                    fm,
                    q,
                    m,
                    general_n,
                    extra,
                )
                k3 = _rhs(
                    x0 + hh * k2[0],
                    v0 + hh * k2[1],
                    z0 + hh * k2[2],
                    s0 + hh * k2[3],
                    w0 + hh * k2[4],
                    d0 + hh * k2[5],
                    fm,
                    q,
                    m,
                    general_n,
                    extra,
                )
                k4 = _rhs(
                    x0 + h * k3[0],
                    v0 + h * k3[1],
                    z0 + h * k3[2],
                    s0 + h * k3[3],
                    w0 + h * k3[4],
                    d0 + h * k3[5],
                    f1,
                    q,
                    m,
                    general_n,
                    extra,
                )
                x[m] = x0 + h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
                v[m] = v0 + h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
                z[m] = z0 + h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
                s[m] = s0 + h6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
                w[m] = w0 + h6 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
                wd[m] = d0 + h6 * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
        if i % _kernels.CHECK_EVERY == 0 or i == n_samples - 2:
            for m in range(n_members):
                # written so that NaN fails the test (NaN compares false)
                ok = (
                    abs(x[m]) < DIVERGED
                    and abs(v[m]) < DIVERGED
                    and abs(z[m]) < DIVERGED
                    and abs(s[m]) < DIVERGED
                    and abs(w[m]) < DIVERGED
                    and abs(wd[m]) < DIVERGED
                )
                if not ok:
                    if dead_at[m] == n_samples:
                        # the samples since the previous check may already be garbage
                        dead_at[m] = max(0, i + 1 - _kernels.CHECK_EVERY)
                    x[m] = 0.0
                    v[m] = 0.0
                    z[m] = 0.0
                    s[m] = 0.0
                    w[m] = 0.0
                    wd[m] = 0.0
    # the readout effect: y(t_i - tau), 0 before the start (at rest until the input starts)
    delay_columns(out, q[18], False)
    for m in range(n_members):
        for i in range(dead_at[m], n_samples):
            out[i, m] = np.inf


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def effects_simulate(q, u, st, dt, substeps, which, out, dead_at):
    """Superset kernel with n = 2 (vectorised). ``q`` is the (23, S) table, ``out`` (N, S).

    ``u (N,)`` is the input at the samples, ``st (K, 3)`` at each RK4 step's start, midpoint and end
    (``K = (N - 1) substeps``, :func:`pipeline.models.inputs.channel_inputs`); ``which`` selects the
    output: state 0-5 (:data:`STATE_NAMES`) or 6, the (relative) acceleration.
    """
    _simulate(q, u, st, dt, substeps, which, out, dead_at, False, False)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def effects_simulate_extra(q, u, st, dt, substeps, which, out, dead_at):
    """Superset kernel with n = 2 and the contact and input dead-zone terms (rows 19-22)."""
    _simulate(q, u, st, dt, substeps, which, out, dead_at, False, True)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def effects_simulate_general_n(q, u, st, dt, substeps, which, out, dead_at):
    """Superset kernel with a free Bouc-Wen exponent (scalar: ``pow`` does not vectorise)."""
    _simulate(q, u, st, dt, substeps, which, out, dead_at, True, False)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def effects_simulate_general_n_extra(q, u, st, dt, substeps, which, out, dead_at):
    """Superset kernel with a free Bouc-Wen exponent, the contact and the input dead-zone."""
    _simulate(q, u, st, dt, substeps, which, out, dead_at, True, True)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _sse_columns(out, ref, sse):
    n_samples, n_members = out.shape
    for m in range(n_members):
        sse[m] = 0.0
    for i in range(n_samples):
        r = ref[i]
        for m in range(n_members):
            e = r - out[i, m]
            sse[m] += e * e
    for m in range(n_members):
        if not sse[m] < np.inf:
            sse[m] = np.inf


# --------------------------------------------------------------------------------------------------
# parameter tables


def _table(family: Family, sup: np.ndarray, dt: float) -> np.ndarray:
    """The kernel table (23, S) from superset parameters ``sup (S, P_sup)``."""
    col = {name: sup[:, i] for i, name in enumerate(family.superset)}
    n = sup.shape[0]
    q = np.zeros((len(_ROWS), n))
    zero = np.zeros(n)
    one = np.ones(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        if family.nominal == "valve_linear":
            minv = one
            q[_R["g"]] = -col["P3"]
            q[_R["h"]] = -col["P3"]
            q[_R["c"]] = col["P1"]
            q[_R["k"]] = col["P2"]
        else:
            minv = 1.0 / col["m"]
            q[_R["g"]] = minv
            q[_R["c"]] = col["c"] * minv
            q[_R["k"]] = (col["k"] if "k" in col else zero) * minv
        if family.nominal == "boucwen":
            q[_R["bz"]] = minv
            q[_R["az"]] = col["A"]
            q[_R["alpha"]] = col["alpha"]
            q[_R["beta"]] = col["beta"]
            q[_R["n"]] = 2.0 + col["dn"]
        else:
            q[_R["bz"]] = col["A_h"] * minv
            q[_R["az"]] = one
            q[_R["alpha"]] = col["gamma_h"]
            q[_R["beta"]] = col["delta_h"]
            q[_R["n"]] = 2.0
        q[_R["k3"]] = col["k3"] * minv
        q[_R["k2"]] = col["k2"] * minv
        q[_R["c2"]] = col["c2"] * minv
        q[_R["fc"]] = col["Fc"] * minv
        q[_R["ve2"]] = col["v_eps"] ** 2
        q[_R["kd"]] = col["kd"]
        q[_R["mu"]] = col["mu2"]
        q[_R["cw"]] = 2.0 * col["zeta2"] * col["w2"]
        q[_R["kw"]] = col["w2"] ** 2
        q[_R["tau"]] = col["tau"] / dt
        q[_R["kc"]] = col["kc"] * minv
        q[_R["gap"]] = col["gap"]
        # the side the contact engages on; a zero gap counts as the positive side
        q[_R["gsign"]] = np.where(col["gap"] < 0.0, -1.0, 1.0)
        q[_R["fd"]] = col["fd"] if "fd" in col else zero
    return q


# --------------------------------------------------------------------------------------------------
# names and models


def parse_name(name: str) -> tuple[str, tuple[str, ...]]:
    """Split ``"nominal+effect+..."`` into the nominal name and the effects in canonical order.

    Raises
    ------
    KeyError
        an unknown nominal family or effect, an effect the family does not take, or a repeat.
    """
    parts = [p.strip() for p in str(name).split("+")]
    nominal, effects = parts[0], parts[1:]
    if nominal not in FAMILIES:
        raise KeyError(
            f"unknown nominal model {nominal!r} in {name!r}; effects augment: {', '.join(FAMILIES)}"
        )
    fam = FAMILIES[nominal]
    for e in effects:
        if e not in EFFECT_SPECS:
            raise KeyError(f"unknown effect {e!r} in {name!r}; known effects: {', '.join(EFFECTS)}")
        if e not in fam.effects:
            raise KeyError(f"effect {e!r} does not apply to {nominal!r}; it takes: {', '.join(fam.effects)}")
    if len(set(effects)) != len(effects):
        raise KeyError(f"an effect is repeated in {name!r}")
    return nominal, tuple(sorted(effects, key=EFFECTS.index))


def canonical_name(nominal: str, effects: tuple[str, ...] | list[str] = ()) -> str:
    """``"nominal+e1+e2"`` with the effects in the canonical order of :data:`EFFECTS`."""
    nominal, effects = parse_name("+".join([nominal, *effects]))
    return "+".join([nominal, *effects])


def param_names(nominal: str, effects: tuple[str, ...] | list[str] = ()) -> tuple[str, ...]:
    """Parameter names of an augmented model: the nominal's, then each effect's."""
    nominal, effects = parse_name("+".join([nominal, *effects]))
    names = list(FAMILIES[nominal].nominal_params)
    for e in effects:
        names.extend(EFFECT_SPECS[e].params)
    return tuple(names)


@functools.lru_cache(maxsize=8)
def _stage_inputs(u_bytes: bytes, dt: float, substeps: int, hold: str) -> np.ndarray:
    """The input at the RK4 stage times, once per record: a fit evaluates the same input every
    generation, and the band-limited reconstruction costs about 40 % of one population's simulation."""
    st = channel_inputs(np.frombuffer(u_bytes, dtype=float), dt, substeps, hold)[1]
    st.setflags(write=False)
    return st


class _Augmented:
    """Callable pieces of one augmented model (kept as a plain class so models pickle by name)."""

    def __init__(self, name: str) -> None:
        self.nominal, self.effects = parse_name(name)
        self.family = FAMILIES[self.nominal]
        self.names = param_names(self.nominal, self.effects)
        self.index = np.array([self.family.superset.index(p) for p in self.names])
        self.off = self.family.off_vector()
        # four compiled variants: the terms of contact and input_deadzone only where used, since
        # they stop the n = 2 kernel from vectorising (module docstring, Speed)
        extra = bool({"contact", "input_deadzone"} & set(self.effects))
        if "bw_exponent" in self.effects:
            self.kernel = effects_simulate_general_n_extra if extra else effects_simulate_general_n
        else:
            self.kernel = effects_simulate_extra if extra else effects_simulate

    def raw(
        self, params: np.ndarray, u: np.ndarray, dt: float, substeps: int, hold: str, which: int
    ) -> tuple[np.ndarray, int, tuple[int, ...]]:
        """Kernel output (N, S padded), the member count S and the leading shape of ``params``."""
        flat, lead = check_params(params, len(self.names))
        u = check_signal("u", u)
        dt, substeps = check_step(dt, substeps)
        st = _stage_inputs(np.ascontiguousarray(u, dtype=float).tobytes(), dt, substeps, check_hold(hold))
        n = flat.shape[0]
        # pad to whole vectors with copies of the last member, sliced away by the callers
        n_pad = n + (-n % _kernels.LANES)
        sup = np.broadcast_to(self.off, (n_pad, self.off.size)).copy()
        sup[:n, self.index] = flat
        sup[n:, self.index] = flat[-1]
        q = np.ascontiguousarray(_table(self.family, sup, dt))
        out = np.empty((u.shape[0], n_pad))
        dead_at = np.empty(n_pad, dtype=np.int64)
        self.kernel(q, u, st, dt, substeps, which, out, dead_at)
        return out, n, lead

    def run(
        self, params: np.ndarray, u: np.ndarray, dt: float, substeps: int, hold: str, which: int
    ) -> np.ndarray:
        out, n, lead = self.raw(params, u, dt, substeps, hold, which)
        return np.ascontiguousarray(out[:, :n].T).reshape(*lead, out.shape[0])

    def cost(
        self, params: np.ndarray, u: np.ndarray, ref: np.ndarray, dt: float, substeps: int, hold: str
    ) -> np.ndarray:
        ref = check_signal("ref", ref, np.shape(u)[0] if np.ndim(u) == 1 else None)
        out, n, lead = self.raw(params, u, dt, substeps, hold, self.family.readout)
        sse = np.empty(out.shape[1])
        _sse_columns(out, ref, sse)
        return mse_from_sse(sse[:n], ref).reshape(lead)


_CACHE: dict[str, Model] = {}


def get_augmented(name: str) -> Model:
    """The augmented model ``"nominal+effect[+...]"`` (built once per process and cached).

    Parameters
    ----------
    name : nominal family name, then one or more effects joined with ``+``, in any order; the
        returned model carries the canonical name (effects in the order of :data:`EFFECTS`).

    Returns
    -------
    Model
        ``simulate(params, u, dt, *, substeps=1, hold="zoh")`` and
        ``cost(params, u, ref, dt, *, substeps=1, hold="zoh")`` like every registered model;
        ``params (..., P)`` in the order of :func:`param_names`.
    """
    nominal, effects = parse_name(name)
    key = "+".join([nominal, *effects])
    if key in _CACHE:
        return _CACHE[key]
    if FAMILIES[nominal].motion:
        from pipeline.models import effects_motion

        return _CACHE.setdefault(key, effects_motion.get_motion(key))
    aug = _Augmented(key)
    readout = aug.family.readout

    def simulate(
        params: np.ndarray, u: np.ndarray, dt: float, *, substeps: int = 1, hold: str = "zoh"
    ) -> np.ndarray:
        return aug.run(params, u, dt, substeps, hold, readout)

    def cost(
        params: np.ndarray, u: np.ndarray, ref: np.ndarray, dt: float, *, substeps: int = 1, hold: str = "zoh"
    ) -> np.ndarray:
        return aug.cost(params, u, ref, dt, substeps, hold)

    simulate.__doc__ = f"Simulate {key}: params (..., {len(aug.names)}) in order {aug.names}."
    cost.__doc__ = f"Eq. 8 MSE (percent) of {key} against ``ref``; +inf where it diverges."
    model = Model(key, aug.names, aug.family.input_kind, aug.family.output_kind, simulate, cost)
    _CACHE[key] = model
    return model


def states(
    name: str,
    params: np.ndarray,
    u: np.ndarray,
    dt: float,
    *,
    substeps: int = 1,
    hold: str = "zoh",
    **record,
) -> dict[str, np.ndarray]:
    """Every state trajectory of an augmented model (or of a bare family name: no effects).

    Parameters
    ----------
    name : ``"nominal"`` or ``"nominal+effect..."``; a bare nominal name gives the nominal model
        through the superset kernel (equal to the registered nominal up to rounding).
    params : (..., P) in the order of :func:`param_names`.
    u, dt, substeps, hold : as ``simulate``.

    Returns
    -------
    ``{state: (..., N)}`` for the states of :data:`STATE_NAMES` and ``"acc"``, the (relative)
    acceleration of the main mass; the output delay of ``sensor_delay`` applies to each. A
    motion-driven family gives its own states (:func:`pipeline.models.effects_motion.states`) and
    takes the record's keywords (``input_kind``, ...).
    """
    if FAMILIES[parse_name(name)[0]].motion:
        from pipeline.models import effects_motion

        return effects_motion.states(name, params, u, dt, substeps=substeps, hold=hold, **record)
    if record:
        raise TypeError(f"{name!r} is force-driven: it takes no record keywords ({', '.join(record)})")
    aug = _Augmented(name)
    return {
        st: aug.run(params, u, dt, substeps, hold, which) for which, st in enumerate((*STATE_NAMES, "acc"))
    }


def superset_simulate(
    nominal: str,
    params: np.ndarray,
    u: np.ndarray,
    dt: float,
    *,
    substeps: int = 1,
    hold: str = "zoh",
    **record,
) -> np.ndarray:
    """The bare nominal model through the superset kernel: ``params (..., P_nominal)``.

    Used where the diagnosis needs the nominal and its states on one kernel (equal to the
    registered nominal up to rounding, which :mod:`tests.test_effects` checks). A motion-driven
    family takes the record's keywords (``input_kind``, ...).
    """
    if FAMILIES[nominal].motion:
        return get_augmented(nominal).simulate(params, u, dt, substeps=substeps, hold=hold, **record)
    aug = _Augmented(nominal)
    return aug.run(params, u, dt, substeps, hold, aug.family.readout)


# --------------------------------------------------------------------------------------------------
# the nominal's elastic scale (the priors of pipeline/diagnose/priors.py are built on it)


def nominal_stiffness(
    nominal: str, params: np.ndarray, *, x_rms: float | None = None, v_rms: float | None = None
) -> tuple[float, float]:
    """``(k_ref, m_ref)`` of a nominal parameter vector: ``(k, m)``, ``(A, m)`` or ``(P2, 1)``; for
    a motion-driven family the secant stiffness of its force at the RMS motion ``x_rms``,
    ``v_rms`` (:func:`pipeline.models.effects_motion.nominal_stiffness`)."""
    if FAMILIES[nominal].motion:
        from pipeline.models import effects_motion

        return effects_motion.nominal_stiffness(nominal, params, x_rms=x_rms, v_rms=v_rms)
    p = dict(zip(FAMILIES[nominal].nominal_params, np.asarray(params, float), strict=True))
    if nominal == "linear":
        return float(p["k"]), float(p["m"])
    if nominal == "boucwen":
        return float(p["A"]), float(p["m"])
    return float(p["P2"]), 1.0
