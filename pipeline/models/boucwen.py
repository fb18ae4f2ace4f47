"""The force-driven Bouc-Wen oscillator of the paper (eq. 11, n = 2, no linear spring).

.. math::

    \\dot x = v, \\qquad
    \\dot v = (f - c v - z)/m, \\qquad
    \\dot z = -\\alpha |v| z |z| - \\beta v z^2 + A v,

with parameters ``[m, c, alpha, beta, A]``, zero initial conditions and the displacement ``x`` as
output. Integration is classical RK4 with the input held over each sample (zero-order hold),
``substeps`` RK4 steps per sample.
"""

import numpy as np

from pipeline.models import _kernels
from pipeline.models.base import Model, check_params, check_signal, check_step, mse_from_sse

PARAM_NAMES = ("m", "c", "alpha", "beta", "A")
#: the paper's reference system (section 6.1)
REFERENCE = np.array([1.0, 20.0, 1.5, -1.5, 6680.0])


def simulate(
    params: np.ndarray, u: np.ndarray, dt: float, *, substeps: int = 1, hold: str = "zoh"
) -> np.ndarray:
    """Displacement response of eq. 11.

    Parameters
    ----------
    params : (..., 5) array in the order ``[m, c, alpha, beta, A]``.
    u : (N,) input force, held constant over each sample interval.
    dt : sample interval in seconds.
    substeps : RK4 steps per sample.
    hold : ``"zoh"`` only (see :mod:`pipeline.models.base`).

    Returns
    -------
    (..., N) displacement with ``x[..., 0] = 0``; NaN or inf after a divergence.
    """
    flat, lead = check_params(params, 5)
    if hold != "zoh":  # the specialised kernels hold the input, as the paper's data do
        raise ValueError(
            f"the boucwen kernels hold the input over each sample; got hold={hold!r} "
            "(boucwen_general also takes hold='linear')"
        )
    u = check_signal("u", u)
    dt, substeps = check_step(dt, substeps)
    # pad to whole vectors with copies of the last member (valid, same cost), sliced away below
    n = flat.shape[0]
    pt = np.empty((5, n + (-n % _kernels.LANES)))
    pt[:, :n] = flat.T
    pt[:, n:] = flat[-1:].T
    out = np.empty((u.shape[0], pt.shape[1]))
    _kernels.boucwen_simulate_population(pt, u, dt, substeps, out)
    return np.ascontiguousarray(out[:, :n].T).reshape(*lead, u.shape[0])


def simulate_scalar(params: np.ndarray, u: np.ndarray, dt: float, *, substeps: int = 1) -> np.ndarray:
    """Same as :func:`simulate` through the one-member kernel (reference and benchmark baseline)."""
    flat, lead = check_params(params, 5)
    u = check_signal("u", u)
    dt, substeps = check_step(dt, substeps)
    out = np.empty((flat.shape[0], u.shape[0]))
    for s in range(flat.shape[0]):
        _kernels.boucwen_simulate_scalar(flat[s], u, dt, substeps, out[s])
    return out.reshape(*lead, u.shape[0])


def cost(
    params: np.ndarray, u: np.ndarray, ref: np.ndarray, dt: float, *, substeps: int = 1, hold: str = "zoh"
) -> np.ndarray:
    """Eq. 8 MSE in percent of every member against ``ref``, without storing trajectories.

    Parameters
    ----------
    params : (..., 5) population.
    u, ref : (N,) input force and the measured displacement it is compared with.
    dt, substeps : as in :func:`simulate`.

    Returns
    -------
    (...) MSE in percent; ``+inf`` where the simulation diverges, never NaN.
    """
    flat, lead = check_params(params, 5)
    if hold != "zoh":  # the specialised kernels hold the input, as the paper's data do
        raise ValueError(
            f"the boucwen kernels hold the input over each sample; got hold={hold!r} "
            "(boucwen_general also takes hold='linear')"
        )
    u = check_signal("u", u)
    ref = check_signal("ref", ref, u.shape[0])
    dt, substeps = check_step(dt, substeps)
    # pad to whole vectors with copies of the last member (valid, same cost), sliced away below
    n = flat.shape[0]
    pt = np.empty((5, n + (-n % _kernels.LANES)))
    pt[:, :n] = flat.T
    pt[:, n:] = flat[-1:].T
    sse = np.empty(pt.shape[1])
    _kernels.boucwen_sse_population(pt, u, ref, dt, substeps, sse)
    return mse_from_sse(sse[:n], ref).reshape(lead)


MODEL = Model("boucwen", PARAM_NAMES, "force", "displacement", simulate, cost)
