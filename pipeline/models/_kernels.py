"""Numba kernels: plain loops writing into preallocated arrays, no validation.

The Python wrappers in :mod:`pipeline.models` validate and allocate. Every kernel here integrates
with classical fourth-order Runge-Kutta, the input held constant over each sample interval
(zero-order hold), which is also how the data are generated, so model and data share one input hold.

``FASTMATH`` deliberately omits ``nnan`` and ``ninf``: with them LLVM may delete the finiteness
guards that turn a diverging member into ``+inf`` (a trap met while planning).
"""

import numpy as np
from numba import njit

FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}
#: a state larger than this is taken as divergence; far above any physical response here
DIVERGED = 1e100
#: how many samples the fused cost kernel integrates between divergence checks
CHECK_EVERY = 32


@njit(inline="always", fastmath=FASTMATH)
def _bw_rhs(v, z, f, minv, c, alpha, beta, a):
    # eq. 11: x' = v, v' = (f - c v - z)/m, z' = -alpha |v| z |z| - beta v z^2 + A v
    dv = (f - c * v - z) * minv
    dz = -alpha * abs(v) * z * abs(z) - beta * v * z * z + a * v
    return dv, dz


@njit(inline="always", fastmath=FASTMATH)
def _bw_rk4(x, v, z, f, h, minv, c, alpha, beta, a):
    hh = 0.5 * h
    dv1, dz1 = _bw_rhs(v, z, f, minv, c, alpha, beta, a)
    v2 = v + hh * dv1
    dv2, dz2 = _bw_rhs(v2, z + hh * dz1, f, minv, c, alpha, beta, a)
    v3 = v + hh * dv2
    dv3, dz3 = _bw_rhs(v3, z + hh * dz2, f, minv, c, alpha, beta, a)
    v4 = v + h * dv3
    dv4, dz4 = _bw_rhs(v4, z + h * dz3, f, minv, c, alpha, beta, a)
    h6 = h / 6.0
    x = x + h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v = v + h6 * (dv1 + 2.0 * dv2 + 2.0 * dv3 + dv4)
    z = z + h6 * (dz1 + 2.0 * dz2 + 2.0 * dz3 + dz4)
    return x, v, z


@njit(cache=True, fastmath=FASTMATH)
def boucwen_simulate_scalar(p, u, dt, substeps, out):
    """One member, time loop only: the reference for the population kernels. ``out`` is (N,)."""
    minv = 1.0 / p[0]
    c, alpha, beta, a = p[1], p[2], p[3], p[4]
    h = dt / substeps
    x = 0.0
    v = 0.0
    z = 0.0
    out[0] = 0.0
    for i in range(u.shape[0] - 1):
        f = u[i]
        for _ in range(substeps):
            x, v, z = _bw_rk4(x, v, z, f, h, minv, c, alpha, beta, a)
        out[i + 1] = x


@njit(cache=True, fastmath=FASTMATH)
def boucwen_simulate_population(pt, u, dt, substeps, out):
    """Members inside, time outside so the member loop vectorises.

    ``pt`` is (5, S), parameters as rows (structure of arrays); ``out`` is (N, S).
    """
    n_members = pt.shape[1]
    minv = 1.0 / pt[0]
    c, alpha, beta, a = pt[1], pt[2], pt[3], pt[4]
    h = dt / substeps
    x = np.zeros(n_members)
    v = np.zeros(n_members)
    z = np.zeros(n_members)
    out[0, :] = 0.0
    for i in range(u.shape[0] - 1):
        f = u[i]
        for _ in range(substeps):
            for s in range(n_members):
                x[s], v[s], z[s] = _bw_rk4(x[s], v[s], z[s], f, h, minv[s], c[s], alpha[s], beta[s], a[s])
        for s in range(n_members):
            out[i + 1, s] = x[s]


@njit(cache=True, fastmath=FASTMATH)
def boucwen_sse_population(pt, u, ref, dt, substeps, sse):
    """Fused hot path: sum of squared errors per member, no trajectory stored.

    A member whose state leaves ``[-DIVERGED, DIVERGED]`` (or turns NaN) is frozen at zero and its
    ``sse`` set to ``+inf``; once every member has diverged the loop stops.
    """
    n_members = pt.shape[1]
    n_samples = u.shape[0]
    minv = 1.0 / pt[0]
    c, alpha, beta, a = pt[1], pt[2], pt[3], pt[4]
    h = dt / substeps
    x = np.zeros(n_members)
    v = np.zeros(n_members)
    z = np.zeros(n_members)
    dead = np.zeros(n_members, dtype=np.bool_)
    for s in range(n_members):
        sse[s] = ref[0] * ref[0]
    for i in range(n_samples - 1):
        f = u[i]
        r = ref[i + 1]
        for _ in range(substeps):
            for s in range(n_members):
                x[s], v[s], z[s] = _bw_rk4(x[s], v[s], z[s], f, h, minv[s], c[s], alpha[s], beta[s], a[s])
        for s in range(n_members):
            e = r - x[s]
            sse[s] += e * e
        if i % CHECK_EVERY == 0 or i == n_samples - 2:
            n_alive = 0
            for s in range(n_members):
                # written so that NaN fails the test: NaN compares false
                ok = abs(x[s]) < DIVERGED and abs(v[s]) < DIVERGED and abs(z[s]) < DIVERGED
                if ok and not dead[s]:
                    n_alive += 1
                else:
                    dead[s] = True
                    x[s] = 0.0
                    v[s] = 0.0
                    z[s] = 0.0
            if n_alive == 0:
                break
    for s in range(n_members):
        if dead[s] or not (sse[s] < np.inf):
            sse[s] = np.inf


@njit(fastmath=FASTMATH)
def generic_simulate(rhs, readout, n_states, params, u, dt, substeps, out):
    """Any model given by ``rhs(y, p, f, dy)`` and ``readout(y, p, f) -> float``; member-outer loop.

    ``params`` is (S, P) and ``out`` is (S, N); after a divergence the rest of the row is ``+inf``.
    Slower than the specialised Bouc-Wen kernels but lets one integrator serve every model and effect.
    """
    h = dt / substeps
    hh = 0.5 * h
    h6 = h / 6.0
    n_samples = u.shape[0]
    y = np.empty(n_states)
    yt = np.empty(n_states)
    k1 = np.empty(n_states)
    k2 = np.empty(n_states)
    k3 = np.empty(n_states)
    k4 = np.empty(n_states)
    for s in range(params.shape[0]):
        p = params[s]
        y[:] = 0.0
        for i in range(n_samples):
            out[s, i] = readout(y, p, u[i])
            if i == n_samples - 1:
                break
            f = u[i]
            for _ in range(substeps):
                rhs(y, p, f, k1)
                for j in range(n_states):
                    yt[j] = y[j] + hh * k1[j]
                rhs(yt, p, f, k2)
                for j in range(n_states):
                    yt[j] = y[j] + hh * k2[j]
                rhs(yt, p, f, k3)
                for j in range(n_states):
                    yt[j] = y[j] + h * k3[j]
                rhs(yt, p, f, k4)
                for j in range(n_states):
                    y[j] += h6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            ok = True
            for j in range(n_states):
                if not abs(y[j]) < DIVERGED:
                    ok = False
            if not ok:
                out[s, i + 1 :] = np.inf
                break
