"""The identification objective: eq. 8 MSE summed over experiments, plus the eq. 10 penalty.

Penalty, with the paper's typo in the upper branch fixed (its ``(P_max - P)^2 / P_max`` squared again):

.. math::

    \\mathrm{pen}(P_i) = \\begin{cases}
        20 \\left((P_{i,min} - P_i)/P_{i,min}\\right)^2 & P_i < P_{i,min} \\\\
        0 & P_{i,min} \\le P_i \\le P_{i,max} \\\\
        20 \\left((P_{i,max} - P_i)/P_{i,max}\\right)^2 & P_i > P_{i,max}
    \\end{cases}

summed over the parameters. A bound of exactly zero cannot scale the excursion; the width of the
range scales it instead, as it does for the log coordinates of :mod:`pipeline.search`.
"""

from collections.abc import Mapping, Sequence

import numpy as np

from pipeline.models.base import Model, mse, scaled_residuals, weighted_norm

PENALTY_WEIGHT = 20.0


def check_bounds(lower: np.ndarray, upper: np.ndarray, names: Sequence[str] | None = None):
    """Finite 1-D bounds with ``lower < upper`` everywhere; the error names the offending parameter."""
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    if lower.ndim != 1 or lower.shape != upper.shape:
        raise ValueError(f"lower and upper must be 1-D of equal length; got {lower.shape} and {upper.shape}")
    names = list(names) if names is not None else [f"p{i}" for i in range(lower.size)]
    for i in range(lower.size):
        if not (np.isfinite(lower[i]) and np.isfinite(upper[i])):
            raise ValueError(f"bounds of {names[i]!r} must be finite; got [{lower[i]}, {upper[i]}]")
        if not lower[i] < upper[i]:
            raise ValueError(
                f"lower bound of {names[i]!r} must be below its upper bound; got "
                f"lower={lower[i]}, upper={upper[i]}"
            )
    return lower, upper


def penalty_scales(
    lower: np.ndarray, upper: np.ndarray, by_width: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """What eq. 10 divides a parameter's excursion below and above its box by: the bound, or the
    width of the range where the bound is zero or where ``by_width`` (a boolean mask) says so."""
    width = upper - lower
    lo_scale = np.where(lower != 0, np.abs(lower), width)
    hi_scale = np.where(upper != 0, np.abs(upper), width)
    if by_width is not None:
        lo_scale = np.where(by_width, width, lo_scale)
        hi_scale = np.where(by_width, width, hi_scale)
    return lo_scale, hi_scale


def penalty(
    params: np.ndarray, lower: np.ndarray, upper: np.ndarray, *, by_width: np.ndarray | None = None
) -> np.ndarray:
    """Eq. 10 penalty of every member of ``params (..., D)``; zero inside the box.

    ``by_width`` (a boolean mask over the parameters) scales those parameters' excursions by the
    width of their range instead of by the bound: DE's log coordinates (:mod:`pipeline.search`).
    """
    p = np.asarray(params, dtype=float)
    if np.all((p >= lower) & (p <= upper)):  # the usual case once DE has settled: nothing to add
        return np.zeros(p.shape[:-1])
    lo_scale, hi_scale = penalty_scales(lower, upper, by_width)
    below = np.where(p < lower, ((lower - p) / lo_scale) ** 2, 0.0)
    above = np.where(p > upper, ((upper - p) / hi_scale) ** 2, 0.0)
    return PENALTY_WEIGHT * np.sum(below + above, axis=-1)


def full_vectors(pop: np.ndarray, full_params: np.ndarray | None, free: np.ndarray | None) -> np.ndarray:
    """Members over all of a model's parameters: the ``free`` ones (a boolean mask) from ``pop
    (..., D_free)``, the fixed ones from ``full_params``; ``pop`` itself when every one is free."""
    if free is None or np.all(free):
        return pop
    base = np.asarray(full_params, dtype=float)
    full = np.broadcast_to(base, (*np.shape(pop)[:-1], base.size)).copy()
    full[..., np.asarray(free, dtype=bool)] = pop
    return full


class _Unprepared:
    """A record of a model without the prepared path (the augmented models of
    :mod:`pipeline.models.effects`): every call validates and simulates through the model. With
    sample ``weight`` the cost is the weighted eq. 8 of :func:`pipeline.models.base.mse` (a
    held-out score window of the diagnosis), as the prepared path computes it."""

    def __init__(
        self,
        model: Model,
        u: np.ndarray,
        ref: np.ndarray,
        dt: float,
        substeps: int,
        hold: str,
        weight: np.ndarray | None = None,
    ):
        self.model, self.u, self.ref, self.dt, self.substeps, self.hold = model, u, ref, dt, substeps, hold
        self.weight = None if weight is None else np.asarray(weight, dtype=float)
        self.norm = weighted_norm(self.ref, self.weight)
        self.wsum = float(self.ref.size if weight is None else np.sum(self.weight))

    def _simulate(self, pop: np.ndarray) -> np.ndarray:
        return self.model.simulate(pop, self.u, self.dt, substeps=self.substeps, hold=self.hold)

    def cost(self, pop: np.ndarray) -> np.ndarray:
        if self.weight is None:
            return self.model.cost(pop, self.u, self.ref, self.dt, substeps=self.substeps, hold=self.hold)
        return mse(self.ref, self._simulate(pop), self.weight)

    def residuals(self, pop: np.ndarray) -> np.ndarray:
        return scaled_residuals(self.ref, self._simulate(pop), self.weight, self.norm)

    def score(self, params: np.ndarray) -> tuple[float, float, float]:
        value = float(self.cost(np.asarray(params, dtype=float)[None])[0])
        if not np.isfinite(value):
            return np.inf, -np.inf, np.inf
        return (
            value,
            float(100.0 * (1.0 - np.sqrt(value / 100.0))),
            float(np.sqrt(value / 100.0 * self.norm / self.wsum)),
        )


class SummedCost:
    """The DE objective: the eq. 8 MSE of each parameter vector summed over prepared records.

    ``cost(pop (S, D_free)) -> (S,)``. Every record was validated and prepared once
    (:meth:`pipeline.models.base.Family.prepare`); a call only assembles full parameter vectors
    and runs the kernels.

    Attributes
    ----------
    parts : the prepared records (each with ``cost`` and ``residuals``).
    """

    def __init__(
        self, parts: Sequence, full_params: np.ndarray | None = None, free: np.ndarray | None = None
    ):
        if not parts:
            raise ValueError("need at least one record")
        self.parts = list(parts)
        if free is not None and np.all(free):
            free = None  # every parameter searched: no full vectors to assemble
        self.free = None if free is None else np.asarray(free, dtype=bool)
        self.base = None if free is None else np.asarray(full_params, dtype=float)

    def full(self, pop: np.ndarray) -> np.ndarray:
        """Full parameter vectors from the free ones (the fixed ones from ``full_params``)."""
        return full_vectors(np.asarray(pop, dtype=float), self.base, self.free)

    def __call__(self, pop: np.ndarray) -> np.ndarray:
        full = self.full(pop)
        total = self.parts[0].cost(full)
        for part in self.parts[1:]:
            total = total + part.cost(full)
        return total

    def residuals(self, pop: np.ndarray) -> np.ndarray:
        """The scaled residual vectors of ``pop (..., D_free)``: every record's scored residuals,
        end to end, ``(..., M)``; the sum of squares of a row is its :meth:`__call__` cost (the vector a
        least-squares refinement works on, :mod:`pipeline.polish`). A member whose simulation
        diverges gets a row of ``+inf``."""
        full = self.full(pop)
        with np.errstate(over="ignore", invalid="ignore"):
            out = np.concatenate([part.residuals(full) for part in self.parts], axis=-1)
        out[~np.all(np.isfinite(out), axis=-1)] = np.inf
        return out


def summed_cost(
    model: Model,
    inputs: Sequence[np.ndarray],
    references: Sequence[np.ndarray],
    dt: float,
    *,
    substeps: int = 1,
    hold: str = "zoh",
    full_params: np.ndarray | None = None,
    free: np.ndarray | None = None,
    weights: Sequence[np.ndarray | None] | None = None,
    channels: Sequence[Mapping[str, np.ndarray] | None] | None = None,
    periodic: Sequence[bool] | None = None,
    input_kind: str | None = None,
    output_kind: str | None = None,
    periods: int = 1,
    warmup: int = 0,
) -> SummedCost:
    """A DE cost: the eq. 8 MSE of one parameter vector summed over several experiments.

    Parameters
    ----------
    model : the simulator.
    inputs, references : one (N_e,) input and reference per experiment; all share the parameters.
    dt, substeps : sampling interval and RK4 steps per sample.
    hold : how the model takes the input between samples (``"zoh"``, ``"linear"``, ``"bandlimited"``).
    full_params, free : when some parameters are fixed, DE searches only ``free`` (a boolean mask
        over ``model.param_names``) and the fixed ones are taken from ``full_params``.
    weights, channels, periodic : per experiment, its sample weights, extra input channels and
        whether it is one period of a periodic steady state (see
        :meth:`pipeline.models.base.Family.prepare`).
    input_kind, output_kind, periods, warmup : shared by every experiment (as ``prepare``).

    Returns
    -------
    :class:`SummedCost`, ``cost(pop (S, D_free)) -> (S,)``, validated and prepared once here.
    """
    if len(inputs) != len(references) or not inputs:
        raise ValueError(f"need one reference per input; got {len(inputs)} inputs, {len(references)} refs")
    n = len(inputs)
    weights = [None] * n if weights is None else list(weights)
    channels = [None] * n if channels is None else list(channels)
    periodic = [False] * n if periodic is None else list(periodic)
    parts = []
    for e in range(n):
        u, r = np.asarray(inputs[e], float), np.asarray(references[e], float)
        if model.prepare is None:
            if channels[e] or periodic[e] or warmup:
                raise ValueError(f"model {model.name!r} takes no channels, periodic records or warm-up")
            parts.append(_Unprepared(model, u, r, dt, substeps, hold, weights[e]))
            continue
        parts.append(
            model.prepare(
                u,
                dt,
                ref=r,
                weight=weights[e],
                substeps=substeps,
                hold=hold,
                input_kind=input_kind,
                output_kind=output_kind,
                channels=channels[e],
                periodic=bool(periodic[e]),
                periods=periods,
                warmup=warmup,
            )
        )
    return SummedCost(parts, full_params, free)
