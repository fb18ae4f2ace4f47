"""One identification run: ``run_one(spec) -> xarray.Dataset``. Pure: no Dask, no Hydra, no storage.

Everything random in a run comes from its spec: the excitation from ``data.seed``, the noise
realisation from ``(noise_kind, nsr, seed)`` and the DE generator from the run key, so a run's result
never depends on where or in which order it was computed.
"""

import hashlib
import time
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from pipeline.config import DataConfig, DEConfig
from pipeline.de import differential_evolution
from pipeline.models import get_model
from pipeline.noise import scaled_noise
from pipeline.objective import penalty, summed_cost
from pipeline.schema import STATUS_DONE
from pipeline.signals import gaussian_force

_EXCITATION_TAG = 1
_NOISE_TAG = 2
_DE_TAG = 3


def key_entropy(text: str) -> int:
    """A stable 128-bit integer from a string (Python's ``hash`` is salted per process)."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:16], "little")


@dataclass(frozen=True)
class RunSpec:
    """Everything one DE run needs. ``key`` is unique within a sweep and fixes the DE generator."""

    key: str
    study: str
    model: str
    param_names: tuple[str, ...]
    true_params: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    free: tuple[bool, ...]
    data: DataConfig
    de: DEConfig
    noise_kind: str = "output"
    nsr: float = 0.0
    seed: int = 0
    stage: int = 1
    experiment: str = "simulated"
    root_seed: int = 0
    meta: dict = field(default_factory=dict, compare=False)


def simulated_record(spec: RunSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The measured input, the reference the fit is compared with, and the clean response.

    - ``output``: reference = clean response + output noise at ``nsr`` percent of its std (eq. 14);
    - ``force_disturbance``: the system is also driven by an unmeasured force at ``nsr`` percent of
      the force std; the fit sees the measured force only;
    - ``input_noise``: the measured input carries noise at ``nsr`` percent of the force std.
    """
    model = get_model(spec.model)
    data = spec.data
    true = np.array(spec.true_params)
    excitation_rng = np.random.default_rng([spec.root_seed, _EXCITATION_TAG, data.seed])
    force = gaussian_force(data.n_samples, data.force_rms, excitation_rng)
    clean = model.simulate(true, force, data.dt, substeps=data.substeps)
    noise_rng = np.random.default_rng(
        [spec.root_seed, _NOISE_TAG, key_entropy(spec.noise_kind), key_entropy(f"{spec.nsr:.12g}"), spec.seed]
    )
    if spec.noise_kind == "output":
        return force, clean + scaled_noise(clean, spec.nsr, noise_rng), clean
    if spec.noise_kind == "force_disturbance":
        driven = force + scaled_noise(force, spec.nsr, noise_rng)
        return force, model.simulate(true, driven, data.dt, substeps=data.substeps), clean
    if spec.noise_kind == "input_noise":
        return force + scaled_noise(force, spec.nsr, noise_rng), clean, clean
    raise ValueError(f"unknown noise kind {spec.noise_kind!r}")


def de_rng(spec: RunSpec) -> np.random.Generator:
    return np.random.default_rng([spec.root_seed, _DE_TAG, key_entropy(spec.key)])


def run_one(spec: RunSpec) -> xr.Dataset:
    """Run one DE identification and return it as a one-run dataset in the :mod:`pipeline.schema` layout.

    Parameters
    ----------
    spec : the run.

    Returns
    -------
    xarray.Dataset with dims ``run`` (length 1), ``generation``, ``member``, ``param``, ``time``.
    """
    start = time.perf_counter()
    model = get_model(spec.model)
    u, ref, clean = simulated_record(spec)
    free = np.array(spec.free)
    full_true = np.array(spec.true_params)
    lower, upper = np.array(spec.lower), np.array(spec.upper)
    cost = summed_cost(
        model, [u], [ref], spec.data.dt, substeps=spec.data.substeps, full_params=full_true, free=free
    )
    res = differential_evolution(
        cost,
        lower[free],
        upper[free],
        pop_size=spec.de.pop_size,
        generations=spec.de.generations,
        F=spec.de.F,
        CR=spec.de.CR,
        strategy=spec.de.strategy,
        penalty=spec.de.penalty,
        rng=de_rng(spec),
    )

    def full(x: np.ndarray) -> np.ndarray:
        out = np.broadcast_to(full_true, (*x.shape[:-1], full_true.size)).copy()
        out[..., free] = x
        return out

    best = full(res.best)
    mse_clean = float(model.cost(best, u, clean, spec.data.dt, substeps=spec.data.substeps))
    wall = time.perf_counter() - start
    h = res.history
    one = lambda x: np.asarray(x)[None]  # noqa: E731 - adds the run axis
    run_coords = {
        "run_key": ("run", [spec.key]),
        "study": ("run", [spec.study]),
        "noise_kind": ("run", [spec.noise_kind]),
        "nsr": ("run", [float(spec.nsr)]),
        "stage": ("run", [int(spec.stage)]),
        "seed": ("run", [int(spec.seed)]),
        "experiment": ("run", [spec.experiment]),
        "wall_time": ("run", [wall]),
        "n_evals": ("run", [int(res.n_evals)]),
        "status": ("run", [STATUS_DONE]),
    }
    return xr.Dataset(
        {
            "best_cost": (("run", "generation"), one(h.best_cost)),
            "best_params": (("run", "generation", "param"), one(full(h.best_params))),
            "population": (("run", "generation", "member", "param"), one(full(h.population))),
            "costs": (("run", "generation", "member"), one(h.costs)),
            "final_population": (("run", "member", "param"), one(full(res.population))),
            "final_costs": (("run", "member"), one(res.costs)),
            "lower": (("run", "param"), one(lower)),
            "upper": (("run", "param"), one(upper)),
            "true_params": (("run", "param"), one(full_true)),
            "input": (("run", "time"), one(u)),
            "reference": (("run", "time"), one(ref)),
            "clean": (("run", "time"), one(clean)),
            "mse_clean": (("run",), one(mse_clean)),
        },
        coords={
            **run_coords,
            "param": ("param", list(spec.param_names)),
            "time": ("time", np.arange(u.size) * spec.data.dt),
        },
        attrs={"penalty_at_best": float(penalty(res.best, lower[free], upper[free]))},
    )
