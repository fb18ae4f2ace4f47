"""The model registry: a family is one module and one yaml. A toy family outside the package is
registered by its module, found through a Hydra search path and fitted end to end."""

import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pipeline import data, models
from pipeline.models import get_model, model_names, model_ref
from pipeline.results import open_results

REPO = Path(__file__).resolve().parents[1]

TOY = '''
"""A first-order lag, x' = -a x + b f: the smallest family there is."""
from numba import njit

from pipeline.models.base import family


@njit(inline="always")
def _rhs(y, u, q, m):
    return (-q[0, m] * y[0] + q[1, m] * u[0],)


@njit(inline="always")
def _readout(y, u, q, m, which):
    return y[0]


MODEL = family(
    "toy_lag", ("a", "b"), states=("x",), inputs=("force",), outputs=("displacement",),
    readout=_readout, rhs=_rhs,
)
'''

YAML = """
name: toy_lag
module: toy_family
params:
  a: {reference: 5.0, lower: 0.5, upper: 50.0, free: true}
  b: {reference: 2.0, lower: 0.2, upper: 20.0, free: true}
"""
TRUE = np.array([8.0, 3.0])


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """The toy family's module on sys.path, its yaml in a config folder, and a dataset it made."""
    root = tmp_path_factory.mktemp("toy")
    (root / "toy_family.py").write_text(TOY)
    (root / "conf" / "model").mkdir(parents=True)
    (root / "conf" / "model" / "toy_lag.yaml").write_text(textwrap.dedent(YAML))
    sys.path.insert(0, str(root))
    model = get_model("toy_family:toy_lag")
    rng = np.random.default_rng(3)
    inputs = {e: rng.standard_normal(200) for e in ("a", "b")}
    outputs = {e: model.simulate(TRUE, u, 0.01) for e, u in inputs.items()}
    path = data.save(data.make_dataset(inputs, outputs, 100.0, "force", "displacement"), root / "toy.zarr")
    yield root, path
    sys.path.remove(str(root))


def test_package_families_are_discovered():
    names = model_names()
    for name in ("boucwen", "linear", "boucwen_general", "valve_linear", "valve_boucwen"):
        assert name in names
    for name in ("boucwen_damper", "spencer_damper", "bwbn", "dahl"):
        assert name in names
    # every family in the package has its yaml, with the family's own parameters
    conf = REPO / "pipeline" / "conf" / "model"
    assert sorted(p.stem for p in conf.glob("*.yaml")) == names
    assert model_ref("boucwen") == "boucwen"
    with pytest.raises(KeyError, match="unknown model 'nope'"):
        get_model("nope")


def test_a_family_outside_the_package(toy):
    model = get_model("toy_lag")  # registered by the fixture, through "module:name"
    assert model.param_names == ("a", "b") and model.states == ("x",)
    assert model_ref("toy_lag") == "toy_family:toy_lag"
    assert "toy_lag" in model_names()
    with pytest.raises(KeyError, match="cannot register module 'no_such_module'"):
        get_model("x", module="no_such_module")
    with pytest.raises(ValueError, match="exports no MODEL"):
        models.register_module("pipeline.models.inputs")


def test_a_worker_imports_the_family_from_the_run_spec(toy, tmp_path):
    """A fresh process that never imported the toy module runs a spec of it."""
    from pipeline.runner import RunSpec
    from pipeline.settings import DataConfig, DEConfig

    root, path = toy
    ds = data.load(path)
    spec = RunSpec(
        key="toy/all/seed=0000",
        study="toy",
        model="toy_lag",
        model_module="toy_family",
        param_names=("a", "b"),
        true_params=(5.0, 2.0),
        lower=(0.5, 0.2),
        upper=(50.0, 20.0),
        free=(True, True),
        data=DataConfig(kind="file", fs=100.0, n_samples=200),
        de=DEConfig(pop_size=12, generations=30),
        noise_kind="measured",
        records=tuple(data.records(ds)),
        fit_on=("a", "b"),
    )
    assert spec.model_ref == "toy_family:toy_lag"
    (tmp_path / "spec.pkl").write_bytes(pickle.dumps(spec))
    code = (
        "import pickle, sys; from pipeline.runner import run_one; "
        f"r = run_one(pickle.loads(open({str(tmp_path / 'spec.pkl')!r}, 'rb').read())); "
        "print(float(r.best_cost.values[0, -1]))"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(root)])}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert float(done.stdout.strip().splitlines()[-1]) < 1.0


def test_the_toy_family_is_fitted_through_the_command_line(toy, tmp_path):
    root, path = toy
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(root)])}
    cmd = [
        sys.executable,
        "-m",
        "pipeline",
        "+sweep=identify",
        f"data.path={path}",
        "model=toy_lag",
        f"hydra.searchpath=[file://{root / 'conf'}]",
        "cluster=sync",
        "sweep.seeds=1",
        "de.generations=60",
        "de.pop_size=12",
        f"hydra.run.dir={out}",
    ]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    ds = open_results(out / "results.zarr")
    assert set(ds.model.values) == {"toy_lag"}
    best = ds.best_params.isel(generation=-1).sel(run=ds.run_key.values[0]).values
    np.testing.assert_allclose(best, TRUE, rtol=1e-3)
    assert float(ds.mse.max()) < 1e-4  # every experiment, every fit (leave-one-out included)


def test_check_data_names_what_differs():
    damper = get_model("spencer_damper")
    damper.check_data("velocity", "force", (), {"a": 10})  # voltage is optional, velocity derivable
    with pytest.raises(ValueError, match="takes input_kind='displacement' or 'velocity' but the dataset"):
        damper.check_data("force", "force")
    with pytest.raises(
        ValueError, match="takes output_kind='force' but the dataset has output_kind='velocity'"
    ):
        damper.check_data("displacement", "velocity")
    with pytest.raises(ValueError, match="experiment 'short' has 1 samples; model 'bwbn' needs at least 2"):
        get_model("bwbn").check_data("displacement", "force", (), {"short": 1})
    assert get_model("bwbn").rate_independent and not get_model("dahl").rate_independent


def test_data_settings_are_checked(tmp_path):
    from pipeline.config import ConfigError, compose_app

    for override, message in (
        ("data.input_hold=cubic", "is not one of zoh, linear, bandlimited"),
        ("data.periods=0", "data.periods must be >= 1; got 0"),
        ("data.warmup=-1", "data.warmup must be >= 0; got -1"),
    ):
        with pytest.raises(ConfigError, match=message):
            compose_app([override], tmp_path)
    app = compose_app(["data.input_hold=bandlimited", "data.periods=2", "data.warmup=10"], tmp_path)
    assert (app.data.input_hold, app.data.periods, app.data.warmup) == ("bandlimited", 2, 10)
