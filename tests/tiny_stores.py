"""Tiny stores of every kind the reports know, built once per test session and shared by the table,
figure and notebook tests (a module-level cache: pytest imports this module once)."""

from pathlib import Path

import numpy as np

from pipeline.config import compose_app
from pipeline.data import make_dataset, save
from pipeline.models import get_model
from pipeline.signals import gaussian_force
from pipeline.sweep import run

FAST_DE = ["cluster=sync", "de.generations=6", "de.pop_size=8"]

#: the sweep overrides of each kind; the CRB table needs 20 seeds at NSR 1, 10 and 100 %
SWEEPS = {
    "noise": [
        "+sweep=noise",
        "sweep.seeds=20",
        "data.n_samples=200",
        "sweep.studies.noise.levels=[1,10,100]",
        *FAST_DE,
    ],
    "polish": [
        "+sweep=noise",
        "sweep.seeds=2",
        "data.n_samples=200",
        "sweep.studies.noise.levels=[0,10]",
        "de.polish=true",
        *FAST_DE,
    ],
    # fits of a measured dataset (three levels and leave-one-out), each refined
    "polish_fits": ["+sweep=identify", "model=linear", "sweep.seeds=2", "de.polish=true", *FAST_DE],
    "ranges": ["+sweep=ranges", "sweep.seeds=4", "data.n_samples=200", *FAST_DE],
    "de_settings": [
        "+sweep=de_settings",
        "sweep.seeds=2",
        "de.generations=10",
        "data.n_samples=200",
        "cluster=sync",
    ],
    "identify": ["+sweep=identify", "model=linear", "sweep.seeds=2", *FAST_DE],
    "experimental": ["+sweep=experimental", "sweep.seeds=2", "data.n_samples=400", *FAST_DE],
    "diagnose": [
        "+sweep=diagnose",
        "model=linear",
        "diagnose.heldout=high",
        "cluster=sync",
        "diagnose.seeds=2",
        "diagnose.generations=15",
        "diagnose.refit_generations=10",
        "diagnose.where_generations=8",
        "de.pop_size=12",
    ],
}
KINDS = ("noise", "ranges", "identify", "experimental", "diagnose")

_CACHE: dict[str, Path] = {}


def linear_levels(path: Path) -> Path:
    """A linear oscillator at three force levels, 300 samples each, 1 % output noise, with units."""
    rng = np.random.default_rng(7)
    model = get_model("linear")
    inputs, outputs = {}, {}
    for label, rms in (("low", 2.0), ("mid", 8.0), ("high", 30.0)):
        u = gaussian_force(300, rms, rng)
        y = model.simulate(np.array([1.0, 20.0, 6680.0]), u, 0.004)
        inputs[label], outputs[label] = u, y + 0.01 * y.std() * rng.standard_normal(y.size)
    ds = make_dataset(
        inputs,
        outputs,
        fs=250.0,
        input_kind="force",
        output_kind="displacement",
        attrs={"input_units": "N", "output_units": "m"},
    )
    save(ds, path)
    return path


def tiny_store(kind: str, tmp_path_factory) -> Path:
    """The output folder of a tiny sweep of ``kind`` (see :data:`SWEEPS`), built on first use."""
    if kind in _CACHE:
        return _CACHE[kind]
    out = tmp_path_factory.mktemp(f"store_{kind}")
    overrides = list(SWEEPS[kind])
    if kind in ("identify", "polish_fits", "diagnose"):
        overrides.append(f"data.path={linear_levels(out.parent / f'{kind}_data.nc')}")
    app = compose_app(overrides, out)
    if kind == "diagnose":
        from pipeline.diagnosis_sweep import run_diagnose

        run_diagnose(app)
    else:
        run(app, progress=False)
    _CACHE[kind] = out
    return out
