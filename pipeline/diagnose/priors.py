"""Priors of the diagnosis: the search boxes of the effects and the score-test grids, from the data.

The effect models themselves (their equations, parameters and off values) live in
:mod:`pipeline.models.effects`; what this module adds is the diagnosis's judgement of how large
each effect may plausibly be on a given record: every bound is a multiple of the motion scales of
the fitted nominal model (:class:`Scales`, :func:`fit_scales`), so a record in millimetres or in
metres gets the same boxes in its own units.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.models import effects


@dataclass(frozen=True)
class Scales:
    """Scales of the motion that set effect bounds (from the baseline fit's simulated states).

    Attributes
    ----------
    x_rms : largest RMS displacement over the experiments.
    v_rms : largest RMS velocity.
    v_rms_min : smallest RMS velocity (the smoothing of friction must be small for every record).
    travel : largest travelled distance ``int |v| dt`` over a whole record.
    k_ref : the nominal's elastic stiffness (``k``, ``A`` or ``P2``; per unit mass for the valve).
    m_ref : its mass (1 for the valve).
    dt : sample interval.
    f_rms : largest RMS input over the experiments (``None``: not measured, the nominal's elastic
        force at one RMS displacement ``k_ref x_rms`` stands in for it).
    motion : a motion-driven nominal (motion in, force out; ``k_ref`` is then its force's secant
        stiffness at the RMS motion, :func:`pipeline.models.effects_motion.nominal_stiffness`).
    """

    x_rms: float
    v_rms: float
    v_rms_min: float
    travel: float
    k_ref: float
    m_ref: float
    dt: float
    f_rms: float | None = None
    motion: bool = False

    @property
    def omega(self) -> float:
        """First natural frequency sqrt(k_ref / m_ref), rad/s."""
        return float(np.sqrt(abs(self.k_ref) / self.m_ref))


def effect_bounds(effect: str, scales: Scales) -> dict[str, tuple[float, float]]:
    """Search bounds of an effect's parameters from the data scale; fixed constants as (v, v).

    The rule (``X`` = ``x_rms``, ``V`` = ``v_rms``, ``k`` = ``k_ref``, ``m`` = ``m_ref``): every
    force-like term may reach the nominal's elastic force at one RMS displacement, ``k X``, at
    the motion's RMS scale, with either sign, so that zero (off) lies inside the box:

    - ``Fc`` in ``+-k X``;  ``c2`` in ``+-k X / V^2``;  ``k`` (linear_stiffness) and ``A_h`` in
      ``+-k``;  ``k3`` in ``[-0.1, 1] k / X^2`` and ``k2`` in ``+-0.3 k / X``: a softening spring
      loses its restoring force (and the response escapes) at ``sqrt(k / |k3|)`` or ``k / |k2|``,
      about 3 X at these limits, so the boxes stop where most members would diverge;
    - ``kd`` in ``+-0.9 / travel`` (at most 90 % of the stiffness lost, or gained, by the end of
      the longest travel);  ``tau`` in ``+-10 dt``;  ``dn`` in ``[-1, 2]`` (n from 1 to 4);
    - ``mu2`` in ``[-0.1, 0.5]``, ``w2`` in ``[0.2, 5] omega`` capped at 60 % of the Nyquist
      frequency in rad/s (RK4 stays stable), ``zeta2`` in ``[0.005, 0.3]``;
    - ``gamma_h`` in ``[0.05, 50] / X^2`` and ``delta_h`` in ``+-50 / X^2`` (yield displacements
      from about X / 7 to 4.5 X); on a motion-driven nominal ``A_h`` in ``+-10 k``: there ``k`` is
      the secant of the whole force, and a damper's hysteretic force (an MR damper's yield force)
      is most of it, reached within a yield displacement far below X, so its pre-yield stiffness
      ``A_h`` is many secants (``+-k`` let the hysteretic force reach only ``k x_y``);
    - ``v_eps`` fixed at ``0.1 v_rms_min``;
    - ``kc`` (contact) in ``[-0.5, 10] k`` (a stop up to ten times the nominal's stiffness, or a
      spring going half slack past the gap), the upper end capped where the contact's frequency
      ``sqrt((k + kc) / m)`` reaches 60 % of the Nyquist frequency in rad/s (RK4 stays stable);
      ``gap`` in ``+-3 X``;
    - ``fd`` (input_deadzone) in ``[-0.3, 1] F`` with ``F`` the largest RMS input
      (:attr:`Scales.f_rms`): a dead-zone up to the input's RMS (most of a low-level record lost),
      or an over-compensation of 30 % of it.
    """
    X, V, k, m = scales.x_rms, scales.v_rms, abs(scales.k_ref), scales.m_ref
    nyq = 0.6 * np.pi / scales.dt
    F = scales.f_rms if scales.f_rms is not None else k * X
    w = scales.omega
    table: dict[str, dict[str, tuple[float, float]]] = {
        "coulomb_friction": {"Fc": (-k * X, k * X), "v_eps": (0.1 * scales.v_rms_min,) * 2},
        "cubic_stiffness": {"k3": (-0.1 * k / X**2, k / X**2)},
        "quadratic_stiffness": {"k2": (-0.3 * k / X, 0.3 * k / X)},
        "quadratic_damping": {"c2": (-k * X / V**2, k * X / V**2)},
        "bw_exponent": {"dn": (-1.0, 2.0)},
        "linear_stiffness": {"k": (-k, k)},
        "stiffness_degradation": {"kd": (-0.9 / scales.travel, 0.9 / scales.travel)},
        "sensor_delay": {"tau": (-10.0 * scales.dt, 10.0 * scales.dt)},
        "second_mode": {"mu2": (-0.1, 0.5), "w2": (0.2 * w, min(5.0 * w, nyq)), "zeta2": (0.005, 0.3)},
        "hysteresis": {
            "A_h": (-10.0 * k, 10.0 * k) if scales.motion else (-k, k),
            "gamma_h": (0.05 / X**2, 50.0 / X**2),
            "delta_h": (-50.0 / X**2, 50.0 / X**2),
        },
        "contact": {"kc": (-0.5 * k, min(10.0 * k, nyq**2 * m - k)), "gap": (-3.0 * X, 3.0 * X)},
        "input_deadzone": {"fd": (-0.3 * F, F)},
    }
    return table[effect]


def score_grid(effect: str, scales: Scales) -> list[dict[str, float]]:
    """Values of the shape (nuisance) parameters at which the score test is evaluated.

    With the switch at zero the shape parameters are not identified (Davies' problem), so the
    test is run at each grid point and the largest statistic kept, its p-value multiplied by
    the grid size (Bonferroni).

    - ``second_mode``: ``w2`` on 48 log-spaced points over its bounds (0.2 to 5 times the first
      natural frequency, 7 % apart: a lightly damped mode is only seen by a test frequency within
      about its half-power bandwidth, so a coarse grid misses it) and ``zeta2`` at 0.02 and 0.08.
    - ``hysteresis``: yield displacement ``x_y`` at 0.3, 0.6, 1, 1.7 and 3 RMS displacements, with
      ``gamma_h + delta_h = 1 / x_y^2`` split evenly or 80/20 (fuller or thinner loops).
    - ``contact``: ``gap`` at 0.3, 0.5, 0.8, 1.2 and 2 RMS displacements on either side (a
      stop engaged from most of the time to a few per cent of it on the largest record, and
      more often relative to the smaller records' motion).
    - every other effect: one point (its fixed constants only).
    """
    b = effect_bounds(effect, scales)
    fixed = {p: b[p][0] for p in effects.EFFECT_SPECS[effect].fixed}
    if effect == "second_mode":
        lo, hi = b["w2"]
        return [{"w2": float(w), "zeta2": z} for z in (0.02, 0.08) for w in np.geomspace(lo, hi, 48)]
    if effect == "hysteresis":
        return [
            {"gamma_h": g / (r * scales.x_rms) ** 2, "delta_h": (1.0 - g) / (r * scales.x_rms) ** 2}
            for r in (0.3, 0.6, 1.0, 1.7, 3.0)
            for g in (0.5, 0.8)
        ]
    if effect == "contact":
        return [{"gap": sign * r * scales.x_rms} for sign in (1.0, -1.0) for r in (0.3, 0.5, 0.8, 1.2, 2.0)]
    return [fixed]


def fit_scales(
    nominal: str,
    params: np.ndarray,
    inputs: Sequence[np.ndarray],
    dt: float,
    *,
    substeps: int = 1,
    hold: str = "zoh",
    **record,
) -> Scales:
    """Motion scales of the fitted nominal on every experiment's input (no output is read).

    Parameters
    ----------
    nominal : the nominal family.
    params : its fitted vector.
    inputs : every experiment's input record (the held-out one included: only its input is used).
    dt, substeps, hold : as the fits.
    record : a motion-driven family's record keywords (``input_kind``).

    Returns
    -------
    Scales
        ``x_rms``, ``v_rms`` the largest RMS displacement and velocity over the experiments,
        ``v_rms_min`` the smallest RMS velocity, ``travel`` the largest :math:`\\int |v| dt`,
        the nominal's stiffness and mass (:func:`pipeline.models.effects.nominal_stiffness`) and
        ``f_rms`` the largest RMS input.
    """
    x_rms, v_rms, travel = [], [], []
    for u in inputs:
        st = effects.states(nominal, params, u, dt, substeps=substeps, hold=hold, **record)
        x_rms.append(float(np.sqrt(np.mean(st["x"] ** 2))))
        v_rms.append(float(np.sqrt(np.mean(st["v"] ** 2))))
        travel.append(float(st["s"][-1]))
    # a motion-driven nominal's stiffness is its force's secant at the RMS motion
    motion = dict(x_rms=max(x_rms), v_rms=max(v_rms)) if effects.FAMILIES[nominal].motion else {}
    k_ref, m_ref = effects.nominal_stiffness(nominal, params, **motion)
    return Scales(
        x_rms=max(x_rms),
        v_rms=max(v_rms),
        v_rms_min=min(v_rms),
        travel=max(travel),
        k_ref=k_ref,
        m_ref=m_ref,
        dt=dt,
        f_rms=max(float(np.sqrt(np.mean(np.asarray(u, float) ** 2))) for u in inputs),
        motion=bool(motion),
    )
