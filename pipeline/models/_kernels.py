"""Numba kernel settings and the hand-written Bouc-Wen kernels: plain loops writing into
preallocated arrays, no validation.

Every model integrates through the one population kernel of :mod:`pipeline.models.integrate`; the
paper's model (:mod:`pipeline.models.boucwen`) gives it the folded RK4 step :func:`bw_rk4_stages`
defined here. The three hand-written kernels below hold the input over each sample and integrate
that same step: they are the references the integrator is tested against bit for bit
(``tests/test_models.py``) and the speed it is benchmarked against (:mod:`pipeline.bench`).

``FASTMATH`` deliberately omits ``nnan`` and ``ninf``: with them LLVM may delete the finiteness
guards that turn a diverging member into ``+inf`` (a trap met while planning).

Vector width. The population kernels loop over members innermost so LLVM vectorises that loop. On
an AVX-512 CPU LLVM still emits 256-bit (ymm) code, because its tuning for those CPUs sets the
``prefer-256-bit`` feature. Measured on the project's machine (2-core Xeon with AVX-512, 32
members, N = 2500), the fused cost kernel ran at 2.3 ns per member-step with ymm and 1.6 ns with
zmm, and 1.4 ns after the rewrite of the right-hand side below (against 22 ns for the scalar
kernel). So, on import, this module asks numba for the host's features minus
``prefer-256-bit``. That is a process-wide numba setting and takes effect only if no numba function
has been defined yet in the process (numba fixes its target machine when the first ``@njit`` is
created); it is skipped when ``NUMBA_CPU_NAME`` or ``NUMBA_CPU_FEATURES`` is set, when the CPU has
no AVX-512, or when ``PIPELINE_WIDE_VECTORS=0``. :data:`WIDE_VECTORS` tells whether it applied. The
numba cache keys on the features, so code cached under other settings is not reused by mistake.
Results do not depend on the width beyond the last bits.

Populations should be padded to a multiple of :data:`LANES` members: the vector loop leaves the
remainder (up to 7 members with zmm) to a scalar loop, and 30 members unpadded ran 2.4 times
slower per member-step than the same 30 padded to 32.
"""

import os

import numpy as np
from numba.core import config as _numba_config
from numba.core.registry import cpu_target as _cpu_target


def _prefer_wide_vectors() -> bool:
    """Drop LLVM's ``prefer-256-bit`` tuning on AVX-512 hosts; True when it took effect."""
    if os.environ.get("PIPELINE_WIDE_VECTORS", "1").strip() == "0":
        return False
    if _numba_config.CPU_NAME is not None or _numba_config.CPU_FEATURES is not None:
        return False  # the user chose the target; respect it
    try:  # numba internals: if they move in a later release, fall back to numba's default
        if "_toplevel_target_context" in vars(_cpu_target):
            return False  # numba's target machine exists already: too late to change it
        from numba.core.codegen import get_host_cpu_features

        features = get_host_cpu_features()  # honours NUMBA_ENABLE_AVX=0
    except (ImportError, AttributeError, TypeError):
        return False
    if "+avx512f" not in features.split(","):
        return False
    _numba_config.CPU_FEATURES = features + ",-prefer-256-bit"
    return True


#: whether this process's numba code was built with 512-bit vectors preferred (see module docstring)
WIDE_VECTORS = _prefer_wide_vectors()

from numba import njit  # noqa: E402  (after the target features are settled)

FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}
#: a state larger than this is taken as divergence; far above any physical response here
DIVERGED = 1e100
#: how many samples the fused cost kernel integrates between divergence checks
CHECK_EVERY = 32
#: pad populations to a multiple of this many members (doubles in a zmm register; two ymm)
LANES = 8


@njit(inline="always", fastmath=FASTMATH)
def bw_rk4_stages(x, v, z, f0, fm, f1, h, hhm, hm, h6m, c, alpha, beta, a):
    # One RK4 step of eq. 11 with 1/m folded into the stage weights (hhm = h/(2m), hm = h/m,
    # h6m = h/(6m)), so the stages carry the force balance g = m v' and skip four multiplies; the
    # force at the start, middle and end of the step (f0, fm, f1: one value for a held input).
    # 77 flops as written (abs not counted): 4 x 11 in the right-hand sides, 12 in the stage
    # arguments, 21 in the final combination; pipeline.bench uses this count.
    hh = 0.5 * h
    h6 = h / 6.0
    g1 = f0 - c * v - z
    dz1 = v * (a - beta * (z * z)) - alpha * (z * abs(v * z))
    v2 = v + hhm * g1
    z2 = z + hh * dz1
    g2 = fm - c * v2 - z2
    dz2 = v2 * (a - beta * (z2 * z2)) - alpha * (z2 * abs(v2 * z2))
    v3 = v + hhm * g2
    z3 = z + hh * dz2
    g3 = fm - c * v3 - z3
    dz3 = v3 * (a - beta * (z3 * z3)) - alpha * (z3 * abs(v3 * z3))
    v4 = v + hm * g3
    z4 = z + h * dz3
    g4 = f1 - c * v4 - z4
    dz4 = v4 * (a - beta * (z4 * z4)) - alpha * (z4 * abs(v4 * z4))
    x = x + h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v = v + h6m * (g1 + 2.0 * g2 + 2.0 * g3 + g4)
    z = z + h6 * (dz1 + 2.0 * dz2 + 2.0 * dz3 + dz4)
    return x, v, z


@njit(inline="always", fastmath=FASTMATH)
def _bw_rk4_folded(x, v, z, f, h, hhm, hm, h6m, c, alpha, beta, a):
    # the input held over the step (the hand-written kernels below)
    return bw_rk4_stages(x, v, z, f, f, f, h, hhm, hm, h6m, c, alpha, beta, a)


@njit(cache=True, fastmath=FASTMATH)
def boucwen_simulate_scalar(p, u, dt, substeps, out):
    """One member, time loop only: the reference for the population kernels. ``out`` is (N,)."""
    minv = 1.0 / p[0]
    c, alpha, beta, a = p[1], p[2], p[3], p[4]
    h = dt / substeps
    hhm = (0.5 * h) * minv
    hm = h * minv
    h6m = (h / 6.0) * minv
    x = 0.0
    v = 0.0
    z = 0.0
    out[0] = 0.0
    for i in range(u.shape[0] - 1):
        f = u[i]
        for _ in range(substeps):
            x, v, z = _bw_rk4_folded(x, v, z, f, h, hhm, hm, h6m, c, alpha, beta, a)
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
    hhm = (0.5 * h) * minv
    hm = h * minv
    h6m = (h / 6.0) * minv
    x = np.zeros(n_members)
    v = np.zeros(n_members)
    z = np.zeros(n_members)
    out[0, :] = 0.0
    for i in range(u.shape[0] - 1):
        f = u[i]
        for _ in range(substeps):
            for s in range(n_members):
                x[s], v[s], z[s] = _bw_rk4_folded(
                    x[s], v[s], z[s], f, h, hhm[s], hm[s], h6m[s], c[s], alpha[s], beta[s], a[s]
                )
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
    hhm = (0.5 * h) * minv
    hm = h * minv
    h6m = (h / 6.0) * minv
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
                x[s], v[s], z[s] = _bw_rk4_folded(
                    x[s], v[s], z[s], f, h, hhm[s], hm[s], h6m[s], c[s], alpha[s], beta[s], a[s]
                )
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
