"""Force-driven linear oscillator ``m x'' + c x' + k x = f``; output the displacement ``x``.

Parameters ``[m, c, k]``; RK4 with a zero-order-hold input, zero initial conditions.
"""

from numba import njit

from pipeline.models._kernels import FASTMATH
from pipeline.models.base import generic_model

PARAM_NAMES = ("m", "c", "k")


@njit(fastmath=FASTMATH)
def _rhs(y, p, f, dy):
    dy[0] = y[1]
    dy[1] = (f - p[1] * y[1] - p[2] * y[0]) / p[0]


@njit(fastmath=FASTMATH)
def _displacement(y, p, f):
    return y[0]


MODEL = generic_model(
    "linear", PARAM_NAMES, 2, _rhs, _displacement, input_kind="force", output_kind="displacement"
)
simulate = MODEL.simulate
cost = MODEL.cost
