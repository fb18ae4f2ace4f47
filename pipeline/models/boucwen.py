"""The force-driven Bouc-Wen oscillator of the paper (eq. 11, n = 2, no linear spring).

.. math::

    \\dot x = v, \\qquad
    \\dot v = (f - c v - z)/m, \\qquad
    \\dot z = -\\alpha |v| z |z| - \\beta v z^2 + A v,

with parameters ``[m, c, alpha, beta, A]``, zero initial conditions and the displacement ``x`` as
output (or the velocity ``v``, or the acceleration ``v'`` at the sample: ``output_kind``).
Integration is classical RK4, ``substeps`` steps per sample, through the population integrator of
:mod:`pipeline.models.integrate` with the hand-folded step
:func:`pipeline.models._kernels.bw_rk4_stages` (``1/m`` folded into the stage weights); with the
input held over each sample (``hold="zoh"``, how the paper's data were generated) the results are
bit for bit those of the hand-written kernels of :mod:`pipeline.models._kernels`.
"""

import numpy as np
from numba import njit

from pipeline.models import _kernels
from pipeline.models._kernels import FASTMATH, bw_rk4_stages
from pipeline.models.base import check_params, check_signal, check_step, family

PARAM_NAMES = ("m", "c", "alpha", "beta", "A")
#: the paper's reference system (section 6.1)
REFERENCE = np.array([1.0, 20.0, 1.5, -1.5, 6680.0])


def _table(p: np.ndarray, h: float) -> np.ndarray:
    # the folded stage weights exactly as the hand-written kernels compute them
    minv = 1.0 / p[:, 0]
    return np.array([(0.5 * h) * minv, h * minv, (h / 6.0) * minv, p[:, 1], p[:, 2], p[:, 3], p[:, 4], minv])


@njit(inline="always", fastmath=FASTMATH)
def _step(y, u0, um, u1, h, q, m):
    return bw_rk4_stages(
        y[0],
        y[1],
        y[2],
        u0[0],
        um[0],
        u1[0],
        h,
        q[0, m],
        q[1, m],
        q[2, m],
        q[3, m],
        q[4, m],
        q[5, m],
        q[6, m],
    )


@njit(inline="always", fastmath=FASTMATH)
def _readout(y, u, q, m, which):
    if which == 1:
        return y[1]
    if which == 2:
        return (u[0] - q[3, m] * y[1] - y[2]) * q[7, m]
    return y[0]


MODEL = family(
    "boucwen",
    PARAM_NAMES,
    states=("x", "v", "z"),
    inputs=("force",),
    outputs=("displacement", "velocity", "acceleration"),
    readout=_readout,
    step=_step,
    table=_table,
    # the sweeps' hot path: the hand-written fused kernel, about 15 % faster than the generated one
    fast_sse=_kernels.boucwen_sse_population,
)
simulate = MODEL.simulate
cost = MODEL.cost


def simulate_scalar(params: np.ndarray, u: np.ndarray, dt: float, *, substeps: int = 1) -> np.ndarray:
    """Displacement of eq. 11, input held, through the one-member hand-written kernel (reference and
    benchmark baseline)."""
    flat, lead = check_params(params, 5)
    u = check_signal("u", u)
    dt, substeps = check_step(dt, substeps)
    out = np.empty((flat.shape[0], u.shape[0]))
    for s in range(flat.shape[0]):
        _kernels.boucwen_simulate_scalar(flat[s], u, dt, substeps, out[s])
    return out.reshape(*lead, u.shape[0])
