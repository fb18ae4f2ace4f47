"""Base-excited valve models of section 8: input the base acceleration ``y''``, output the relative
response acceleration ``u''``.

Linear (eq. 18), parameters ``[P1, P2, P3]``:

.. math:: \\ddot u + P_1 \\dot u + P_2 u = -P_3 \\ddot y .

Bouc-Wen (eqs. 19-21), parameters ``[P1, ..., P6]``:

.. math::

    \\ddot u + P_1 \\dot u + P_2 u + z = -P_3 \\ddot y, \\qquad
    \\dot z = P_4 \\dot u - (P_5 |\\dot u| z |z| + P_6 \\dot u z^2).

Eq. 21 as printed has :math:`P_5 |\\dot u| |z|`, without the sign of ``z``: that term then always
decreases ``z``, its limits are asymmetric and a positive velocity drives ``z`` to minus infinity in
finite time once it passes the lower one, which is not hysteresis. We read it as a typo (like the
one in eq. 10) and use the n = 2 form of eq. 11, :math:`\\alpha |v| z |z| + \\beta v z^2`, which the
P6 term already follows.

The output at sample ``i`` is the relative acceleration evaluated from the state and the input
there (``output_kind="acceleration"``, the default), or the relative displacement or velocity.
"""

import numpy as np
from numba import njit

from pipeline.models._kernels import FASTMATH
from pipeline.models.base import family

LINEAR_PARAM_NAMES = ("P1", "P2", "P3")
BOUCWEN_PARAM_NAMES = ("P1", "P2", "P3", "P4", "P5", "P6")
#: readouts, relative motion: ``which`` 0, 1, 2
OUTPUTS = ("acceleration", "displacement", "velocity")


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _linear_acc(y, f, q, m):
    return -q[2, m] * f - q[0, m] * y[1] - q[1, m] * y[0]


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _linear_rhs(y, u, q, m):
    return y[1], _linear_acc(y, u[0], q, m)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _linear_readout(y, u, q, m, which):
    if which == 1:
        return y[0]
    if which == 2:
        return y[1]
    return _linear_acc(y, u[0], q, m)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _boucwen_acc(y, f, q, m):
    return -q[2, m] * f - q[0, m] * y[1] - q[1, m] * y[0] - y[2]


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _boucwen_rhs(y, u, q, m):
    du = y[1]
    z = y[2]
    return (
        du,
        _boucwen_acc(y, u[0], q, m),
        q[3, m] * du - (q[4, m] * abs(du) * z * abs(z) + q[5, m] * du * z * z),
    )


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _boucwen_readout(y, u, q, m, which):
    if which == 1:
        return y[0]
    if which == 2:
        return y[1]
    if which == 3:
        return y[2]
    return _boucwen_acc(y, u[0], q, m)


LINEAR = family(
    "valve_linear",
    LINEAR_PARAM_NAMES,
    states=("u", "u_dot"),
    inputs=("base_acceleration",),
    outputs=OUTPUTS,
    readout=_linear_readout,
    rhs=_linear_rhs,
)
BOUCWEN = family(
    "valve_boucwen",
    BOUCWEN_PARAM_NAMES,
    states=("u", "u_dot", "z"),
    inputs=("base_acceleration",),
    outputs=OUTPUTS,
    readout=_boucwen_readout,
    rhs=_boucwen_rhs,
)
MODELS = (LINEAR, BOUCWEN)
#: the same family with the hysteretic force z as a fourth readout (not registered: z is not a
#: measured kind), for the loops of Fig. 17
_LOOPS = family(
    "valve_boucwen_loops",
    BOUCWEN_PARAM_NAMES,
    states=("u", "u_dot", "z"),
    inputs=("base_acceleration",),
    outputs=(*OUTPUTS, "z"),
    readout=_boucwen_readout,
    rhs=_boucwen_rhs,
)


def boucwen_loops(
    params: np.ndarray, u: np.ndarray, dt: float, *, substeps: int = 1, hold: str = "zoh"
) -> tuple[np.ndarray, np.ndarray]:
    """The relative displacement ``u`` and hysteretic force ``z`` of eqs. 19-21 (Fig. 17's loops),
    by the same integrator as :data:`BOUCWEN`."""
    return (
        _LOOPS.simulate(params, u, dt, substeps=substeps, hold=hold, output_kind="displacement"),
        _LOOPS.simulate(params, u, dt, substeps=substeps, hold=hold, output_kind="z"),
    )
