"""The Bouc-Wen-Baber-Noori model: Bouc-Wen hysteresis with strength and stiffness degradation and
pinching, displacement in, force out (Baber & Noori 1985; in the form of Foliente 1995).

.. math::

    F = \\alpha k x + (1 - \\alpha) k z, \\qquad
    \\dot z = \\frac{h(z)}{\\eta} \\left[A \\dot x - \\nu \\left(\\beta |\\dot x| |z|^{n-1} z
              + \\gamma \\dot x |z|^n\\right)\\right], \\qquad \\dot \\varepsilon = z \\dot x,

degradation with the dissipated energy ``epsilon`` (per unit ``(1 - alpha) k``, in units of
displacement squared): ``A = A0 - dA eps`` (stiffness and strength), ``nu = 1 + dnu eps``
(strength), ``eta = 1 + deta eps`` (stiffness); pinching

.. math::

    h(z) = 1 - \\zeta_1 \\exp\\left(-\\frac{(z\\,\\mathrm{sgn}(\\dot x) - q z_u)^2}{\\zeta_2^2}\\right),
    \\quad z_u = \\left(\\frac{A}{\\nu (\\beta + \\gamma)}\\right)^{1/n},
    \\quad \\zeta_1 = \\zeta_s (1 - e^{-p \\varepsilon}),
    \\quad \\zeta_2 = (\\psi + \\delta_\\psi \\varepsilon)(\\lambda + \\zeta_1).

Parameters ``[k, alpha, A0, beta, gamma, n, dA, dnu, deta, zeta_s, p, q, psi, dpsi, lam]``, states
``z`` and ``eps`` from zero. ``A0`` and the scale of ``z`` are redundant with ``k``; the default box
fixes ``A0 = 1``, so ``z`` is a displacement and ``z_u`` the ultimate one. With ``dA = dnu = deta =
0`` and ``zeta_s = 0`` it is the plain Bouc-Wen spring ``alpha k x + (1 - alpha) k z``.

Rate-independent: every rate is proportional to ``x'``, so the response depends on the
displacement path only. A quasi-static test with no time base is a record whose ``time`` counts
load steps (``fs = 1``): with the linear hold the motion between two steps is the straight line
(:mod:`pipeline.models.inputs`), the velocity its slope, and RK4 integrates along the measured path
(``data.substeps`` refine it where one step crosses a large part of a loop). ``pow`` and ``exp``
are :func:`pipeline.models._kernels.pow_pos` and :func:`~pipeline.models._kernels.exp_any`, which
vectorise; a degraded ``A <= 0`` makes ``z_u`` NaN, a divergence.
"""

from numba import njit

from pipeline.models._kernels import FASTMATH, exp_any, pow_pos
from pipeline.models.base import family

PARAM_NAMES = (
    "k",
    "alpha",
    "A0",
    "beta",
    "gamma",
    "n",
    "dA",
    "dnu",
    "deta",
    "zeta_s",
    "p",
    "q",
    "psi",
    "dpsi",
    "lam",
)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _rhs(y, u, q, m):
    z = y[0]
    eps = y[1]
    v = u[1]
    beta = q[3, m]
    gamma = q[4, m]
    n = q[5, m]
    a = q[2, m] - q[6, m] * eps
    nu = 1.0 + q[7, m] * eps
    eta = 1.0 + q[8, m] * eps
    az = abs(z)
    pw = pow_pos(az if az > 0.0 else 1.0, n - 1.0)  # 0 at z = 0 for every n; a select, not a branch
    zpw = z * pw
    azn = az * pw
    zu = pow_pos(a / (nu * (beta + gamma)), 1.0 / n)
    zeta1 = q[9, m] * (1.0 - exp_any(-q[10, m] * eps))
    zeta2 = (q[12, m] + q[13, m] * eps) * (q[14, m] + zeta1)
    sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    d = z * sgn - q[11, m] * zu
    h = 1.0 - zeta1 * exp_any(-(d * d) / (zeta2 * zeta2))
    dz = h / eta * (a * v - nu * (beta * abs(v) * zpw + gamma * v * azn))
    return dz, z * v


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _readout(y, u, q, m, which):
    k = q[0, m]
    alpha = q[1, m]
    return alpha * k * u[0] + (1.0 - alpha) * k * y[0]


MODEL = family(
    "bwbn",
    PARAM_NAMES,
    states=("z", "eps"),
    inputs=("displacement",),
    outputs=("force",),
    channels=("displacement", "velocity"),
    readout=_readout,
    rhs=_rhs,
    rate_independent=True,
)
simulate = MODEL.simulate
cost = MODEL.cost
