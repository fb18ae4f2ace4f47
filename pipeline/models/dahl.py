"""A dynamic friction damper, the Dahl model with viscous damping: displacement or velocity in,
force out (the model the Labcontrol test log fits to its MR damper).

.. math::

    F = K_x \\dot x + K_w w + k_0 x + F_0, \\qquad \\dot w = \\rho (\\dot x - |\\dot x| w),

parameters ``[Kx, Kw, rho, k0, F0]``, ``w(0) = 0``. ``w`` is the Dahl friction state, bounded by
``|w| <= 1`` (it relaxes to ``sign(x')`` over a travel of about ``1 / rho``), so ``Kw`` is the
friction force and ``Kx`` the viscous coefficient; ``k0`` (a gas spring) and ``F0`` (a force
offset) are fixed at zero in the default box. The friction part is rate-independent.

RK4 is stable for ``rho |x'| h`` below about 2.8 (``h`` the RK4 step): a sharp friction law on a
fast stroke needs ``data.substeps``. The velocity or displacement the record lacks is derived as in
:mod:`pipeline.models.inputs`. Vectorises: about 1-2 ns per member-step.
"""

from numba import njit

from pipeline.models._kernels import FASTMATH
from pipeline.models.base import family

PARAM_NAMES = ("Kx", "Kw", "rho", "k0", "F0")


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _rhs(y, u, q, m):
    v = u[1]
    return (q[2, m] * (v - abs(v) * y[0]),)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _readout(y, u, q, m, which):
    return q[0, m] * u[1] + q[1, m] * y[0] + q[3, m] * u[0] + q[4, m]


MODEL = family(
    "dahl",
    PARAM_NAMES,
    states=("w",),
    inputs=("displacement", "velocity"),
    outputs=("force",),
    channels=("displacement", "velocity"),
    readout=_readout,
    rhs=_rhs,
)
simulate = MODEL.simulate
cost = MODEL.cost
