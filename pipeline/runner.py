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

from pipeline.data import Record
from pipeline.de import differential_evolution
from pipeline.models import get_model
from pipeline.models.base import Model
from pipeline.noise import scaled_noise
from pipeline.objective import SummedCost, full_vectors, penalty, summed_cost
from pipeline.polish import polish, polish_accepted
from pipeline.schema import POLISH_VARIABLES, STATUS_DONE
from pipeline.settings import DataConfig, DEConfig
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
    #: a measured dataset: every experiment as a :class:`pipeline.data.Record` (or a plain
    #: ``(label, input, output)``); None for simulated records
    records: tuple[Record | tuple[str, np.ndarray, np.ndarray], ...] | None = field(
        default=None, compare=False
    )
    #: the experiments a data run is fitted on
    fit_on: tuple[str, ...] = ()
    #: a starting population (S, P) over all of the model's parameters, and the run it came from
    init: np.ndarray | None = field(default=None, compare=False)
    init_from: str = ""
    #: name of the DE setting in a study that compares settings, else ""
    de_setting: str = ""
    #: name of the fit of a ``fits`` study, else ""
    fit: str = ""
    #: per parameter "linear" or "log" (DE's search coordinates, pipeline/search.py); empty: all linear
    scale: tuple[str, ...] = ()
    #: the module of a family outside the package ("" for the package's own), imported by a worker
    model_module: str = ""

    @property
    def model_ref(self) -> str:
        """The one string :func:`pipeline.models.get_model` resolves in any process."""
        return f"{self.model_module}:{self.model}" if self.model_module else self.model

    def get_model(self) -> Model:
        return get_model(self.model, module=self.model_module or None)


def simulated_record(spec: RunSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The measured input, the reference the fit is compared with, and the clean response.

    - ``output``: reference = clean response + output noise at ``nsr`` percent of its std (eq. 14);
    - ``force_disturbance``: the system is also driven by an unmeasured force at ``nsr`` percent of
      the force std; the fit sees the measured force only;
    - ``input_noise``: the measured input carries noise at ``nsr`` percent of the force std.
    """
    model = spec.get_model()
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


def records_cost(
    model: Model,
    records,
    data: DataConfig,
    *,
    full_params: np.ndarray | None = None,
    free: np.ndarray | None = None,
) -> SummedCost:
    """The eq. 8 cost summed over measured ``records`` (:class:`pipeline.data.Record` or plain
    ``(label, input, output)``), every record validated and prepared once: the record's weights,
    extra input channels and periodic flag, and ``data``'s kinds, hold, substeps, periods and
    warm-up. ``cost.parts[i].score(params)`` gives record ``i``'s ``(mse, fit %, rmse)``.
    """
    recs = [r if isinstance(r, Record) else Record(*r) for r in records]
    return summed_cost(
        model,
        [r.input for r in recs],
        [r.output for r in recs],
        data.dt,
        substeps=data.substeps,
        hold=data.input_hold,
        full_params=full_params,
        free=free,
        weights=[r.weight for r in recs],
        channels=[r.channels or None for r in recs],
        periodic=[r.periodic for r in recs],
        input_kind=data.input_kind,
        output_kind=data.output_kind,
        periods=data.periods,
        warmup=data.warmup,
    )


def fit_percent(y: np.ndarray, pred: np.ndarray) -> float:
    """The fit 100 (1 - NRMSE) in percent, NRMSE = ||y - pred|| / ||y - mean(y)||; -inf when the
    prediction is not finite."""
    if not np.all(np.isfinite(pred)):
        return -np.inf
    return float(100.0 * (1.0 - np.linalg.norm(y - pred) / np.linalg.norm(y - np.mean(y))))


def de_rng(spec: RunSpec) -> np.random.Generator:
    return np.random.default_rng([spec.root_seed, _DE_TAG, key_entropy(spec.key)])


def nan_polish(n_params: int) -> dict[str, object]:
    """The polish record of a run that was not refined."""
    return {k: np.full(n_params, np.nan) if "param" in d else np.nan for k, d in POLISH_VARIABLES.items()}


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
    model = spec.get_model()
    free = np.array(spec.free)
    full_true = np.array(spec.true_params)
    lower, upper = np.array(spec.lower), np.array(spec.upper)
    scale = np.array(spec.scale or ("linear",) * free.size)
    if spec.records is None:
        u, ref, clean = simulated_record(spec)
        cost = summed_cost(
            model,
            [u],
            [ref],
            spec.data.dt,
            substeps=spec.data.substeps,
            hold=spec.data.input_hold,
            full_params=full_true,
            free=free,
        )
    else:
        chosen = [r for r in spec.records if r[0] in spec.fit_on]
        cost = records_cost(model, chosen, spec.data, full_params=full_true, free=free)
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
        init=None if spec.init is None else np.asarray(spec.init)[:, free],
        scale=tuple(scale[free]),
    )

    full = lambda x: full_vectors(x, full_true, free)  # noqa: E731 - free vectors to full ones

    refined = nan_polish(full_true.size)
    best = full(res.best)
    if spec.de.polish:
        pol = polish(
            cost.residuals,
            res.best,
            lower[free],
            upper[free],
            scale=tuple(scale[free]),
            cost=cost,
            max_nfev=spec.de.polish_max_nfev,
        )
        refined = {
            "polish_cost": pol.cost,
            "polish_params": full(pol.x),
            "polish_n_evals": pol.n_evals,
            "polish_wall_time": pol.wall_time,
            "polish_status": pol.status,
        }
        if polish_accepted(res.best_cost, pol.cost):
            best = full(pol.x)  # the final estimate, which mse, fit_percent and mse_clean describe
    if spec.records is None:
        records = {
            "input": (("run", "time"), u[None]),
            "reference": (("run", "time"), ref[None]),
            "clean": (("run", "time"), clean[None]),
            "mse_clean": (
                ("run",),
                np.array([float(model.cost(best, u, clean, spec.data.dt, substeps=spec.data.substeps))]),
            ),
        }
    else:
        # the best vector on every experiment, scored as the fit was: its weights (a score window),
        # the steady state of a periodic experiment, the warm-up left out
        scores = np.array([part.score(best) for part in records_cost(model, spec.records, spec.data).parts])
        records = {
            "mse": (("run", "experiment"), scores[None, :, 0]),
            "fit_percent": (("run", "experiment"), scores[None, :, 1]),
            "rmse": (("run", "experiment"), scores[None, :, 2]),
        }
    # a measured system has no known truth: its fixed parameters take their configured values
    stored_truth = full_true if spec.records is None else np.full_like(full_true, np.nan)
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
        ("experiment" if spec.records is None else "fitted_on"): ("run", [spec.experiment]),
        "model": ("run", [spec.model]),
        "init_from": ("run", [spec.init_from]),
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
            # a fixed parameter's box is its value: nothing was searched, so no table flags it on an edge
            "lower": (("run", "param"), one(np.where(free, lower, full_true))),
            "upper": (("run", "param"), one(np.where(free, upper, full_true))),
            "true_params": (("run", "param"), one(stored_truth)),
            "log_search": (("run", "param"), one((scale == "log").astype(float))),
            **{k: (POLISH_VARIABLES[k], one(v)) for k, v in refined.items()},
            **records,
        },
        coords={**run_coords, "param": ("param", list(spec.param_names))},
        attrs={"penalty_at_best": float(penalty(res.best, lower[free], upper[free]))},
    )
