"""Local refinement of a DE estimate on the same objective: bounded least squares on its residuals.

The summed eq. 8 cost DE minimises is a sum of squares,

.. math::

    C(P) = \\sum_e \\frac{100}{N_e \\sigma^2_{y_e}} \\sum_{i=1}^{N_e} (y_{e,i} - \\hat y_{e,i}(P))^2
         = \\lVert r(P) \\rVert^2, \\qquad
    r_e(P) = \\sqrt{\\frac{100}{N_e \\sigma^2_{y_e}}} \\, (y_e - \\hat y_e(P)),

with :math:`r` the experiments' scaled residuals end to end. :func:`polish` hands :math:`r` to
``scipy.optimize.least_squares`` (trust-region reflective, the search box as bounds, the start
clipped into it), so near DE's best it converges like Gauss-Newton where DE only creeps. Inside the
box the eq. 10 penalty is zero, so the refined cost is the DE cost there.

The Jacobian is by forward differences, :math:`J_{:,j} = (r(P + h_j e_j) - r(P)) / h_j` with
:math:`h_j = \\sqrt{\\epsilon}\\max(1, |P_j|)` (stepping inward at an upper bound), and the D
perturbed vectors are simulated as ONE population call of the model's ``simulate``: the
population kernels run many members for little more than the price of one, and :math:`r(P)` is
reused from the residual call at the same point. With log-scaled parameters the refinement works,
like DE, in the search coordinates of :mod:`pipeline.search` (:math:`\\ln|p|`), the Jacobian too.

:math:`r` is the ``residuals`` of :func:`pipeline.objective.summed_cost`, the cost DE minimised
(weights, holds, extra channels and periodic records included): the runner refines every run with
it, the diagnosis's fits too (:mod:`pipeline.diagnose.fitting`).
"""

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.search import SearchBox

#: forward-difference step relative to max(1, |P_j|): sqrt of the double precision epsilon
FD_STEP = float(np.sqrt(np.finfo(float).eps))
#: ``polish_status`` of a run whose DE best is not finite (nothing to refine); otherwise the status
#: of ``scipy.optimize.least_squares``: 0 evaluation budget spent, 1 gtol, 2 ftol, 3 xtol, 4 ftol and
#: xtol met; NaN in the store where the run was not refined
STATUS_NOT_FINITE = -2


@dataclass(frozen=True)
class PolishResult:
    """Outcome of :func:`polish`.

    Attributes
    ----------
    x : the refined vector, inside the box.
    cost : the objective at ``x`` (``cost`` if :func:`polish` was given one, else ``||r(x)||^2``).
    n_evals : member simulations, residuals and Jacobians together (the unit of DE's ``n_evals``).
    wall_time : seconds.
    status : ``scipy.optimize.least_squares``'s status, or :data:`STATUS_NOT_FINITE`.
    message : how it ended, in words.
    """

    x: np.ndarray
    cost: float
    n_evals: int
    wall_time: float
    status: int
    message: str


def polish(
    residuals: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    scale: Sequence[str] | None = None,
    cost: Callable[[np.ndarray], np.ndarray] | None = None,
    max_nfev: int = 200,
) -> PolishResult:
    """Refine ``x0`` by bounded least squares on ``residuals`` (module docstring).

    Parameters
    ----------
    residuals : ``residuals(pop (S, D)) -> (S, M)``, e.g. ``summed_cost(...).residuals``.
    x0 : (D,) the start (DE's best); clipped into the box.
    lower, upper : (D,) the box, as bounds.
    scale : per parameter ``"linear"`` or ``"log"``: the refinement works in DE's search coordinates
        (:mod:`pipeline.search`), so a log parameter is refined in ln|p|; ``x`` is in natural units.
    cost : the objective the result's ``cost`` is measured with (DE's cost, so that the two compare
        exactly); by default ``||r(x)||^2``.
    max_nfev : most residual evaluations (``least_squares``'s budget; Jacobians not counted).

    Returns
    -------
    PolishResult
    """
    start = time.perf_counter()
    box = SearchBox.from_scales(lower, upper, scale)
    if int(max_nfev) != max_nfev or max_nfev < 1:
        raise ValueError(f"max_nfev must be a positive integer; got {max_nfev}")
    x_start = np.clip(np.asarray(x0, dtype=float), box.lower, box.upper)
    lower, upper = box.q_lower, box.q_upper  # from here on, search coordinates
    x0 = np.clip(box.to_search(x_start), lower, upper)
    n_evals = 0
    last: dict[str, np.ndarray] = {}

    def evaluate(pop: np.ndarray) -> np.ndarray:
        nonlocal n_evals
        n_evals += pop.shape[0]
        return residuals(box.to_natural(pop))

    def fun(x: np.ndarray) -> np.ndarray:
        if "x" in last and np.array_equal(x, last["x"]):
            return last["r"]
        r = evaluate(x[None])[0]
        last["x"], last["r"] = x.copy(), r
        return r

    def jac(x: np.ndarray) -> np.ndarray:
        h = FD_STEP * np.maximum(1.0, np.abs(x))
        h = np.where(x + h > upper, -h, h)  # stay in the box: the model may not exist outside it
        steps = x + np.diag(h)
        if "x" in last and np.array_equal(x, last["x"]):
            r0, rows = last["r"], evaluate(steps)
        else:
            both = evaluate(np.vstack([x, steps]))
            r0, rows = both[0], both[1:]
        with np.errstate(invalid="ignore"):
            J = (rows - r0).T / h
        J[~np.isfinite(J)] = 0.0  # a perturbed member that diverged says nothing about the slope
        return J

    if not np.all(np.isfinite(fun(x0))):
        return PolishResult(
            x_start,
            np.inf,
            n_evals,
            time.perf_counter() - start,
            STATUS_NOT_FINITE,
            "the start is not finite",
        )
    from scipy.optimize import least_squares

    sol = least_squares(
        fun, x0, jac=jac, bounds=(lower, upper), method="trf", x_scale="jac", max_nfev=int(max_nfev)
    )
    q = np.clip(sol.x, lower, upper)
    x = np.clip(box.to_natural(q), box.lower, box.upper)  # exp(ln b) may miss a bound b by an ulp
    if cost is None:
        final = float(np.sum(fun(box.to_search(x)) ** 2))
    else:
        n_evals += 1
        final = float(np.asarray(cost(x[None]), dtype=float).reshape(-1)[0])
    final = final if np.isfinite(final) else np.inf
    return PolishResult(x, final, n_evals, time.perf_counter() - start, int(sol.status), str(sol.message))


def polish_accepted(de_cost: np.ndarray | float, polish_cost: np.ndarray | float) -> np.ndarray:
    """Whether a run's final estimate is the refined vector: where refining lowered the cost.

    The one rule for the runner and for :func:`pipeline.results.final_estimate`; NaN (not refined)
    is never accepted.
    """
    return np.asarray(polish_cost) < np.asarray(de_cost)
