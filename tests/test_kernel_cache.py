"""Generated kernels are cached on disk by numba, keyed by everything their code depends on
(:mod:`pipeline.models.integrate`, "Caching")."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
from numba import njit

from pipeline.models import integrate

ROOT = Path(__file__).resolve().parents[1]

SIMULATE = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from pipeline.models import get_model
    m = get_model("linear")
    u = np.sin(0.1 * np.arange(400)) + 0.3 * np.cos(0.037 * np.arange(400))
    y = m.simulate(np.array([1.0, 20.0, 6680.0]), u, 0.004, substeps=2)
    np.save(sys.argv[1], y)
    stats = m.prepare.__self__.kernel.stats  # the Family behind the model
    print(json.dumps({"hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values())}))
    """
)


def _simulate(out: Path, cache: str) -> dict:
    env = {**os.environ, integrate.CACHE_ENV: cache}
    done = subprocess.run(
        [sys.executable, "-c", SIMULATE, str(out)], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_later_process_loads_the_kernel_and_gets_the_same_output(tmp_path):
    cache = tmp_path / "kernels"
    first = _simulate(tmp_path / "first.npy", str(cache))
    second = _simulate(tmp_path / "second.npy", str(cache))
    memory = _simulate(tmp_path / "memory.npy", "")
    assert first == {"hits": 0, "misses": 1}  # compiled, then written
    assert second == {"hits": 1, "misses": 0}  # loaded: no compilation
    assert memory["hits"] == 0  # no disk cache: compiled in memory
    assert len(list(cache.glob("kernel_linear_*.py"))) == 1
    a, b, c = (np.load(tmp_path / f"{k}.npy") for k in ("first", "second", "memory"))
    assert np.all(np.isfinite(a)) and np.std(a) > 0
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)


def _jitted(path: Path, name: str, **env):
    """Function ``name`` of the module file ``path``, jitted, with ``env`` in its globals."""
    namespace: dict = dict(env)
    exec(compile(path.read_text(), str(path), "exec"), namespace)
    return njit(namespace[name])


def test_a_changed_dependency_names_another_kernel_file(tmp_path, monkeypatch):
    """The family's own module, a helper it calls from another module, the generated source: a
    change to any names another file, so a stale kernel is never loaded."""
    monkeypatch.setenv(integrate.CACHE_ENV, str(tmp_path / "kernels"))
    helper, module = tmp_path / "toy_helper.py", tmp_path / "toy_rhs.py"
    helper.write_text("def gain(x):\n    return 1.0 * x\n")
    module.write_text("def rhs(y, u, q, m):\n    return (gain(u[0]) - q[0, m] * y[0],)\n")

    def rhs():
        return _jitted(module, "rhs", gain=_jitted(helper, "gain"))

    src = "def kernel_toy(q):\n    return q\n"
    first = integrate._kernel_file("kernel_toy", src, [rhs()])
    assert first is not None and first.read_text() == src
    assert integrate._kernel_file("kernel_toy", src, [rhs()]) == first  # the same inputs, the same file
    names = {first}
    for path, old, new in ((helper, "1.0 * x", "2.0 * x"), (module, "- q[0, m]", "+ q[0, m]")):
        path.write_text(path.read_text().replace(old, new))
        integrate._file_digest.cache_clear()
        names.add(integrate._kernel_file("kernel_toy", src, [rhs()]))
    names.add(integrate._kernel_file("kernel_toy", src + "\n", [rhs()]))
    assert len(names) == 4 and None not in names
    monkeypatch.setenv(integrate.CACHE_ENV, "")
    assert integrate._kernel_file("kernel_toy", src, [rhs()]) is None
