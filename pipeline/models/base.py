"""The model interface shared by every simulator, and the validation their wrappers share.

A model maps a parameter population ``(..., P)`` and one input record ``u (N,)`` sampled at ``dt`` to
the predicted output ``(..., N)``, and to the normalised mean-square error against a reference
(paper eq. 8),

.. math:: \\mathrm{MSE}(P) = \\frac{100}{N \\sigma^2_{ref}} \\sum_{i=1}^{N} (ref_i - \\hat y_i(P))^2 ,

in percent; ``+inf`` where the simulation diverges, never NaN.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.models import _kernels


def check_params(params: np.ndarray, n_params: int) -> tuple[np.ndarray, tuple[int, ...]]:
    """Return ``params`` as a C-contiguous (S, P) float array and the leading shape to restore."""
    arr = np.asarray(params, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != n_params:
        raise ValueError(f"params must have shape (..., {n_params}); got {arr.shape}")
    return np.ascontiguousarray(arr.reshape(-1, n_params)), arr.shape[:-1]


def check_signal(name: str, x: np.ndarray, n: int | None = None) -> np.ndarray:
    """A finite 1-D float array of at least two samples (and length ``n`` when given)."""
    arr = np.ascontiguousarray(np.asarray(x, dtype=float))
    if arr.ndim != 1 or arr.shape[0] < 2:
        raise ValueError(f"{name} must be 1-D with at least 2 samples; got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} samples but the input has {n}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"{name} contains NaN or inf (first at sample {bad}: {arr[bad]})")
    return arr


#: input holds a model may integrate with: over each sample, or linearly between samples
HOLDS = {"zoh": 0, "linear": 1}


def check_hold(hold: str) -> int:
    if hold not in HOLDS:
        raise ValueError(f"input hold {hold!r} is not one of {', '.join(HOLDS)}")
    return HOLDS[hold]


def check_step(dt: float, substeps: int) -> tuple[float, int]:
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive and finite; got {dt}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer; got {substeps}")
    return float(dt), int(substeps)


def mse_from_sse(sse: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Eq. 8 from a sum of squared errors; a constant reference cannot normalise."""
    var = float(np.var(ref))
    if not var > 0:
        raise ValueError("the reference signal is constant: its variance cannot normalise the MSE")
    out = 100.0 * np.asarray(sse, dtype=float) / (ref.shape[0] * var)
    out[~np.isfinite(out)] = np.inf
    return out


def mse(ref: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """Eq. 8 for predictions ``pred (..., N)`` against ``ref (N,)``; ``+inf`` for non-finite rows."""
    ref = np.asarray(ref, dtype=float)
    pred = np.asarray(pred, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        sse = np.sum((pred - ref) ** 2, axis=-1)
    return mse_from_sse(np.atleast_1d(sse), ref).reshape(sse.shape)


@dataclass(frozen=True)
class Model:
    """A simulator with named parameters.

    Attributes
    ----------
    name : registry name (``model=NAME`` on the command line).
    param_names : parameter order of the last axis of ``params``.
    input_kind, output_kind : what the input drives and what the output measures (dataset layout).
    simulate : ``simulate(params, u, dt, *, substeps=1, hold="zoh") -> (..., N)``.
    cost : ``cost(params, u, ref, dt, *, substeps=1, hold="zoh") -> (...)``, eq. 8 in percent.
    """

    name: str
    param_names: tuple[str, ...]
    input_kind: str
    output_kind: str
    simulate: Callable[..., np.ndarray]
    cost: Callable[..., np.ndarray]

    @property
    def n_params(self) -> int:
        return len(self.param_names)


def generic_model(
    name: str,
    param_names: tuple[str, ...],
    n_states: int,
    rhs: Callable,
    readout: Callable,
    *,
    input_kind: str,
    output_kind: str,
) -> Model:
    """Build a :class:`Model` from numba ``rhs(y, p, f, dy)`` and ``readout(y, p, f)`` functions,
    integrated by :func:`pipeline.models._kernels.generic_simulate` (RK4; the input held over each
    sample, or with ``hold="linear"`` interpolated linearly between samples)."""
    n_params = len(param_names)

    def simulate(
        params: np.ndarray, u: np.ndarray, dt: float, *, substeps: int = 1, hold: str = "zoh"
    ) -> np.ndarray:
        flat, lead = check_params(params, n_params)
        u = check_signal("u", u)
        dt, substeps = check_step(dt, substeps)
        out = np.empty((flat.shape[0], u.shape[0]))
        _kernels.generic_simulate(rhs, readout, n_states, flat, u, dt, substeps, check_hold(hold), out)
        return out.reshape(*lead, u.shape[0])

    def cost(
        params: np.ndarray, u: np.ndarray, ref: np.ndarray, dt: float, *, substeps: int = 1, hold: str = "zoh"
    ) -> np.ndarray:
        ref = check_signal("ref", ref, np.shape(u)[0] if np.ndim(u) == 1 else None)
        return mse(ref, simulate(params, u, dt, substeps=substeps, hold=hold))

    simulate.__doc__ = f"Simulate the {name} model: params (..., {n_params}) in order {param_names}."
    cost.__doc__ = f"Eq. 8 MSE (percent) of the {name} model against ``ref``; +inf where it diverges."
    return Model(name, tuple(param_names), input_kind, output_kind, simulate, cost)
