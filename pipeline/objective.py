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

from collections.abc import Callable, Sequence

import numpy as np

from pipeline.models.base import Model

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
    width = upper - lower
    lo_scale = np.where(lower != 0, np.abs(lower), width)
    hi_scale = np.where(upper != 0, np.abs(upper), width)
    if by_width is not None:
        lo_scale = np.where(by_width, width, lo_scale)
        hi_scale = np.where(by_width, width, hi_scale)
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
) -> Callable[[np.ndarray], np.ndarray]:
    """A DE cost: the eq. 8 MSE of one parameter vector summed over several experiments.

    Parameters
    ----------
    model : the simulator.
    inputs, references : one (N_e,) input and reference per experiment; all share the parameters.
    dt, substeps : sampling interval and RK4 steps per sample.
    hold : how the model integrates between input samples (``"zoh"`` or ``"linear"``).
    full_params, free : when some parameters are fixed, DE searches only ``free`` (a boolean mask
        over ``model.param_names``) and the fixed ones are taken from ``full_params``.

    Returns
    -------
    ``cost(pop (S, D_free)) -> (S,)``.
    """
    if len(inputs) != len(references) or not inputs:
        raise ValueError(f"need one reference per input; got {len(inputs)} inputs, {len(references)} refs")
    pairs = [(np.asarray(u, float), np.asarray(r, float)) for u, r in zip(inputs, references, strict=True)]
    if free is not None and np.all(free):
        free = None  # every parameter searched: no full vectors to assemble
    if free is not None:
        free = np.asarray(free, dtype=bool)
        base = np.asarray(full_params, dtype=float)

    def cost(pop: np.ndarray) -> np.ndarray:
        pop = np.asarray(pop, dtype=float)
        if free is not None:
            full = np.broadcast_to(base, (*pop.shape[:-1], base.size)).copy()
            full[..., free] = pop
            pop = full
        total = np.zeros(pop.shape[:-1])
        for u, r in pairs:
            total = total + model.cost(pop, u, r, dt, substeps=substeps, hold=hold)
        return total

    return cost
