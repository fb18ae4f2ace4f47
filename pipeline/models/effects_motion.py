"""Unmodelled effects on motion-driven nominals (motion in, force out), for the gap diagnosis.

The force-driven effect library (:mod:`pipeline.models.effects`) integrates the motion of a mass.
On a damper or a structural member under a cyclic test the motion is the *input*: displacement
``x`` and velocity ``v`` are given and the force ``F`` is measured, so only the hysteretic
variable ``z`` and the travelled distance ``s`` are integrated. The families
(:data:`pipeline.models.effects.FAMILIES` entries with ``motion=True``):

``viscous_damper``  ``F = c0 v + k0 x + f0``, params ``[c0, k0, f0]``. A force offset ``f0``
                    rather than ``k0 (x - x0)``: a damper's force carries a static offset (an
                    accumulator's gas preload, a load cell's zero), which ``k0 x0`` can only give
                    with a large ``x0`` when ``k0`` is small, as it is on an MR damper; ``f0`` keeps
                    the nominal linear in its parameters (the data box's least-squares fit).
``boucwen_damper``  the registered model :mod:`pipeline.models.boucwen_damper`,
                    ``F = c0 v + k0 (x - x0) + alpha z``, ``z' = A v - gamma |v| z |z|^(n-1) -
                    beta v |z|^n``, params ``[c0, k0, x0, alpha, A, beta, gamma, n]``.

One superset force serves both and every combination of effects, with ``x_r = x - x0`` (``x0 = 0``
for ``viscous_damper``):

.. math::

    F = c_0 v + k_0 (1 - k_d s) x_r + k_3 x_r^3 + k_2 x_r^2 + c_2 v|v|
        + F_c \\frac{v}{\\sqrt{v^2 + v_\\epsilon^2}} + b_z z + f_0,

    \\dot z = a_z (1 - k_d s) v - \\gamma |v| z |z|^{n-1} - \\beta v |z|^n, \\qquad \\dot s = |v|,

with ``b_z = alpha``, ``a_z = A``, ``n = n + dn`` for ``boucwen_damper`` and, for the
``hysteresis`` effect of ``viscous_damper``, ``b_z = A_h``, ``a_z = 1``, ``gamma = gamma_h``,
``beta = delta_h``, ``n = 2``: the same element the effect library documents for the linear
nominal, force ``A_h w_h`` with ``w_h' = v - gamma_h |v| w_h |w_h| - delta_h v w_h^2``, ``w_h`` in
displacement units so that ``A_h = 0`` turns it off while ``w_h`` stays informative. The effects'
meaning and parameters are those of :mod:`pipeline.models.effects`; on a motion-driven nominal:

- ``coulomb_friction``, ``cubic_stiffness``, ``quadratic_stiffness``, ``quadratic_damping``: force
  terms of the given motion (no integration, so ``v_eps`` has no stability role here; it keeps the
  value the priors give it, 10 % of the smallest RMS velocity);
- ``stiffness_degradation``: ``k0`` and the hysteretic stiffness ``a_z`` lost in proportion to the
  travel ``s``;
- ``bw_exponent`` (``boucwen_damper`` only): ``n + dn``; it is meaningful only where the nominal's
  ``n`` is fixed (with ``n`` free the score test finds its sensitivity re-tuned away);
- ``sensor_delay``: the force read ``tau`` seconds late, ``F_d(t_i) = F(t_i - tau)`` by linear
  interpolation between samples, held at the first sample before the start (the motion before a
  record is unknown; holding is the least assumption, where a force-driven model rests at zero) and
  at the last past the end;
- ``hysteresis`` (``viscous_damper`` only): above.

Motion. Either channel may be the record's input kind; the other is derived by
:func:`pipeline.models.inputs.channel_inputs` exactly as for the registered motion-driven families
(:meth:`pipeline.models.base.Family.prepare`): a velocity from the displacement's slopes (which
amplify white displacement noise by about ``sqrt(2) / dt``, so a noisy record is low-passed first,
in its loader), a displacement by integrating the velocity and removing the least-squares line
(drift), whose origin is then arbitrary: ``x0`` (``boucwen_damper``) absorbs it, and on
``viscous_damper`` ``k0 x`` of a shifted origin is a constant that ``f0`` absorbs. A dataset that
carries both channels is read as given.

Kernel: the package's one population integrator (:func:`pipeline.models.integrate.build_kernel`,
RK4, members innermost, vectorised: ``|z|^(n-1)`` is :func:`pipeline.models._kernels.pow_pos`)
with the superset's right-hand side and force readout, compiled once per process for every
motion-driven augmented model (each differs only in the table that maps its parameters to the
superset's rows). It reads the motion at the RK4 stage times, so every input hold of
:data:`pipeline.models.inputs.HOLDS` applies, as do sample weights, periodic records and
warm-up. ``sensor_delay`` is applied to the stored force after the kernel (the fused SSE path
cannot delay what it does not store).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pipeline.models import effects
from pipeline.models._kernels import FASTMATH, delay_columns
from pipeline.models.base import Family as _BaseFamily
from pipeline.models.base import Model, Prepared
from pipeline.models.boucwen_damper import wen_rate
from pipeline.models.integrate import build_kernel

#: rows of the kernel's parameter table (see :func:`_table`)
ROWS = ("c0", "k0", "x0", "f0", "k3", "k2", "c2", "fc", "ve2", "kd", "bz", "az", "gamma", "beta", "n")
#: the channels every motion-driven kernel reads, in order
CHANNELS = ("displacement", "velocity")
#: the integrated states (``z`` the hysteretic variable, ``s`` the travel)
STATE_NAMES = ("z", "s")


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _rhs(y, u, q, m):
    v = u[1]
    a = q[11, m] * (1.0 - q[9, m] * y[1])
    return wen_rate(y[0], v, a, q[13, m], q[12, m], q[14, m]), abs(v)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _force(y, u, q, m, which):
    # the superset force (module docstring); which: 0 the force, 1 z, 2 s (for states())
    if which == 1:
        return y[0]
    if which == 2:
        return y[1]
    x, v = u[0], u[1]
    xr = x - q[2, m]
    return (
        q[0, m] * v
        + q[1, m] * (1.0 - q[9, m] * y[1]) * xr
        + (q[4, m] * xr + q[5, m]) * (xr * xr)
        + q[6, m] * v * abs(v)
        + q[7, m] * v / np.sqrt(v * v + q[8, m])
        + q[10, m] * y[0]
        + q[3, m]
    )


#: the one kernel of every motion-driven augmented model (compiled on first call)
_KERNEL = build_kernel("motion_superset", len(STATE_NAMES), len(CHANNELS), _force, rhs=_rhs)


def _table(fam: effects.Family, sup: np.ndarray) -> np.ndarray:
    """The kernel table ``(len(ROWS), S)`` from superset parameters ``sup (S, P_sup)``."""
    col = {name: sup[:, i] for i, name in enumerate(fam.superset)}
    n = sup.shape[0]
    zero, one = np.zeros(n), np.ones(n)
    q = np.zeros((len(ROWS), n))
    r = {name: i for i, name in enumerate(ROWS)}
    q[r["c0"]] = col["c0"]
    q[r["k0"]] = col["k0"]
    q[r["x0"]] = col.get("x0", zero)
    q[r["f0"]] = col.get("f0", zero)
    if fam.nominal == "boucwen_damper":
        q[r["bz"]], q[r["az"]] = col["alpha"], col["A"]
        q[r["gamma"]], q[r["beta"]] = col["gamma"], col["beta"]
        q[r["n"]] = col["n"] + col.get("dn", zero)
    else:
        q[r["bz"]], q[r["az"]] = col.get("A_h", zero), one
        q[r["gamma"]], q[r["beta"]] = col.get("gamma_h", zero), col.get("delta_h", zero)
        q[r["n"]] = 2.0
    for row, p in (("k3", "k3"), ("k2", "k2"), ("c2", "c2"), ("fc", "Fc"), ("kd", "kd")):
        q[r[row]] = col.get(p, zero)
    q[r["ve2"]] = col.get("v_eps", one) ** 2
    return q


class _Delayed(Prepared):
    """A prepared record whose force is read ``tau`` late (``sensor_delay``): stored, then shifted."""

    def __init__(self, inner: Prepared, tau_col: int, dt: float) -> None:
        super().__init__(
            inner.family,
            inner.us,
            inner.st,
            inner.h,
            inner.substeps,
            inner.which,
            inner.ref,
            inner.weight,
            inner.n_samples,
            inner.norm,
        )
        self.tau_col, self.dt = tau_col, dt

    def simulate_all(self, params: np.ndarray) -> np.ndarray:
        out = super().simulate_all(params)
        flat = np.ascontiguousarray(out.reshape(-1, out.shape[-1]))
        tau = np.asarray(params, float).reshape(-1, self.family.n_params)[:, self.tau_col]
        delay_columns(flat.T, np.ascontiguousarray(tau / self.dt), True)  # a damper's rest force
        return flat.reshape(out.shape)

    def sse(self, params: np.ndarray) -> np.ndarray:
        pred = self.simulate_all(params)
        with np.errstate(over="ignore", invalid="ignore"):
            e2 = (self.ref - pred) ** 2
            if self.weight is None:
                sse = np.sum(e2, axis=-1)
            else:
                keep = self.weight > 0  # a left-out sample may hold anything
                sse = np.sum(self.weight[keep] * e2[..., keep], axis=-1)
        sse = np.atleast_1d(sse)
        sse[~np.isfinite(sse)] = np.inf
        return sse.reshape(np.shape(params)[:-1])


class _MotionAugmented(_BaseFamily):
    """One motion-driven augmented model: the shared superset kernel and its own parameter table."""

    def __init__(self, key: str) -> None:
        nominal, effs = effects.parse_name(key)
        fam = effects.FAMILIES[nominal]
        self.superset_family = fam
        names = effects.param_names(nominal, effs)
        self.index = np.array([fam.superset.index(p) for p in names])
        self.off = fam.off_vector()
        self.tau_col = names.index("tau") if "sensor_delay" in effs else None
        super().__init__(
            key,
            names,
            states=STATE_NAMES,
            inputs=fam.input_kinds,
            outputs=("force",),
            channels=CHANNELS,
            readout=_force,
            rhs=_rhs,
            table=self._rows,
            rate_independent=False,
        )
        self.kernel = _KERNEL  # one compiled kernel for every motion-driven model

    def _rows(self, flat: np.ndarray, h: float) -> np.ndarray:
        sup = np.broadcast_to(self.off, (flat.shape[0], self.off.size)).copy()
        sup[:, self.index] = flat
        return _table(self.superset_family, sup)

    def prepare(self, u: np.ndarray, dt: float, **record) -> Prepared:
        """:meth:`pipeline.models.base.Family.prepare`, the force delayed for ``sensor_delay``."""
        p = super().prepare(u, dt, **record)
        return p if self.tau_col is None else _Delayed(p, self.tau_col, float(dt))


_MODELS: dict[str, _MotionAugmented] = {}


def _augmented(name: str) -> _MotionAugmented:
    nominal, effs = effects.parse_name(name)
    if not effects.FAMILIES[nominal].motion:
        raise KeyError(f"{nominal!r} is not a motion-driven family; use pipeline.models.effects")
    key = "+".join([nominal, *effs])
    if key not in _MODELS:
        _MODELS[key] = _MotionAugmented(key)
    return _MODELS[key]


def get_motion(name: str) -> Model:
    """The motion-driven model ``"nominal[+effect...]"`` (cached), with ``simulate``, ``cost`` and
    ``prepare`` like every registered family (their record keywords: ``input_kind``, ``weight``,
    ``channels``, ...); ``params (..., P)`` in the order of
    :func:`pipeline.models.effects.param_names`."""
    return _augmented(name).model


def states(
    name: str, params: np.ndarray, u: np.ndarray, dt: float, *, substeps: int = 1, hold: str = "zoh", **record
) -> dict[str, np.ndarray]:
    """The motion and the states of a motion-driven model, each ``(..., N)``.

    ``x`` and ``v`` are the motion the kernel reads (the given channel and the derived one, see
    the module docstring), ``z`` the hysteretic variable (``w_h`` of ``hysteresis``), ``s`` the
    travel and ``force`` the output (delayed by ``sensor_delay``; the states are not).
    """
    aug = _augmented(name)
    p = aug.prepare(u, dt, substeps=substeps, hold=hold, **record)
    lead = np.shape(params)[:-1]
    n = p.n_samples
    out = {
        "x": np.broadcast_to(p.us[-n:, 0], (*lead, n)).copy(),
        "v": np.broadcast_to(p.us[-n:, 1], (*lead, n)).copy(),
        "force": p.simulate(params),
    }
    for which, st in ((1, "z"), (2, "s")):
        p.which = which  # the readout's other outputs; the base method: states are not delayed
        out[st] = Prepared.simulate_all(p, params)[..., p.n_simulated - n :]
    return out


def nominal_stiffness(
    nominal: str, params: np.ndarray, *, x_rms: float | None, v_rms: float | None
) -> tuple[float, float]:
    """``(k_ref, 1)``: the secant stiffness of the nominal force at the RMS motion,

    .. math:: k_{ref} = (|c_0| V + |k_0| X + |\\alpha| \\min(|A| X, z_u)) / X,
              \\qquad z_u = (|A| / (\\beta + \\gamma))^{1/n},

    ``X``, ``V`` the RMS displacement and velocity (the hysteretic term for ``boucwen_damper`` only,
    ``z_u`` its bound; ``|A| X`` where the loop is unbounded). The priors
    (:func:`pipeline.diagnose.priors.effect_bounds`) size every effect's force by ``k_ref X``, the
    nominal's force scale; a damper's ``k0`` alone may be near zero. No mass: ``m_ref = 1``.
    """
    if x_rms is None or v_rms is None or not x_rms > 0:
        raise ValueError(f"the stiffness scale of the motion-driven {nominal!r} needs x_rms > 0 and v_rms")
    p = dict(zip(effects.FAMILIES[nominal].nominal_params, np.asarray(params, float), strict=True))
    force = abs(p["c0"]) * v_rms + abs(p["k0"]) * x_rms
    if nominal == "boucwen_damper":
        a, bg, n = abs(p["A"]), p["beta"] + p["gamma"], p["n"]
        zu = (a / bg) ** (1.0 / n) if bg > 0 and n > 0 else np.inf
        force += abs(p["alpha"]) * min(a * x_rms, zu)
    return float(force / x_rms), 1.0


def kind_kwargs(nominal: str, input_kind: str | None) -> dict[str, str]:
    """The record keywords a nominal's simulations take: ``{"input_kind": ...}`` for a
    motion-driven family (which of displacement and velocity the record gives), ``{}`` otherwise."""
    fam = effects.FAMILIES.get(str(nominal).split("+", 1)[0])
    return {"input_kind": str(input_kind)} if fam is not None and fam.motion and input_kind else {}
