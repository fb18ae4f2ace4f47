"""A motion-driven Bouc-Wen damper: displacement or velocity in, force out.

.. math::

    F = c_0 \\dot x + k_0 (x - x_0) + \\alpha z, \\qquad
    \\dot z = A \\dot x - \\gamma |\\dot x| z |z|^{n-1} - \\beta \\dot x |z|^n ,

Wen's hysteretic variable with a free exponent ``n``, written with the names of Spencer et al.
(1997) (``gamma`` on the ``|x'|`` term, ``beta`` on the ``x'`` term: :mod:`pipeline.models.spencer_damper`
uses the same). Parameters ``[c0, k0, x0, alpha, A, beta, gamma, n]``; ``z(0) = 0``. ``A`` and ``alpha``
are redundant (``z -> s z`` maps ``(alpha, A, beta, gamma)`` to ``(alpha / s, s A, beta / s^n,
gamma / s^n)`` with the same force), so the default box fixes ``A = 1``: ``z`` is then a
displacement, ``(1 / (beta + gamma))^(1/n)`` its bound (a yield displacement) and ``alpha`` a
stiffness. The hysteresis is bounded for ``beta + gamma > 0``, ``gamma >= |beta|``.

The record gives the displacement or the velocity; the other is derived consistently with the
input hold (:mod:`pipeline.models.inputs`: a velocity from differences or the band-limited
derivative, a displacement by detrended integration, whose arbitrary origin ``x0`` absorbs). A
dataset that carries both (a ``velocity`` channel beside a displacement input) is read as given.
The force is rate-dependent only through ``c0``; the rest is rate-independent.

``|z|^(n-1)`` is :func:`pipeline.models._kernels.pow_pos`, so the kernel vectorises.
"""

from numba import njit

from pipeline.models._kernels import FASTMATH, pow_pos
from pipeline.models.base import family

PARAM_NAMES = ("c0", "k0", "x0", "alpha", "A", "beta", "gamma", "n")


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def wen_rate(z, v, a, beta, gamma, n):
    """``dz/dt = A v - gamma |v| z |z|^(n-1) - beta v |z|^n``; both terms zero at ``z = 0`` for
    every ``n`` (their limit for ``n > 0``; guards ``0^(n-1) = inf`` for ``n < 1``)."""
    az = abs(z)
    pw = pow_pos(az if az > 0.0 else 1.0, n - 1.0)  # a select, not a branch: the loop vectorises
    return a * v - gamma * abs(v) * (z * pw) - beta * v * (az * pw)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _rhs(y, u, q, m):
    return (wen_rate(y[0], u[1], q[4, m], q[5, m], q[6, m], q[7, m]),)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _readout(y, u, q, m, which):
    return q[0, m] * u[1] + q[1, m] * (u[0] - q[2, m]) + q[3, m] * y[0]


MODEL = family(
    "boucwen_damper",
    PARAM_NAMES,
    states=("z",),
    inputs=("displacement", "velocity"),
    outputs=("force",),
    channels=("displacement", "velocity"),
    readout=_readout,
    rhs=_rhs,
)
simulate = MODEL.simulate
cost = MODEL.cost
