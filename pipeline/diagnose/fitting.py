"""The fitting service the diagnosis runs every DE fit through.

The diagnosis never calls DE itself: it describes each fit as a :class:`FitJob` and hands a batch of
independent jobs to a :data:`FitFn`, which returns one :class:`FitResult` per job in the same order.
:func:`fit_local` runs them serially in this process; a caller can instead ship the batch to Dask
workers (models resolve by name through :func:`pipeline.models.get_model`; :func:`run_fit` is the
pure function a worker calls) and write each result to its store. Jobs and results are plain data
(strings, tuples, numpy arrays), so they pickle.

Each fit minimises the eq. 8 MSE summed over the job's experiments
(:func:`pipeline.objective.summed_cost`) plus the eq. 10 penalty, over the free parameters only.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import xarray as xr

from pipeline.data import Record
from pipeline.data import records as data_records
from pipeline.de import check_settings
from pipeline.models import effects_motion, get_model
from pipeline.objective import check_bounds
from pipeline.polish import polish_accepted
from pipeline.runner import RunSpec, run_one
from pipeline.settings import DataConfig, DEConfig


def job_seed(seed: int, key: str) -> tuple[int, int]:
    """Entropy of a job's ``SeedSequence``: the diagnosis seed and a CRC of the job key.

    Results then depend on the key, never on the order in which a scheduler runs the jobs.
    """
    return (int(seed), zlib.crc32(key.encode()))


@dataclass(frozen=True, eq=False)
class FitJob:
    """One DE fit, described completely by plain data.

    Attributes
    ----------
    key : unique, deterministic name of the fit (``"baseline/linear/s0"``); a store's run key.
    model : registry name (``"linear"``, ``"linear+cubic_stiffness"``).
    param_names : the model's parameter order.
    lower, upper : (P,) search box over every parameter (only the free entries are used).
    free : (P,) boolean mask of the parameters DE searches.
    fixed : (P,) values of the parameters that are not free (free entries ignored).
    experiments : labels of the experiments whose eq. 8 costs are summed.
    pop_size, generations, F, CR, strategy : DE settings (:func:`pipeline.de.differential_evolution`).
    seed : entropy of the job's ``numpy.random.SeedSequence`` (see :func:`job_seed`).
    init : optional (pop_size, n_free) starting population over the free parameters.
    substeps : RK4 steps per sample.
    hold : input hold between samples, one of :data:`pipeline.models.inputs.HOLDS`.
    polish : refine DE's best by bounded least squares on the same cost (:mod:`pipeline.polish`);
        the result is the refined vector where that lowered the cost.
    """

    key: str
    model: str
    param_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    free: np.ndarray
    fixed: np.ndarray
    experiments: tuple[str, ...]
    pop_size: int = 30
    generations: int = 100
    F: float = 0.5
    CR: float = 0.9
    strategy: str = "rand1bin"
    seed: int | tuple[int, ...] = 0
    init: np.ndarray | None = None
    substeps: int = 1
    hold: str = "zoh"
    polish: bool = False

    def __post_init__(self) -> None:
        n = len(self.param_names)
        for name in ("lower", "upper", "fixed"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (n,):
                raise ValueError(f"FitJob {self.key!r}: {name} must have shape ({n},); got {arr.shape}")
            object.__setattr__(self, name, arr)
        free = np.asarray(self.free, dtype=bool)
        if free.shape != (n,) or not free.any():
            raise ValueError(f"FitJob {self.key!r}: free must be a ({n},) mask with a free parameter")
        object.__setattr__(self, "free", free)
        names = [p for p, f in zip(self.param_names, free, strict=True) if f]
        check_bounds(self.lower[free], self.upper[free], names)
        if not self.experiments:
            raise ValueError(f"FitJob {self.key!r}: no experiment to fit on")
        object.__setattr__(self, "experiments", tuple(self.experiments))
        check_settings(self.pop_size, self.generations, self.F, self.CR, self.strategy)
        if self.init is not None:
            init = np.asarray(self.init, dtype=float)
            if init.shape != (self.pop_size, int(free.sum())):
                raise ValueError(
                    f"FitJob {self.key!r}: init must have shape (pop_size, n_free) = "
                    f"({self.pop_size}, {int(free.sum())}); got {init.shape}"
                )
            object.__setattr__(self, "init", init)

    @property
    def n_free(self) -> int:
        return int(self.free.sum())


@dataclass(eq=False)
class FitResult:
    """Outcome of a :class:`FitJob`.

    Attributes
    ----------
    key, model, param_names, experiments : copied from the job.
    best : (P,) full parameter vector of the final estimate (fixed entries filled in): DE's best
        member, or its refinement where the job asked for one and it lowered the cost.
    best_cost : its summed cost (eq. 8 percent summed over the job's experiments, plus penalty).
    de_cost : the cost of DE's own best member (equal to ``best_cost`` unless refined).
    population : (S, P) final population as full vectors; ``costs`` (S,) their costs.
    history : (G+1,) best cost per generation.
    n_evals : cost evaluations (members).
    wall_time : seconds.
    mse : eq. 8 MSE (percent) of ``best`` on every experiment of the dataset, fitted or not.
    """

    key: str
    model: str
    param_names: tuple[str, ...]
    experiments: tuple[str, ...]
    best: np.ndarray
    best_cost: float
    population: np.ndarray
    costs: np.ndarray
    history: np.ndarray
    n_evals: int
    wall_time: float
    mse: dict[str, float] = field(default_factory=dict)
    de_cost: float = float("nan")


#: runs a batch of independent jobs and returns their results in the same order
FitFn = Callable[[Sequence[FitJob]], list[FitResult]]


def run_spec(
    job: FitJob, records, data: DataConfig, *, root_seed: int = 0, key: str | None = None
) -> RunSpec:
    """The :class:`pipeline.runner.RunSpec` of a job: :func:`pipeline.runner.run_one` is the one DE
    path of the package, for the diagnosis as for every sweep.

    Parameters
    ----------
    job : the fit.
    records : every experiment of the dataset as ``(label, input, output)`` or
        :class:`pipeline.data.Record` (:func:`fit_records`: with its sample weights).
    data : sampling settings (``fs``); the job's substeps and input hold override it.
    root_seed : the root of the run's generators; with ``key`` (the job's key by default) it fixes DE.
    """
    labels = [r[0] for r in records]
    missing = [lab for lab in job.experiments if lab not in labels]
    if missing:
        raise ValueError(f"FitJob {job.key!r}: unknown experiment(s) {missing}; the dataset has {labels}")
    model = get_model(job.model)
    if tuple(model.param_names) != tuple(job.param_names):
        raise ValueError(
            f"FitJob {job.key!r}: {job.model} has parameters {model.param_names}, not {job.param_names}"
        )
    init = None
    if job.init is not None:  # a job's start is over its free parameters; a spec's is full
        init = np.broadcast_to(job.fixed, (job.pop_size, job.fixed.size)).copy()
        init[:, job.free] = job.init
    return RunSpec(
        key=key or job.key,
        study="diagnose",
        model=job.model,
        param_names=tuple(job.param_names),
        true_params=tuple(job.fixed),
        lower=tuple(job.lower),
        upper=tuple(job.upper),
        free=tuple(bool(f) for f in job.free),
        data=replace(data, substeps=job.substeps, input_hold=job.hold),
        de=DEConfig(
            pop_size=job.pop_size,
            generations=job.generations,
            F=job.F,
            CR=job.CR,
            strategy=job.strategy,
            polish=job.polish,
        ),
        root_seed=root_seed,
        noise_kind="measured",
        records=tuple(records),
        fit_on=job.experiments,
        experiment="+".join(job.experiments),
        init=init,
    )


#: the variables of a stored run that :func:`result_from_run` reads (``polish_*`` where stored)
RUN_VARIABLES = (
    "best_cost",
    "best_params",
    "polish_cost",
    "polish_params",
    "final_population",
    "final_costs",
    "n_evals",
    "wall_time",
    "mse",
)


def result_from_run(run: xr.Dataset, job: FitJob) -> FitResult:
    """A :class:`FitResult` from one run in the results layout (``run`` selected away), whose
    ``param``, ``member`` and ``generation`` axes may be padded beyond the job's."""
    run = run.sel(param=list(job.param_names))
    history = np.asarray(run.best_cost.values[: job.generations + 1], dtype=float)
    best = np.asarray(run.best_params.values[job.generations], dtype=float)
    cost = float(history[-1])
    if "polish_cost" in run and polish_accepted(cost, float(run.polish_cost)):
        # the runner's final estimate (its mse describes this vector)
        best, cost = np.asarray(run.polish_params.values, dtype=float), float(run.polish_cost)
    return FitResult(
        key=job.key,
        model=job.model,
        param_names=tuple(job.param_names),
        experiments=job.experiments,
        best=best,
        best_cost=cost,
        de_cost=float(history[-1]),
        population=np.asarray(run.final_population.values[: job.pop_size], dtype=float),
        costs=np.asarray(run.final_costs.values[: job.pop_size], dtype=float),
        history=history,
        n_evals=int(run.n_evals),
        wall_time=float(run.wall_time),
        mse={str(e): float(v) for e, v in zip(run.experiment.values, run.mse.values, strict=True)},
    )


def fit_records(dataset: xr.Dataset) -> tuple[Record, ...]:
    """Every experiment of ``dataset`` as the diagnosis fits and scores it: input, output and its
    sample weights (a held-out score window: :func:`pipeline.diagnose.checks.check_diagnosable`
    refuses weighted training experiments), without extra channels (the effect library reads the
    record's input kind alone, as the diagnosis's own predictions do) and simulated once from rest.
    """
    return tuple(Record(r.label, r.input, r.output, weight=r.weight) for r in data_records(dataset))


def run_fit(job: FitJob, dataset: xr.Dataset) -> FitResult:
    """Run one job on ``dataset`` through :func:`pipeline.runner.run_one` (pure: no I/O; all
    randomness from the job's seed and key).

    Parameters
    ----------
    job : the fit.
    dataset : a validated dataset in the layout of :mod:`pipeline.data`.

    Returns
    -------
    FitResult
    """
    records = fit_records(dataset)
    # a motion-driven model reads the record's input kind (displacement or velocity)
    kind = effects_motion.kind_kwargs(job.model, dataset.attrs["input_kind"])
    data = DataConfig(
        kind="file", fs=float(dataset.attrs["fs"]), n_samples=int(dataset.sizes["time"]), **kind
    )
    seed = job.seed[0] if isinstance(job.seed, tuple) else int(job.seed)  # the key supplies the rest
    run = run_one(run_spec(job, records, data, root_seed=seed))
    return result_from_run(run.isel(run=0).assign_coords(experiment=[r[0] for r in records]), job)


def fit_local(dataset: xr.Dataset) -> FitFn:
    """A :data:`FitFn` that runs every job serially in this process with :func:`run_fit`.

    Parameters
    ----------
    dataset : the dataset every job refers to (by experiment label).

    Returns
    -------
    ``fit(jobs) -> [FitResult, ...]``, results in the order of ``jobs``.
    """

    def fit(jobs: Sequence[FitJob]) -> list[FitResult]:
        return [run_fit(job, dataset) for job in jobs]

    return fit
