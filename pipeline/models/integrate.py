"""The one population integrator of the package: classical RK4 over a population of members, the
member loop innermost so that it vectorises, for any model given by its right-hand side.

A family supplies numba functions (``@njit(inline="always")``) over plain scalars and tuples:

- ``rhs(y, u, q, m) -> dy``: the time derivative of the state tuple ``y`` of member ``m``, with
  ``u`` the tuple of input channel values at the stage time and ``q`` the parameter table
  ``(R, S)`` (one column per member, so that ``q[r, m]`` walks members contiguously);
- or, instead of ``rhs``, ``step(y, u0, um, u1, h, q, m) -> y`` one whole RK4 step (a family with
  a hand-folded step: :mod:`pipeline.models.boucwen`), ``u0``, ``um``, ``u1`` the inputs at the
  start, middle and end of the step;
- ``readout(y, u, q, m, which) -> float``: the output at a sample from the state and the inputs
  there; ``which`` selects one of the family's output kinds;
- optionally ``init(u, q, m) -> y``: the initial state from the inputs at the first sample (zero
  otherwise).

:func:`build_kernel` writes one kernel per family with the states as scalars (so that the four
stages of RK4 stay in registers, as in a hand-written kernel) and compiles it on first use. The
kernel reads its inputs from a prepared array of the values at every RK4 stage time
(:mod:`pipeline.models.inputs`), so a hold (zero-order, linear, band-limited) costs nothing per
call, and it either stores the output (``mode`` 0) or accumulates the sum of squared errors against
a reference without storing it (``mode`` 1 unweighted, 2 weighted by per-sample weights).

Divergence: every :data:`~pipeline.models._kernels.CHECK_EVERY` samples a member with a state
beyond :data:`~pipeline.models._kernels.DIVERGED` (or NaN) is frozen at zero; its output from the
previous check on is ``+inf`` and its SSE ``+inf``. Once every member has diverged the SSE loop
stops.

Caching. numba caches machine code per source file, so kernels made by one factory from one
string would share (and overwrite) one cache entry. Each generated kernel is therefore written to
a file of its own, named by a digest of everything its code depends on (the generated source,
every module of :mod:`pipeline.models`, the modules of the family's functions and of the numba
functions they call, and the numba and Python versions), in :func:`kernel_cache_dir`, and compiled
with ``cache=True``: a later process loads the machine code instead of compiling again (about 5 s
per family). A change to any of those files names another file, so a stale kernel is never
loaded. Where no cache folder can be written, or with ``PIPELINE_KERNEL_CACHE=""``, the kernel is
compiled in memory, once per process, on its first call (:func:`pipeline.cluster.warm_up` does it
before a worker's first run).
"""

import functools
import hashlib
import inspect
import os
import platform
import re
import sys
import tempfile
import types
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np
from numba import njit

from pipeline.models._kernels import CHECK_EVERY, DIVERGED, FASTMATH

#: environment variable naming the folder of generated kernels ("" turns the disk cache off)
CACHE_ENV = "PIPELINE_KERNEL_CACHE"

#: readout codes of the kernel's ``mode`` argument
MODE_SIMULATE, MODE_SSE, MODE_WEIGHTED_SSE = 0, 1, 2

_TEMPLATE = """
def kernel(q, st, us, ref, w, h, substeps, which, mode, out, sse, dead_at):
    n_members = q.shape[1]
    n_samples = us.shape[0]
    hh = 0.5 * h
    h6 = h / 6.0
{alloc}
    for m in range(n_members):
        dead_at[m] = n_samples
        sse[m] = 0.0
{init}
    for i in range(n_samples):
{sample_inputs}
        if mode == 0:
            for m in range(n_members):
                out[i, m] = readout(({states_m}), ({sample_tuple}), q, m, which)
        elif mode == 1:
            r = ref[i]
            for m in range(n_members):
                e = r - readout(({states_m}), ({sample_tuple}), q, m, which)
                sse[m] += e * e
        else:
            r = ref[i]
            wi = w[i]
            if wi != 0.0:
                for m in range(n_members):
                    e = r - readout(({states_m}), ({sample_tuple}), q, m, which)
                    sse[m] += wi * (e * e)
        if i == n_samples - 1:
            break
        for sub in range(substeps):
            k = i * substeps + sub
{stage_inputs}
            for m in range(n_members):
{step}
        if i % CHECK_EVERY == 0 or i == n_samples - 2:
            n_alive = 0
            for m in range(n_members):
                ok = {finite}
                if ok and dead_at[m] == n_samples:
                    n_alive += 1
                else:
                    if dead_at[m] == n_samples:
                        # the samples since the previous check may already be garbage
                        dead_at[m] = max(0, i + 1 - CHECK_EVERY)
{zero}
            if n_alive == 0 and mode != 0:
                break
    for m in range(n_members):
        if mode == 0:
            for i in range(dead_at[m], n_samples):
                out[i, m] = np.inf
        elif dead_at[m] < n_samples or not sse[m] < np.inf:
            sse[m] = np.inf
"""


def _source(n_states: int, n_channels: int, *, has_step: bool, has_init: bool) -> str:
    """The kernel's source for ``n_states`` states and ``n_channels`` input channels."""
    ind = " " * 16
    y = [f"y{j}" for j in range(n_states)]
    tup = lambda xs: ", ".join(xs) + ("," if len(xs) == 1 else "")  # noqa: E731 - a 1-tuple needs its comma
    alloc = "\n".join(f"    y{j} = np.zeros(n_members)" for j in range(n_states))
    if has_init:
        init = (
            "    for m in range(n_members):\n"
            f"        s = init(({tup([f'us[0, {c}]' for c in range(n_channels)])}), q, m)\n"
            + "\n".join(f"        y{j}[m] = s[{j}]" for j in range(n_states))
        )
    else:
        init = ""
    sample_inputs = "\n".join(f"        b{c} = us[i, {c}]" for c in range(n_channels))
    stage_inputs = "\n".join(
        f"            a{c}_{s} = st[k, {s}, {c}]" for c in range(n_channels) for s in range(3)
    )
    stage = [tup([f"a{c}_{s}" for c in range(n_channels)]) for s in range(3)]
    if has_step:
        now = tup([f"{v}[m]" for v in y])
        step = [
            f"{ind}s = step(({now}), ({stage[0]}), ({stage[1]}), ({stage[2]}), h, q, m)",
            *(f"{ind}{v}[m] = s[{j}]" for j, v in enumerate(y)),
        ]
    else:
        z = [f"z{j}" for j in range(n_states)]
        step = [f"{ind}{zj} = {v}[m]" for zj, v in zip(z, y, strict=True)]
        step.append(f"{ind}k1 = rhs(({tup(z)}), ({stage[0]}), q, m)")
        for name, prev, frac, s in (("k2", "k1", "hh", 1), ("k3", "k2", "hh", 1), ("k4", "k3", "h", 2)):
            args = tup([f"{zj} + {frac} * {prev}[{j}]" for j, zj in enumerate(z)])
            step.append(f"{ind}{name} = rhs(({args}), ({stage[s]}), q, m)")
        step += [
            f"{ind}{v}[m] = {zj} + h6 * (k1[{j}] + 2.0 * k2[{j}] + 2.0 * k3[{j}] + k4[{j}])"
            for j, (zj, v) in enumerate(zip(z, y, strict=True))
        ]
    return _TEMPLATE.format(
        alloc=alloc,
        init=init,
        sample_inputs=sample_inputs,
        states_m=tup([f"{v}[m]" for v in y]),
        sample_tuple=tup([f"b{c}" for c in range(n_channels)]),
        stage_inputs=stage_inputs,
        step="\n".join(step),
        # written so that NaN fails the test (NaN compares false)
        finite=" and ".join(f"abs({v}[m]) < DIVERGED" for v in y),
        zero="\n".join(f"{' ' * 24}{v}[m] = 0.0" for v in y),
    )


def build_kernel(
    name: str,
    n_states: int,
    n_channels: int,
    readout: Callable,
    *,
    rhs: Callable | None = None,
    step: Callable | None = None,
    init: Callable | None = None,
) -> Callable:
    """Compile-on-first-call population kernel of one family (module docstring).

    Parameters
    ----------
    name : the family's name (names the generated function in tracebacks and profiles).
    n_states, n_channels : how many states the family integrates and input channels it reads.
    readout, rhs, step, init : the family's numba functions; exactly one of ``rhs`` and ``step``.

    Returns
    -------
    ``kernel(q, st, us, ref, w, h, substeps, which, mode, out, sse, dead_at)`` with ``q (R, S)``,
    ``st (K, 3, C)`` the inputs at the start, middle and end of each of the ``K = (N - 1)
    substeps`` RK4 steps, ``us (N, C)`` the inputs at the samples, ``ref``, ``w (N,)`` the
    reference and weights (modes 1 and 2), ``h`` the RK4 step, ``out (N, S)`` (mode 0),
    ``sse (S,)`` and ``dead_at (S,)`` int64 (the first sample past a member's divergence).
    """
    if (rhs is None) == (step is None):
        raise ValueError(f"family {name!r}: give exactly one of rhs and step")
    if n_states < 1 or n_channels < 1:
        raise ValueError(f"family {name!r}: needs at least one state and one input channel")
    src = _source(n_states, n_channels, has_step=step is not None, has_init=init is not None)
    scope = {
        "np": np,
        "CHECK_EVERY": CHECK_EVERY,
        "DIVERGED": DIVERGED,
        "readout": readout,
        "rhs": rhs,
        "step": step,
        "init": init,
    }
    qualname = "kernel_" + re.sub(r"\W", "_", name)
    src = src.replace("def kernel(", f"def {qualname}(", 1)
    path = _kernel_file(qualname, src, [f for f in (readout, rhs, step, init) if f is not None])
    filename = f"<pipeline kernel {name}>" if path is None else str(path)
    # a module of its own, importable by name: numba's cache finds a kernel's globals through it
    namespace = types.ModuleType(f"_pipeline_{qualname}_{Path(filename).stem[-24:]}")
    namespace.__dict__.update(scope, __file__=filename)
    exec(compile(src, filename, "exec"), namespace.__dict__)  # our own template, no outside text
    if path is not None:
        sys.modules[namespace.__name__] = namespace
    fn = namespace.__dict__[qualname]
    fn.__doc__ = f"Population RK4 kernel of the {name!r} family (see pipeline.models.integrate)."
    return njit(fastmath=FASTMATH, error_model="numpy", cache=path is not None)(fn)


def kernel_cache_dir() -> Path | None:
    """The folder generated kernels are written to for numba's disk cache: ``$PIPELINE_KERNEL_CACHE``,
    else ``pipeline/kernels`` under ``$XDG_CACHE_HOME`` (``~/.cache``); None when it is set empty
    or cannot be written (the kernels are then compiled in memory)."""
    env = os.environ.get(CACHE_ENV)
    if env == "":
        return None
    try:  # Path.home() fails where there is no HOME and no user entry (some batch systems)
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        folder = Path(env) if env else base / "pipeline" / "kernels"
        folder.mkdir(parents=True, exist_ok=True)
    except (OSError, RuntimeError, KeyError):
        return None
    return folder if os.access(folder, os.W_OK) else None


@functools.cache
def _file_digest(path: str) -> bytes:
    return hashlib.sha256(Path(path).read_bytes()).digest()


def _jit_sources(funcs: list[Callable]) -> set[str]:
    """The source files of ``funcs`` and of every numba function they reach through their globals
    (a helper of a helper): what the kernel's machine code is compiled from."""
    seen, files, todo = set(), set(), list(funcs)
    while todo:
        fn = getattr(todo.pop(), "py_func", None)
        if fn is None or id(fn) in seen:
            continue
        seen.add(id(fn))
        files.add(inspect.getsourcefile(fn) or "")
        todo += [g for g in fn.__globals__.values() if isinstance(g, numba.core.registry.CPUDispatcher)]
    return files


def _kernel_file(qualname: str, src: str, funcs: list[Callable]) -> Path | None:
    """The file holding kernel ``src``, named by a digest of what its machine code depends on
    (module docstring); written once, atomically. None where there is no cache folder."""
    folder = kernel_cache_dir()
    if folder is None:
        return None
    digest = hashlib.sha256(src.encode())
    sources = {str(p) for p in Path(__file__).parent.glob("*.py")}
    try:
        sources |= _jit_sources(funcs)
    except TypeError:
        return None  # a function with no source file: nothing to key a cache on
    for p in sorted(sources):
        if not p or not os.path.isfile(p):
            return None
        digest.update(p.encode())
        digest.update(_file_digest(p))
    digest.update(f"{numba.__version__} {sys.version} {platform.machine()}".encode())
    path = folder / f"{qualname}_{digest.hexdigest()[:24]}.py"
    if not path.exists():
        try:
            fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
            with os.fdopen(fd, "w") as fh:
                fh.write(src)
            os.chmod(tmp, 0o644)  # readable like any source file (mkstemp makes it private)
            os.replace(tmp, path)  # another process may have written the same text: same file
        except OSError:
            return None
    return path
