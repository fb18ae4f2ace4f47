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

from llvmlite import ir  # noqa: E402
from numba import njit, types  # noqa: E402  (after the target features are settled)
from numba.extending import intrinsic  # noqa: E402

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


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def delay_columns(out, shift, hold_first):
    """A read-out delay in place: ``out[i, m] <- out(i - shift[m], m)``, ``out (N, S)``, by linear
    interpolation between samples (the ``sensor_delay`` effect, ``shift = tau / dt``). Before the
    start the value is 0 (a force-driven oscillator at rest before its input starts) or, with
    ``hold_first``, the first sample (a damper's force at rest need not be 0); past the end the
    last sample is held (a negative delay)."""
    n, n_members = out.shape
    buf = np.empty(n)
    for m in range(n_members):
        d = shift[m]
        if d == 0.0:
            continue
        for i in range(n):
            buf[i] = out[i, m]
        before = buf[0] if hold_first else 0.0
        for i in range(n):
            pos = i - d
            if pos < 0.0:
                out[i, m] = before
            elif pos >= n - 1:
                out[i, m] = buf[n - 1]
            else:
                j = int(pos)
                a = pos - j
                out[i, m] = (1.0 - a) * buf[j] + a * buf[j + 1]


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


# --------------------------------------------------------------------------------------------------
# pow, log and exp that vectorise
#
# numba compiles ``x ** y``, ``np.log`` and ``np.exp`` to calls into the C library, one member at a
# time: a family with a free Bouc-Wen exponent then runs scalar (measured, loaded machine: 13 ns per
# pow call, and about 75 ns per member-step for boucwen_general against 1.3 ns for linear). These
# are plain arithmetic on the bits of the double (range reduction by the exponent, polynomials on the
# rest), which LLVM vectorises like any other loop body: 2 ns per pow. Accuracy, measured against
# the C library over 1e-200 .. 1e200: relative error below 2e-13 where |y log x| reaches 700, near
# 1e-14 for the values of Bouc-Wen states; far below RK4's.


@intrinsic
def _bits(typingctx, x):
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _from_bits(typingctx, b):
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.4426950408889634
_SQRT2 = 1.4142135623730951


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def log_pos(x):
    """``log(x)`` for a finite ``x > 0`` (other values give a meaningless finite number: guard them)."""
    b = _bits(x)
    e = ((b >> 52) & 0x7FF) - 1023
    m = _from_bits((b & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000)  # x = 2^e m, m in [1, 2)
    big = m > _SQRT2
    m = m * 0.5 if big else m
    e = e + 1 if big else e
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    # log m = 2 atanh(s) = 2 (s + s^3/3 + ...), |s| < 0.172: to s^23 the terms fall below 1e-17
    p = 1.0 / 23.0
    p = p * s2 + 1.0 / 21.0
    p = p * s2 + 1.0 / 19.0
    p = p * s2 + 1.0 / 17.0
    p = p * s2 + 1.0 / 15.0
    p = p * s2 + 1.0 / 13.0
    p = p * s2 + 1.0 / 11.0
    p = p * s2 + 1.0 / 9.0
    p = p * s2 + 1.0 / 7.0
    p = p * s2 + 1.0 / 5.0
    p = p * s2 + 1.0 / 3.0
    p = p * s2 + 1.0
    fe = float(e)
    return fe * _LN2_HI + (2.0 * s * p + fe * _LN2_LO)


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def exp_any(x):
    """``exp(x)``: ``inf`` above 709, ``0`` below -708, NaN for NaN. Branch-free (selects only), so
    that a loop calling it vectorises."""
    # clamped (and NaN replaced) so that the integer conversion below stays in range; selects, and
    # no floor() call, which would stop the vectoriser in a kernel's loop
    xc = 709.0 if x > 709.0 else x
    xc = -708.0 if xc < -708.0 else xc
    xc = xc if xc == xc else 0.0
    # the nearest integer: the sum is positive, so the cast floors it (np.int64, not int(): numba
    # lowers int() with a switch that stops the vectoriser)
    ki = np.int64(xc * _INV_LN2 + 1024.5) - 1024
    k = float(ki)
    r = (xc - k * _LN2_HI) - k * _LN2_LO
    # exp(r), |r| <= ln(2) / 2, Taylor to r^14: the remainder is below 4e-18
    p = 1.0 / 87178291200.0
    p = p * r + 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    p = p * r + 1.0
    p = p * r + 1.0
    v = p * _from_bits((ki + 1023) << 52)
    v = np.inf if x > 709.0 else v
    v = 0.0 if x < -708.0 else v
    return v if x == x else x


@njit(inline="always", fastmath=FASTMATH, error_model="numpy")
def pow_pos(x, y):
    """``x ** y`` for ``x > 0``; NaN for ``x <= 0`` or NaN (so a diverging state stays caught),
    and the limits at ``x = inf``. Branch-free, like :func:`exp_any`."""
    v = exp_any(y * log_pos(x))
    v = v if x < np.inf else (np.inf if y > 0.0 else (0.0 if y < 0.0 else 1.0))
    return v if x > 0.0 else np.nan
