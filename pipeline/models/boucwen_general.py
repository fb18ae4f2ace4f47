"""A force-driven general Bouc-Wen oscillator: Wen's form with a free exponent ``n``, an optional
linear spring and a cubic stiffness.

.. math::

    m \\ddot x + c \\dot x + k x + k_3 x^3 + z = f, \\qquad
    \\dot z = A \\dot x - \\alpha |\\dot x| |z|^{n-1} z - \\beta \\dot x |z|^n ,

with parameters ``[m, c, k, k3, A, alpha, beta, n]``, zero initial conditions and the displacement
``x`` as output (or the velocity or the acceleration: ``output_kind``); classical RK4, ``substeps``
steps per sample, through :mod:`pipeline.models.integrate` (every input hold). The
``|z|^(n-1)`` is :func:`pipeline.models._kernels.pow_pos`, which vectorises (the C library's ``pow``
does not: 75 ns per member-step with it, measured on the loaded 2-core machine).

Special cases:

- ``k = k3 = 0, n = 2`` is the paper's eq. 11 (:mod:`pipeline.models.boucwen`),
  ``z' = -alpha |v| z |z| - beta v z^2 + A v``; parameters ``[m, c, 0, 0, A, alpha, beta, 2]``.
- The Bouc-Wen benchmark of Noël & Schoukens (2016),
  ``m y'' + c y' + k y + z = u``, ``z' = a y' - b (gamma |y'| |z|^(nu-1) z + delta y' |z|^nu)``,
  is ``[m, c, k, 0, a, b gamma, b delta, nu]`` (:func:`from_benchmark`).

``n <= 0`` has no physical meaning; at ``z = 0`` both hysteretic terms are taken as zero for every
``n`` (their limit for ``n > 0``), so that ``|z|^(n-1)`` with ``n < 1`` never makes a NaN at the origin,
where every simulation starts.
"""

import numpy as np
from numba import njit

from pipeline.models._kernels import FASTMATH, pow_pos
from pipeline.models.base import family

PARAM_NAMES = ("m", "c", "k", "k3", "A", "alpha", "beta", "n")
#: the paper's reference system (section 6.1) in this model's parameter order
PAPER_REFERENCE = np.array([1.0, 20.0, 0.0, 0.0, 6680.0, 1.5, -1.5, 2.0])


def from_benchmark(
    m: float, c: float, k: float, alpha: float, beta: float, gamma: float, delta: float, nu: float
) -> np.ndarray:
    """Parameters of this model from the Bouc-Wen benchmark's (Noël & Schoukens 2016).

    The benchmark writes ``z' = alpha y' - beta (gamma |y'| |z|^(nu-1) z + delta y' |z|^nu)``, so
    ``A = alpha``, ``alpha_ours = beta gamma``, ``beta_ours = beta delta``, ``n = nu``, ``k3 = 0``.

    Parameters
    ----------
    m, c, k : mass, viscous damping and linear stiffness (``m_L``, ``c_L``, ``k_L``).
    alpha, beta, gamma, delta, nu : the benchmark's Bouc-Wen parameters.

    Returns
    -------
    (8,) array ``[m, c, k, 0, alpha, beta gamma, beta delta, nu]``.
    """
    return np.array([m, c, k, 0.0, alpha, beta * gamma, beta * delta, nu], dtype=float)


#: the benchmark's nominal parameters: m 2 kg, c 10 N s/m, k 5e4 N/m, alpha 5e4 N/m, beta 1e3 1/m,
#: gamma 0.8, delta -1.1, nu 1
BENCHMARK_NOMINAL = from_benchmark(2.0, 10.0, 5.0e4, 5.0e4, 1.0e3, 0.8, -1.1, 1.0)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _acc(y, f, q, m):
    x = y[0]
    return (f - q[1, m] * y[1] - q[2, m] * x - q[3, m] * x * x * x - y[2]) / q[0, m]


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _rhs(y, u, q, m):
    v = y[1]
    z = y[2]
    az = abs(z)
    # |z|^(n-1) once; z |z|^(n-1) and |z| |z|^(n-1) = |z|^n follow by products, which for n = 2
    # are exactly eq. 11's z |z| and z^2. At z = 0 the power is taken of 1 instead, so both terms
    # are 0 for every n (their limit for n > 0), where 0^(n-1) would be inf for n < 1; a select,
    # not a branch, so that the member loop vectorises
    pw = pow_pos(az if az > 0.0 else 1.0, q[7, m] - 1.0)
    zpw = z * pw
    azn = az * pw
    return v, _acc(y, u[0], q, m), q[4, m] * v - q[5, m] * abs(v) * zpw - q[6, m] * v * azn


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def _readout(y, u, q, m, which):
    if which == 1:
        return y[1]
    if which == 2:
        return _acc(y, u[0], q, m)
    return y[0]


MODEL = family(
    "boucwen_general",
    PARAM_NAMES,
    states=("x", "v", "z"),
    inputs=("force",),
    outputs=("displacement", "velocity", "acceleration"),
    readout=_readout,
    rhs=_rhs,
)
simulate = MODEL.simulate
cost = MODEL.cost
