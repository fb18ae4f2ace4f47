"""Benchmarks of the Bouc-Wen kernels and the DE engine: ``python -m pipeline.bench [--quick]``.

Every figure is the median over ``--repeats`` rounds. Within a section all cases are timed round
robin, one after the other in each round, so a comparison is the median of per-round ratios: load
from other processes on a shared machine then hits both sides of a ratio alike. Nothing here
asserts a time; the numbers are for people.

A figure is "ns per member-step": wall time divided by members x RK4 steps (samples - 1).

Sections (``--only NAME ...``; add one by writing ``def section_x(ctx) -> None`` and listing it in
:data:`SECTIONS`):

- ``machine``: CPU, SIMD flags, the vector registers numba emits here, and the measured FMA peak.
- ``kernels``: scalar kernel, population kernel (fused cost and trajectories), a numpy-vectorised
  RK4, scipy ``odeint`` and ``solve_ivp``, against the bound from the flop count.
- ``compile``: numba compilation time of the kernels in a fresh process with an empty cache.
- ``de``: one full DE run (30 x 200 at N = 2500) against its cost-kernel time (the populations it
  evaluates replayed through the kernel alone), and against scipy's DE on the same kernel.
- ``inflight``: ns per member-step against the members in one kernel call (30 to 240): whether
  several runs' populations in one call (runs in lockstep) would pay.
- ``memory``: peak resident memory of this process and of its children.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from pipeline.de import differential_evolution
from pipeline.models import _kernels, boucwen, integrate
from pipeline.objective import summed_cost

#: flops of one RK4 step of eq. 11 as the kernel writes it (``_kernels._bw_rk4_folded``; a
#: multiply-add counts 2, abs 0): four right-hand sides of 11 (g = f - c v - z: 3;
#: v (A - beta z z) - alpha (z |v z|): 8), 12 in the stage arguments (v + (h/2m) g, z + (h/2) z'
#: three times), 21 in the final combination (7 per state)
FLOPS_RK4_STEP = 77
#: flops the fused cost adds per sample: e = r - x, sse += e * e
FLOPS_SSE = 3
#: the search box of section 6 (one order of magnitude either side of the reference)
LOWER = np.array([0.1, 2.0, 0.15, -15.0, 668.0])
UPPER = np.array([10.0, 200.0, 15.0, -0.15, 66800.0])
DT = 0.004


@dataclass
class Context:
    """What every section shares: settings and the test signals."""

    quick: bool
    repeats: int
    min_time: float
    n_samples: int
    rng: np.random.Generator
    u: np.ndarray = field(init=False)
    ref: np.ndarray = field(init=False)
    peak_gflops: float | None = None

    def __post_init__(self) -> None:
        f = self.rng.standard_normal(self.n_samples)
        self.u = f * (9.92 / np.sqrt(np.mean(f**2)))
        self.ref = boucwen.simulate(boucwen.REFERENCE, self.u, DT)

    def population(self, size: int) -> np.ndarray:
        """Members spread around the reference: healthy, so no member stops early."""
        return boucwen.REFERENCE * (1.0 + 0.2 * self.rng.uniform(-1.0, 1.0, (size, 5)))


@dataclass
class Case:
    """One thing to time: ``fn()`` does ``work`` member-steps."""

    name: str
    fn: Callable[[], object]
    work: float
    number: int = 1
    times: list[float] = field(default_factory=list)

    @property
    def ns(self) -> float:
        """Median nanoseconds per member-step."""
        return float(np.median(self.times)) / self.work * 1e9


def round_robin(cases: Sequence[Case], repeats: int, min_time: float) -> None:
    """Time every case ``repeats`` times, interleaved; each timing loops ``fn`` for ``min_time``."""
    for case in cases:
        case.fn()  # warm up (and compile)
        t0 = time.perf_counter()
        case.fn()
        once = max(time.perf_counter() - t0, 1e-7)
        case.number = max(1, int(np.ceil(min_time / once)))
    for _ in range(repeats):
        for case in cases:
            t0 = time.perf_counter()
            for _ in range(case.number):
                case.fn()
            case.times.append((time.perf_counter() - t0) / case.number)


def ratio(slow: Case, fast: Case) -> float:
    """Median over rounds of (slow per member-step) / (fast per member-step)."""
    r = (np.array(slow.times) / slow.work) / (np.array(fast.times) / fast.work)
    return float(np.median(r))


def spread(case: Case) -> str:
    ns = np.array(case.times) / case.work * 1e9
    return f"[{ns.min():.3g}-{ns.max():.3g}]"


def line(label: str, value: str, note: str = "") -> None:
    print(f"  {label:<64} {value:>11}  {note}".rstrip())


# -- machine -----------------------------------------------------------------------------------


def cpu_field(name: str) -> str:
    """The first /proc/cpuinfo entry ``name`` ("?" off Linux)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for row in fh:
                if row.startswith(name):
                    return row.split(":", 1)[1].strip()
    except OSError:
        pass
    return "?"


def cpu_flags() -> set[str]:
    """SIMD flags of the first CPU in /proc/cpuinfo (empty off Linux)."""
    flags = cpu_field("flags")
    return set() if flags == "?" else set(flags.split())


@njit(fastmath=_kernels.FASTMATH)
def _fma_peak(x, a, b, reps):
    # 16 dependent FMAs per element; consecutive elements are independent, so the out-of-order
    # core keeps both FMA pipes full. x stays in L1.
    for _ in range(reps):
        for s in range(x.shape[0]):
            t = x[s]
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            t = t * a + b
            x[s] = t


def vector_registers(asm: str) -> str:
    """Which packed-double width an assembly listing uses most, counting arithmetic only."""
    counts = {
        w: len(re.findall(rf"v(?:fn?m(?:add|sub)\w*|mul|add|sub)pd\s+[^\n]*%{w}mm", asm)) for w in "xyz"
    }
    return ", ".join(f"{w}mm {n}" for w, n in counts.items())


def section_machine(ctx: Context) -> None:
    flags = cpu_flags()
    simd = "avx512f" if "avx512f" in flags else "avx2" if "avx2" in flags else "sse2"
    lanes = {"avx512f": 8, "avx2": 4, "sse2": 2}[simd]
    mhz = cpu_field("cpu MHz")
    print(
        f"  CPU: {cpu_field('model name')}; {os.cpu_count()} logical cores; "
        f"Python {platform.python_version()}"
    )
    if hasattr(os, "getloadavg"):
        # other processes on a shared machine inflate every figure; say how busy it was
        print(f"  load average (1 min) at start: {os.getloadavg()[0]:.2f}")
    print(f"  SIMD flags: {' '.join(f for f in ('avx512f', 'avx2', 'fma', 'avx') if f in flags) or 'none'}")
    import numba

    print(
        f"  numba {numba.__version__}; 512-bit vectors preferred (pipeline.models._kernels.WIDE_VECTORS): "
        f"{_kernels.WIDE_VECTORS}"
    )
    # a fresh, uncached build of the fused cost kernel, to read the registers it uses
    probe = njit(fastmath=_kernels.FASTMATH)(_kernels.boucwen_sse_population.py_func)
    pt = np.ascontiguousarray(ctx.population(8).T)
    probe(pt, ctx.u[:16], ctx.ref[:16], DT, 1, np.empty(8))
    asm = next(iter(probe.inspect_asm().values()))
    print(f"  packed-double arithmetic in the fused cost kernel: {vector_registers(asm)}")

    x = np.ones(256)
    reps = 500 if ctx.quick else 2000
    _fma_peak(x, 0.999, 1e-3, 1)
    times = []
    for _ in range(max(ctx.repeats, 5)):
        x[:] = 1.0
        t0 = time.perf_counter()
        _fma_peak(x, 0.999, 1e-3, reps)
        times.append(time.perf_counter() - t0)
    ctx.peak_gflops = 2 * 16 * x.size * reps / float(np.median(times)) / 1e9
    asm = next(iter(_fma_peak.inspect_asm().values()))
    assumed = 2 * 2 * lanes * float(mhz) / 1e3 if mhz != "?" else float("nan")
    line(
        "FMA peak, one core, measured (numba FMA loop)",
        f"{ctx.peak_gflops:.1f} GFLOP/s",
        f"({vector_registers(asm)})",
    )
    line(
        f"FMA peak, assumed: 2 FMA units x {lanes} doubles x 2 x {mhz} MHz",
        f"{assumed:.1f} GFLOP/s",
        "(nominal clock from /proc/cpuinfo; turbo and AVX clocks differ)",
    )


# -- kernels -----------------------------------------------------------------------------------


def numpy_rk4_cost(pop: np.ndarray, u: np.ndarray, ref: np.ndarray, dt: float) -> np.ndarray:
    """Eq. 8 cost of a population by RK4 vectorised over members with numpy (time loop in Python)."""
    minv = 1.0 / pop[:, 0]
    c, alpha, beta, a = pop[:, 1], pop[:, 2], pop[:, 3], pop[:, 4]
    x = np.zeros(pop.shape[0])
    v = np.zeros_like(x)
    z = np.zeros_like(x)
    sse = np.full_like(x, ref[0] ** 2)

    def rhs(v, z, f):
        return (f - c * v - z) * minv, -alpha * np.abs(v) * z * np.abs(z) - beta * v * z * z + a * v

    hh, h6 = 0.5 * dt, dt / 6.0
    for i in range(u.size - 1):
        f = u[i]
        dv1, dz1 = rhs(v, z, f)
        v2, z2 = v + hh * dv1, z + hh * dz1
        dv2, dz2 = rhs(v2, z2, f)
        v3, z3 = v + hh * dv2, z + hh * dz2
        dv3, dz3 = rhs(v3, z3, f)
        v4, z4 = v + dt * dv3, z + dt * dz3
        dv4, dz4 = rhs(v4, z4, f)
        x = x + h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + h6 * (dv1 + 2.0 * dv2 + 2.0 * dv3 + dv4)
        z = z + h6 * (dz1 + 2.0 * dz2 + 2.0 * dz3 + dz4)
        sse += (ref[i + 1] - x) ** 2
    return 100.0 * sse / (u.size * np.var(ref))


def _bw_rhs_scipy(y: np.ndarray, p: np.ndarray, f: float) -> list[float]:
    m, c, alpha, beta, a = p
    _, v, z = y
    return [v, (f - c * v - z) / m, -alpha * abs(v) * z * abs(z) - beta * v * z * z + a * v]


def odeint_simulate(p: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One member by scipy ``odeint`` (LSODA), restarted every sample so the input is held."""
    from scipy.integrate import odeint

    def rhs(y, t, f):
        return _bw_rhs_scipy(y, p, f)

    y = np.zeros(3)
    out = np.zeros(u.size)
    for i in range(u.size - 1):
        y = odeint(rhs, y, [0.0, dt], args=(u[i],), rtol=1e-6, atol=1e-12)[-1]
        out[i + 1] = y[0]
    return out


def solve_ivp_simulate(p: np.ndarray, u: np.ndarray, dt: float, method: str = "RK45") -> np.ndarray:
    """One member by scipy ``solve_ivp`` at rtol 1e-6, restarted every sample so the input is held."""
    from scipy.integrate import solve_ivp

    def rhs(t, y, f):
        return _bw_rhs_scipy(y, p, f)

    y = np.zeros(3)
    out = np.zeros(u.size)
    for i in range(u.size - 1):
        sol = solve_ivp(rhs, (0.0, dt), y, method=method, args=(u[i],), rtol=1e-6, atol=1e-12)
        y = sol.y[:, -1]
        out[i + 1] = y[0]
    return out


def section_kernels(ctx: Context) -> None:
    u, ref, n = ctx.u, ctx.ref, ctx.n_samples
    steps = n - 1
    p1 = boucwen.REFERENCE.copy()
    out1 = np.empty(n)
    pops = {s: ctx.population(s) for s in (30, 32, 64)}
    pt30 = np.ascontiguousarray(pops[30].T)
    sse30 = np.empty(30)
    n_np = min(n, 200 if ctx.quick else 500)
    n_ode = 40 if ctx.quick else 200
    n_ivp = 20 if ctx.quick else 100

    scalar = Case(
        "scalar kernel, one member (_kernels.boucwen_simulate_scalar)",
        lambda: _kernels.boucwen_simulate_scalar(p1, u, DT, 1, out1),
        steps,
    )
    scalar_wrap = Case(
        "boucwen.simulate_scalar, population 30", lambda: boucwen.simulate_scalar(pops[30], u, DT), 30 * steps
    )
    fused = {
        s: Case(
            f"population kernel, fused boucwen.cost, population {s}",
            (lambda s=s: boucwen.cost(pops[s], u, ref, DT)),
            s * steps,
        )
        for s in (30, 32, 64)
    }
    pt32 = np.concatenate([pt30, pt30[:, -1:], pt30[:, -1:]], axis=1)
    sse32 = np.empty(32)
    padded = Case(
        "population kernel called directly, 30 padded by hand to 32",
        lambda: _kernels.boucwen_sse_population(pt32, u, ref, DT, 1, sse32),
        30 * steps,
    )
    unpadded = Case(
        "population kernel called directly, 30 (not padded)",
        lambda: _kernels.boucwen_sse_population(pt30, u, ref, DT, 1, sse30),
        30 * steps,
    )
    traj = Case(
        "population kernel, boucwen.simulate (stores x), 30",
        lambda: boucwen.simulate(pops[30], u, DT),
        30 * steps,
    )
    np_rk4 = Case(
        f"numpy-vectorised RK4 over population 30 (N={n_np})",
        lambda: numpy_rk4_cost(pops[30], u[:n_np], ref[:n_np], DT),
        30 * (n_np - 1),
    )
    ode = Case(
        f"scipy odeint, one member (N={n_ode}, rtol 1e-6)",
        lambda: odeint_simulate(p1, u[:n_ode], DT),
        n_ode - 1,
    )
    ivp = Case(
        f"scipy solve_ivp RK45, one member (N={n_ivp}, rtol 1e-6)",
        lambda: solve_ivp_simulate(p1, u[:n_ivp], DT),
        n_ivp - 1,
    )
    cases = [scalar, scalar_wrap, *fused.values(), padded, unpadded, traj, np_rk4, ode, ivp]
    # the slow references need fewer repeats to be steady and would dominate the run time
    fast_cases, slow_cases = cases[:-3], cases[-3:]
    round_robin(fast_cases, ctx.repeats, ctx.min_time)
    round_robin([fused[30], *slow_cases], max(3, ctx.repeats // 2), ctx.min_time)
    fused30_slow_rounds = Case(
        fused[30].name, fused[30].fn, fused[30].work, times=fused[30].times[ctx.repeats :]
    )
    fused[30].times = fused[30].times[: ctx.repeats]

    print(f"  N = {n} samples, dt = {DT} s, substeps 1; ns per member-step, median [min-max] of rounds")
    for case in cases:
        line(case.name, f"{case.ns:.3g} ns", spread(case))
    if ctx.peak_gflops:
        bound = (FLOPS_RK4_STEP + FLOPS_SSE) / ctx.peak_gflops
        line(
            f"bound from the flop count ({FLOPS_RK4_STEP}+{FLOPS_SSE} flops at the measured peak)",
            f"{bound:.3g} ns",
            f"(the kernel called directly, 30 padded, runs at {100 * bound / padded.ns:.0f} % of peak)",
        )
    print("  ratios, side by side (median of per-round ratios):")
    line(
        "speed-up population kernel (cost, 30) over scalar kernel",
        f"{ratio(scalar, fused[30]):.1f} x",
        "(target >= 8 x)",
    )
    line("speed-up population kernel (cost, 64) over scalar kernel", f"{ratio(scalar, fused[64]):.1f} x")
    line("speed-up from padding 30 to 32 (kernel called directly)", f"{ratio(unpadded, padded):.2f} x")
    line(
        "boucwen.cost (30) / kernel called directly (30 padded to 32)",
        f"{ratio(fused[30], padded):.2f} x",
        "(wrapper)",
    )
    line("boucwen.simulate_scalar (30) / scalar kernel", f"{ratio(scalar_wrap, scalar):.2f} x")
    line("speed-up population kernel (30) over numpy RK4 (30)", f"{ratio(np_rk4, fused30_slow_rounds):.0f} x")
    line("speed-up population kernel (30) over odeint", f"{ratio(ode, fused30_slow_rounds):.3g} x")
    line("speed-up population kernel (30) over solve_ivp", f"{ratio(ivp, fused30_slow_rounds):.3g} x")


# -- compile -----------------------------------------------------------------------------------

_COMPILE_PROBE = textwrap.dedent(
    """
    import json, time
    t0 = time.perf_counter()
    import numpy as np
    from pipeline.models import _kernels, boucwen
    t1 = time.perf_counter()
    u = np.random.default_rng(0).standard_normal(64)
    ref = u.cumsum()
    p = np.tile(boucwen.REFERENCE, (8, 1))
    from pipeline.models import get_model
    damper = get_model("boucwen_damper")
    q = np.tile([1.3, -1.4, -0.5, 375.0, 1.0, 1.0, 123.0, 2.0], (8, 1))
    times = {"import pipeline.models": t1 - t0}
    for name, call in [
        ("boucwen_simulate_scalar", lambda: boucwen.simulate_scalar(p[0], u, 0.004)),
        ("boucwen_simulate_population", lambda: boucwen.simulate(p, u, 0.004)),
        ("boucwen_sse_population", lambda: boucwen.cost(p, u, ref, 0.004)),
        # a kernel generated from a family's right-hand side (pipeline.models.integrate)
        ("generated kernel (boucwen_damper)", lambda: damper.simulate(q, u, 0.004, input_kind="velocity")),
    ]:
        t = time.perf_counter(); call(); first = time.perf_counter() - t
        t = time.perf_counter(); call(); again = time.perf_counter() - t
        times[name] = first - again
    print(json.dumps({"times": times, "wide": _kernels.WIDE_VECTORS}))
    """
)


def compile_times(cache_dir: str | None) -> dict:
    """Import and first-call compile times of the Bouc-Wen kernels and of one generated family
    kernel in a fresh interpreter, both caches (numba's, the generated kernels' files) in
    ``cache_dir``."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
        env[integrate.CACHE_ENV] = str(Path(cache_dir) / "kernels")
    res = subprocess.run(
        [sys.executable, "-c", _COMPILE_PROBE],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    return json.loads(res.stdout.strip().splitlines()[-1])


def section_compile(ctx: Context) -> None:
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as tmp:
        cold = compile_times(tmp)  # empty cache: compiles and writes it
        warm = compile_times(tmp)  # same cache: loads it
    print(
        "  fresh interpreter, NUMBA_CACHE_DIR and PIPELINE_KERNEL_CACHE in an empty temporary folder "
        "(then the same folder again)"
    )
    for name, t in cold["times"].items():
        line(name, f"{t:.2f} s", f"(from cache: {warm['times'][name]:.2f} s)")
    line(
        "total", f"{sum(cold['times'].values()):.2f} s", f"(from cache: {sum(warm['times'].values()):.2f} s)"
    )


# -- DE ----------------------------------------------------------------------------------------


def _padded_kernel_cost(u: np.ndarray, ref: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The kernel ``boucwen.cost`` calls (the hand-written fused SSE kernel for this zero-order-hold
    record), with nothing around it but the padded parameter table and eq. 8's scaling: the floor
    any cost wrapper can reach (and the same numbers bit for bit, so that a DE run on it is the
    same run)."""
    prepared = boucwen.MODEL.prepare(u, DT, ref=ref)
    return lambda pop: _scaled(prepared, _kernel_sse(prepared, _kernel_table(prepared, pop))[: pop.shape[0]])


def _kernel_table(prepared, pop: np.ndarray) -> np.ndarray:
    """What the record's kernel reads for ``pop``: the padded ``params.T`` of the fast kernel, or
    the family's table of the generated one."""
    if prepared.fast is None:
        return prepared._table(pop)[0]
    width = pop.shape[0] + (-pop.shape[0] % _kernels.LANES)
    pt = np.empty((pop.shape[1], width))
    pt[:, : pop.shape[0]] = pop.T
    pt[:, pop.shape[0] :] = pop[-1:].T
    return pt


def _kernel_sse(prepared, q: np.ndarray) -> np.ndarray:
    """The record's cost kernel alone on a ready table ``q``: the kernel a run's time is compared
    with."""
    sse = np.empty(q.shape[1])
    if prepared.fast is not None:
        u, dt = prepared.fast
        prepared.family.fast_sse(q, u, prepared.ref, dt, prepared.substeps, sse)
        return sse
    dead = np.empty(q.shape[1], dtype=np.int64)
    prepared.family.kernel(
        q,
        prepared.st,
        prepared.us,
        prepared.ref,
        prepared._none_1d,
        prepared.h,
        prepared.substeps,
        prepared.which,
        prepared.mode,
        prepared._none_2d,
        sse,
        dead,
    )
    return sse


def _scaled(prepared, sse: np.ndarray) -> np.ndarray:
    out = 100.0 * sse / prepared.norm  # as pipeline.models.base.Prepared.cost scales it
    out[~np.isfinite(out)] = np.inf
    return out


def section_de(ctx: Context) -> None:
    """One DE run against its cost-kernel time, measured side by side on the very populations the
    run evaluates (recorded once, then replayed through the kernel alone), and against scipy."""
    from scipy.optimize import differential_evolution as scipy_de

    pop_size = 30
    generations = 50 if ctx.quick else 200
    n = min(ctx.n_samples, 1000) if ctx.quick else 2500
    f = ctx.rng.standard_normal(n)
    u = f * (9.92 / np.sqrt(np.mean(f**2)))
    ref = boucwen.simulate(boucwen.REFERENCE, u, DT)
    init = LOWER + ctx.rng.random((pop_size, 5)) * (UPPER - LOWER)
    results: dict[str, list] = {"ours": [], "scipy": []}
    evals = {"ours": 0, "scipy": 0}
    kernel_cost = _padded_kernel_cost(u, ref)

    def de_run(cost: Callable[[np.ndarray], np.ndarray]):
        return differential_evolution(
            cost,
            LOWER,
            UPPER,
            pop_size=pop_size,
            generations=generations,
            rng=np.random.default_rng(1),
            init=init,
        )

    # the populations the run evaluates, padded once for the kernel replay
    seen: list[np.ndarray] = []
    de_run(lambda pop: (seen.append(pop.copy()), boucwen.cost(pop, u, ref, DT))[1])
    same = de_run(kernel_cost)
    assert np.array_equal(same.history.costs, de_run(lambda p: boucwen.cost(p, u, ref, DT)).history.costs)
    prepared = boucwen.MODEL.prepare(u, DT, ref=ref)
    tables = [_kernel_table(prepared, p) for p in seen]

    def replay_kernel():
        for q in tables:
            _kernel_sse(prepared, q)

    def replay_prepared():
        for pop in seen:
            run_cost(pop)

    def replay_wrapper():
        for pop in seen:
            boucwen.cost(pop, u, ref, DT)

    # the cost a sweep's run uses: the record validated and prepared once (pipeline.runner)
    run_cost = summed_cost(boucwen.MODEL, [u], [ref], DT)

    def counted(key: str, pop: np.ndarray) -> np.ndarray:
        evals[key] += pop.shape[0]
        return run_cost(pop)

    def ours():
        results["ours"].append(de_run(lambda pop: counted("ours", pop)).best_cost)

    def theirs():
        # scipy hands a vectorised cost the population as (D, S)
        res = scipy_de(
            lambda x: counted("scipy", x.T),
            list(zip(LOWER, UPPER, strict=True)),
            strategy="rand1bin",
            maxiter=generations,
            init=init,
            mutation=0.5,
            recombination=0.9,
            tol=0,
            polish=False,
            updating="deferred",
            vectorized=True,
            rng=np.random.default_rng(1),
        )
        results["scipy"].append(res.fun)

    work = pop_size * (generations + 1) * (n - 1)
    a = Case("ours: pipeline.de.differential_evolution (a run's prepared cost)", ours, work)
    a_floor = Case("ours, with the bare padded kernel as its cost", lambda: de_run(kernel_cost), work)
    b = Case("scipy.optimize.differential_evolution (vectorized)", theirs, work)
    kernel = Case("the run's cost-kernel calls alone (replayed populations)", replay_kernel, work)
    wrapper = Case("boucwen.cost (prepares the record on every call), replayed", replay_wrapper, work)
    prepared_case = Case("the run's prepared cost calls alone (replayed)", replay_prepared, work)
    loop = Case("ours, with a free cost (the DE loop alone)", lambda: de_run(lambda p: p[:, 0]), work)
    round_robin([a, a_floor, kernel, prepared_case, wrapper, b, loop], max(3, ctx.repeats // 2), 0.0)
    print(
        f"  population {pop_size}, {generations} generations, N = {n}, F 0.5, CR 0.9, same initial population"
    )
    ms = lambda case: f"{float(np.median(case.times)) * 1e3:.1f} ms"  # noqa: E731
    for case, key in ((a, "ours"), (b, "scipy")):
        n_evals = evals[key] // len(results[key])
        line(case.name, ms(case), f"{case.ns:.3g} ns/member-step; {n_evals} members evaluated")
        line("  best MSE found", f"{results[key][-1]:.2e} %")
    for case in (a_floor, kernel, prepared_case, wrapper, loop):
        line(case.name, ms(case), f"{case.ns:.3g} ns/member-step")
    print("  ratios, side by side (median of per-round ratios):")
    line("one DE run / its cost-kernel time", f"{ratio(a, kernel):.2f} x", "(target <= 1.2 x)")
    line("  the prepared cost's own calls / kernel", f"{ratio(prepared_case, kernel):.2f} x")
    line("  boucwen.cost (unprepared, not what a run uses) / kernel", f"{ratio(wrapper, kernel):.2f} x")
    line("  DE run with the bare kernel as cost / kernel", f"{ratio(a_floor, kernel):.2f} x")
    line("  the DE loop alone / kernel", f"{ratio(loop, kernel):.3f} x")
    line("speed-up ours over scipy (whole run)", f"{ratio(b, a):.2f} x")
    # the local refinement (de.polish=true) of this run's best, on the same objective
    from pipeline.polish import polish

    best = de_run(lambda p: boucwen.cost(p, u, ref, DT))
    residuals = summed_cost(boucwen.MODEL, [u], [ref], DT).residuals
    refined = polish(residuals, best.best, LOWER, UPPER, cost=lambda p: boucwen.cost(p, u, ref, DT))
    line(
        "then refined by least squares (de.polish=true)",
        f"{refined.wall_time * 1e3:.1f} ms",
        f"{refined.n_evals} members simulated; MSE {best.best_cost:.2e} -> {refined.cost:.2e} %",
    )


# -- members in flight ----------------------------------------------------------------------


def section_inflight(ctx: Context) -> None:
    """ns per member-step of the fused population kernel against the members in one call: whether
    running K runs' populations in lockstep (one kernel call for K x 30 members) would hide more FMA
    latency than one run's 30 members padded to 32 already do."""
    u, ref, steps = ctx.u, ctx.ref, ctx.n_samples - 1
    cases = []
    for size in (8, 16, 30, 60, 120, 240):
        pop = ctx.population(size)
        width = size + (-size % _kernels.LANES)
        pt = np.ascontiguousarray(np.concatenate([pop, np.repeat(pop[-1:], width - size, 0)]).T)
        sse = np.empty(width)
        fn = lambda pt=pt, sse=sse: _kernels.boucwen_sse_population(pt, u, ref, DT, 1, sse)  # noqa: E731
        cases.append(Case(f"{size} members (padded to {width}) in one kernel call", fn, size * steps))
    round_robin(cases, ctx.repeats, ctx.min_time)
    one_run = cases[2]
    print(f"  N = {ctx.n_samples}; the fused cost kernel called directly; ns per member-step")
    for case in cases:
        line(
            case.name,
            f"{case.ns:.3g} ns",
            f"{spread(case)}; one run's 30 / this: {ratio(one_run, case):.2f} x",
        )
    best = max(ratio(one_run, c) for c in cases[3:])
    line("most K runs in lockstep could gain over one run of 30 per call", f"{best:.2f} x")


# -- memory ------------------------------------------------------------------------------------


def section_memory(ctx: Context) -> None:
    # ru_maxrss is KiB on Linux, bytes on macOS
    scale = 1.0 if sys.platform == "darwin" else 1024.0
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * scale / 2**20
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * scale / 2**20
    line("peak resident memory, this process", f"{own:.0f} MiB")
    line("peak resident memory, largest child (compile probes)", f"{kids:.0f} MiB")


def _sweep_once(n_workers: int, overrides: list[str]) -> dict:
    """One noise sweep into a fresh folder on a LocalCluster of ``n_workers``; its timing stats.

    The time counted is from dispatch to the last block stored (cluster start-up and the per-worker
    kernel warm-up excluded); the write share is the workers' time writing the store over their
    time running and writing (each worker writes its own blocks).
    """
    import tempfile

    from pipeline.config import compose_app
    from pipeline.sweep import run as run_sweep

    with tempfile.TemporaryDirectory() as out:
        app = compose_app([*overrides, "cluster=local", f"cluster.n_workers={n_workers}"], Path(out))
        stats: dict = {}
        t0 = time.perf_counter()
        path = run_sweep(app, progress=False, stats=stats)
        stats["wall"] = time.perf_counter() - t0
        from pipeline.store import count_files

        stats["files"] = count_files(path)
    return stats


def section_sweep(ctx: Context) -> None:
    seeds = 5 if ctx.quick else 40  # 320 runs: blocks of 40, as a sweep of hundreds of runs has
    overrides = ["+sweep=noise", f"sweep.seeds={seeds}"]
    n_runs = 8 * seeds
    rounds = 1 if ctx.quick else 2
    line(
        "noise sweep",
        f"{n_runs} runs",
        "(N = 2500, population 30, 200 generations), 1 and 2 workers alternated",
    )
    one, two = [], []
    for _ in range(rounds):  # alternated, so drifting load hits both alike
        one.append(_sweep_once(1, overrides))
        two.append(_sweep_once(2, overrides))
    for label, res in (("1 worker", one), ("2 workers", two)):
        rate = np.median([r["runs"] / r["elapsed"] for r in res])
        share = np.median([r["write_share"] for r in res])
        # busy: the share of the workers' time inside tasks; what the scheduling and the driver
        # lose is 1 - busy, whatever the load from other processes does to the tasks themselves
        busy = np.median([(r["run_time"] + r["write_time"]) / (r["workers"] * r["elapsed"]) for r in res])
        line(
            f"throughput, {label}",
            f"{rate:.1f} runs/s",
            f"blocks of {res[0]['block']} runs, {res[0]['tasks']} tasks; store writes {100 * share:.1f} % "
            f"of the workers' time (target < 5 %); workers busy {100 * busy:.0f} %",
        )
    speedup = np.median(
        [(b["runs"] / b["elapsed"]) / (a["runs"] / a["elapsed"]) for a, b in zip(one, two, strict=True)]
    )
    line("speed-up, 2 workers over 1 (per round, median)", f"{speedup:.2f} x", "(target >= 1.85 x)")
    per_run = np.median([r["write_time"] / r["runs"] * 1e3 for r in one + two])
    per_run_de = np.median([r["run_time"] / r["runs"] * 1e3 for r in one + two])
    line("one run on a worker / its store write", f"{per_run_de:.1f} ms / {per_run:.2f} ms")
    overhead = np.median([r["wall"] - r["elapsed"] for r in two])
    line(
        "per-sweep overhead, 2 workers",
        f"{overhead:.1f} s",
        f"(cluster start {np.median([r['cluster_seconds'] for r in two]):.1f} s, template "
        f"{np.median([r['open_seconds'] for r in two]):.2f} s, consolidation "
        f"{np.median([r['finish_seconds'] for r in two]):.2f} s)",
    )
    line("files in the store", f"{two[0]['files']}", f"for {n_runs} runs")


SECTIONS: dict[str, Callable[[Context], None]] = {
    "machine": section_machine,
    "kernels": section_kernels,
    "compile": section_compile,
    "de": section_de,
    "inflight": section_inflight,
    "sweep": section_sweep,
    "memory": section_memory,
}


def main(argv: Sequence[str] | None = None, prog: str = "python -m pipeline.bench") -> int:
    """Run the benchmark sections and print their figures (``pipeline bench`` or ``python -m
    pipeline.bench``).

    Parameters
    ----------
    argv : command-line arguments (``sys.argv[1:]`` when None); see ``--help``.
    prog : the command's name in the usage line.
    """
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, shorter records (~20 s)")
    parser.add_argument("--repeats", type=int, default=None, help="rounds per figure (default 11, quick 5)")
    parser.add_argument(
        "--samples", type=int, default=None, help="record length N (default 2500, quick 1000)"
    )
    parser.add_argument("--only", nargs="+", choices=list(SECTIONS), help="run only these sections")
    parser.add_argument("--seed", type=int, default=0, help="seed of the test signals and populations")
    args = parser.parse_args(argv)
    if args.repeats is not None and args.repeats < 1:
        parser.error(f"--repeats must be at least 1; got {args.repeats}")
    if args.samples is not None and args.samples < 100:
        parser.error(f"--samples must be at least 100; got {args.samples}")
    ctx = Context(
        quick=args.quick,
        repeats=args.repeats or (5 if args.quick else 11),
        min_time=0.01 if args.quick else 0.05,
        n_samples=args.samples or (1000 if args.quick else 2500),
        rng=np.random.default_rng(args.seed),
    )
    t0 = time.perf_counter()
    names = args.only or list(SECTIONS)
    if "kernels" in names and "machine" not in names:
        names = ["machine", *names]  # the flop bound needs the measured peak
    for name in SECTIONS:
        if name in names:
            print(f"\n== {name} ==")
            SECTIONS[name](ctx)
    print(f"\nbench took {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
