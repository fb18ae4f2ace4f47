"""The phenomenological MR damper model of Spencer, Dyke, Sain & Carlson (1997): displacement or
velocity in (and optionally the command voltage), force out.

.. math::

    F = c_1 \\dot y + k_1 (x - x_0), \\qquad
    \\dot y = \\frac{\\alpha z + c_0 \\dot x + k_0 (x - y)}{c_0 + c_1},

    \\dot z = -\\gamma |\\dot x - \\dot y| z |z|^{n-1} - \\beta (\\dot x - \\dot y) |z|^n
             + A (\\dot x - \\dot y),

with the voltage dependence :math:`\\alpha = \\alpha_a + \\alpha_b u`, :math:`c_0 = c_{0a} + c_{0b} u`,
:math:`c_1 = c_{1a} + c_{1b} u` on the filtered voltage :math:`\\dot u = -\\eta (u - v)` of the
command ``v`` (the current driver's first-order lag). Parameters ``[alpha_a, alpha_b, c0a, c0b,
c1a, c1b, k0, k1, x0, gamma, beta, A, n, eta]``; states ``y`` (the internal displacement),
``z``, ``u``, starting at rest: ``y(0) = x(0)`` (the inner spring ``k0`` relaxed), ``z(0) = 0``,
``u(0) = v(0)`` (the filter settled).

The command voltage is the record's extra input channel ``voltage`` (the dataset's attribute
``input_channels``); a record without it runs at ``v = 0``, where ``alpha_b``, ``c0b``, ``c1b`` and
``eta`` do nothing (the default box fixes them: free them with a voltage channel). The 1997 paper's
values (cm, N, s, V): ``c0a 21.0, c0b 3.50, k0 46.9, c1a 283, c1b 2.95, k1 5.00, x0 14.3, alpha_a
140, alpha_b 695, gamma 363, beta 363, A 301, n 2, eta 190`` (the reference values of
``conf/model/spencer_damper.yaml``). The velocity or displacement the record lacks is derived as in
:mod:`pipeline.models.inputs`.

The 1997 values are stiff for RK4 below about 2 kHz (``gamma |x' - y'| |z|`` near 3500 / s at
15 cm/s): give lower-rate records ``data.substeps``.
"""

from numba import njit

from pipeline.models._kernels import FASTMATH
from pipeline.models.base import family
from pipeline.models.boucwen_damper import wen_rate

PARAM_NAMES = (
    "alpha_a",
    "alpha_b",
    "c0a",
    "c0b",
    "c1a",
    "c1b",
    "k0",
    "k1",
    "x0",
    "gamma",
    "beta",
    "A",
    "n",
    "eta",
)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _inner_rate(y, u, q, m):
    # dy/dt from the state (y, z, filtered voltage) and the motion; c1 for the force
    uf = y[2]
    alpha = q[0, m] + q[1, m] * uf
    c0 = q[2, m] + q[3, m] * uf
    c1 = q[4, m] + q[5, m] * uf
    return (alpha * y[1] + c0 * u[1] + q[6, m] * (u[0] - y[0])) / (c0 + c1), c1


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _rhs(y, u, q, m):
    yd, _ = _inner_rate(y, u, q, m)
    dz = wen_rate(y[1], u[1] - yd, q[11, m], q[10, m], q[9, m], q[12, m])
    return yd, dz, -q[13, m] * (y[2] - u[2])


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _readout(y, u, q, m, which):
    yd, c1 = _inner_rate(y, u, q, m)
    return c1 * yd + q[7, m] * (u[0] - q[8, m])


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _init(u, q, m):
    return u[0], 0.0, u[2]


MODEL = family(
    "spencer_damper",
    PARAM_NAMES,
    states=("y", "z", "u"),
    inputs=("displacement", "velocity"),
    outputs=("force",),
    channels=("displacement", "velocity", "voltage"),
    optional={"voltage": 0.0},
    readout=_readout,
    rhs=_rhs,
    init=_init,
)
simulate = MODEL.simulate
cost = MODEL.cost
