"""Force-driven linear oscillator ``m x'' + c x' + k x = f``.

Parameters ``[m, c, k]``; zero initial conditions; output the displacement ``x``, the velocity or
the acceleration (``output_kind``); RK4 through :mod:`pipeline.models.integrate`, every input hold.
"""

from numba import njit

from pipeline.models._kernels import FASTMATH
from pipeline.models.base import family

PARAM_NAMES = ("m", "c", "k")


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _acc(y, f, q, m):
    return (f - q[1, m] * y[1] - q[2, m] * y[0]) / q[0, m]


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _rhs(y, u, q, m):
    return y[1], _acc(y, u[0], q, m)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _readout(y, u, q, m, which):
    if which == 1:
        return y[1]
    if which == 2:
        return _acc(y, u[0], q, m)
    return y[0]


MODEL = family(
    "linear",
    PARAM_NAMES,
    states=("x", "v"),
    inputs=("force",),
    outputs=("displacement", "velocity", "acceleration"),
    readout=_readout,
    rhs=_rhs,
)
simulate = MODEL.simulate
cost = MODEL.cost
