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

The output at sample ``i`` is the acceleration evaluated from the state and the held input there.
"""

import numpy as np
from numba import njit

from pipeline.models._kernels import FASTMATH
from pipeline.models.base import generic_model

LINEAR_PARAM_NAMES = ("P1", "P2", "P3")
BOUCWEN_PARAM_NAMES = ("P1", "P2", "P3", "P4", "P5", "P6")


@njit(fastmath=FASTMATH)
def _linear_rhs(y, p, f, dy):
    dy[0] = y[1]
    dy[1] = -p[2] * f - p[0] * y[1] - p[1] * y[0]


@njit(fastmath=FASTMATH)
def _linear_acceleration(y, p, f):
    return -p[2] * f - p[0] * y[1] - p[1] * y[0]


@njit(fastmath=FASTMATH)
def _boucwen_rhs(y, p, f, dy):
    du = y[1]
    z = y[2]
    dy[0] = du
    dy[1] = -p[2] * f - p[0] * du - p[1] * y[0] - z
    dy[2] = p[3] * du - (p[4] * abs(du) * z * abs(z) + p[5] * du * z * z)


@njit(fastmath=FASTMATH)
def _boucwen_acceleration(y, p, f):
    return -p[2] * f - p[0] * y[1] - p[1] * y[0] - y[2]


LINEAR = generic_model(
    "valve_linear",
    LINEAR_PARAM_NAMES,
    2,
    _linear_rhs,
    _linear_acceleration,
    input_kind="base_acceleration",
    output_kind="acceleration",
)
BOUCWEN = generic_model(
    "valve_boucwen",
    BOUCWEN_PARAM_NAMES,
    3,
    _boucwen_rhs,
    _boucwen_acceleration,
    input_kind="base_acceleration",
    output_kind="acceleration",
)


@njit(fastmath=FASTMATH)
def _relative_displacement(y, p, f):
    return y[0]


@njit(fastmath=FASTMATH)
def _hysteretic_force(y, p, f):
    return y[2]


_BOUCWEN_U = generic_model(
    "valve_boucwen:u",
    BOUCWEN_PARAM_NAMES,
    3,
    _boucwen_rhs,
    _relative_displacement,
    input_kind="base_acceleration",
    output_kind="displacement",
)
_BOUCWEN_Z = generic_model(
    "valve_boucwen:z",
    BOUCWEN_PARAM_NAMES,
    3,
    _boucwen_rhs,
    _hysteretic_force,
    input_kind="base_acceleration",
    output_kind="force",
)


def boucwen_loops(
    params: np.ndarray, u: np.ndarray, dt: float, *, substeps: int = 1, hold: str = "zoh"
) -> tuple[np.ndarray, np.ndarray]:
    """The relative displacement ``u`` and hysteretic force ``z`` of eqs. 19-21 (Fig. 17's loops),
    by the same integrator as :data:`BOUCWEN`; not registered as models."""
    return (
        _BOUCWEN_U.simulate(params, u, dt, substeps=substeps, hold=hold),
        _BOUCWEN_Z.simulate(params, u, dt, substeps=substeps, hold=hold),
    )
