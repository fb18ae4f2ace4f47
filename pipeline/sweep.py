"""Expand a sweep into run specs, run them in blocks on an executor into the store, resume.

A run's key names its place in the sweep (study, noise kind, level, stage, seed); the key fixes its
DE generator and the (kind, level, seed) triple fixes its noise, so results never depend on
scheduling order. The ``ranges`` study runs its stages in order: stage ``s + 1`` searches the box
``mean +- std`` of the stage-``s`` best vectors read back from the store (eq. 13).

One task is one block of consecutive runs (one chunk of every per-run array, see
:mod:`pipeline.store`): the worker runs them and writes them itself, so the driver only creates
the template, tracks which blocks are done and never handles run data. :class:`RunService` is that
path, for every sweep and for the diagnosis.

Order of a sweep, so that a command that is refused changes nothing: the input is validated and the
runs planned; an existing store's identity (everything that determines a run's result) is compared
with the plan's; the cluster is started and must have a worker; only then is the writer lock taken
and the store created or, on resume, verified block by block.
"""

import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from tqdm import tqdm

from pipeline.cluster import executor
from pipeline.data import check_identifiable, describe, resolve_hold
from pipeline.data import records as data_records
from pipeline.databox import resolve as resolve_box
from pipeline.models import get_model
from pipeline.results import open_results
from pipeline.runner import RunSpec, run_one
from pipeline.schema import (
    DATA_VARIABLES,
    FINISHED,
    SIMULATED_VARIABLES,
    STATUS_DONE,
    VARIABLES,
    spec_coords,
    string_array,
)
from pipeline.settings import AppConfig, ConfigError, FitConfig, StudyConfig
from pipeline.store import (
    Layout,
    ResultsStore,
    check_identity,
    check_not_busy,
    write_block,
    writer_lock,
)

log = logging.getLogger(__name__)

#: the smallest half-width of a reduced range, relative to its centre, so that a stage whose runs
#: all agree still leaves a searchable box
MIN_RELATIVE_HALF_WIDTH = 1e-9


class SweepInterrupted(RuntimeError):
    """Ctrl-C: the cluster is closed, every block written so far is kept; rerun to resume."""


@dataclass(frozen=True)
class Stage:
    """One batch of runs that may start together; later stages of a study wait for earlier ones."""

    study: StudyConfig
    number: int
    specs: tuple[RunSpec, ...]


def run_key(study: str, noise_kind: str, nsr: float, stage: int, seed: int) -> str:
    return f"{study}/{noise_kind}/nsr={nsr:g}/stage={stage}/seed={seed:04d}"


def _study_stage(
    app: AppConfig, study: StudyConfig, number: int, bounds: tuple[np.ndarray, np.ndarray] | None = None
) -> Stage:
    m = study.model or app.model
    lower, upper = bounds if bounds is not None else (m.lower, m.upper)
    base = RunSpec(
        key="",
        study=study.name,
        model=m.name,
        param_names=m.param_names,
        true_params=m.reference,
        lower=tuple(map(float, lower)),
        upper=tuple(map(float, upper)),
        free=m.free,
        scale=m.scale,
        data=app.data,
        de=study.de,
        stage=number,
        root_seed=app.seed,
        model_module=m.module,
    )
    specs = []
    for setting, de in study.settings or (("", study.de),):
        for noise_kind in study.noise_kinds:
            for nsr in study.levels:
                for seed in range(study.seeds):
                    key = run_key(study.name, noise_kind, nsr, number, seed)
                    if setting:
                        key = f"{study.name}/{setting}/seed={seed:04d}"
                    specs.append(
                        replace(
                            base,
                            key=key,
                            noise_kind=noise_kind,
                            nsr=nsr,
                            seed=seed,
                            de=de,
                            de_setting=setting,
                        )
                    )
    return Stage(study, number, tuple(specs))


def plan(app: AppConfig, dataset: xr.Dataset | None = None) -> list[Stage]:
    """Every stage of the sweep, in order; later ranges stages carry placeholder bounds, and fits
    started from another fit's population carry no population yet."""
    if app.sweep is None:
        if dataset is not None:
            raise ValueError(
                f"data.kind={app.data.kind!r}: a measured dataset is identified with "
                "+sweep=identify (or +sweep=experimental); plain `python -m pipeline` "
                "identifies the paper's simulated system"
            )
        single = StudyConfig("identify", "noise", 1, app.de, ("output",), (0.0,), 1)
        stage = _study_stage(app, single, 1)
        return [Stage(single, 1, (replace(stage.specs[0], seed=app.seed, key="identify/reference"),))]
    stages = []
    for study in app.sweep.studies:
        if study.kind == "fits":
            stages.extend(_fit_stages(app, study, dataset))
            continue
        for number in range(1, study.stages + 1):
            stages.append(_study_stage(app, study, number))
    return stages


def _fit_list(study: StudyConfig, labels: list[str]) -> list[FitConfig]:
    """The study's fits, "all" resolved, plus the leave-one-experiment-out fits when asked for."""
    fits = [replace(f, on=tuple(labels) if f.on == ("all",) else f.on) for f in study.fits]
    if study.leave_one_out:
        if len(labels) < 2:
            raise ValueError("leave-one-experiment-out needs at least two experiments")
        if not fits:
            fits.append(FitConfig("all", tuple(labels)))
        fits += [FitConfig(f"without_{e}", tuple(x for x in labels if x != e)) for e in labels]
    for f in fits:
        unknown = [e for e in f.on if e not in labels]
        if unknown:
            raise ValueError(
                f"fit {f.name!r} of study {study.name!r} names experiments {unknown} that the "
                f"dataset lacks; it has {labels}"
            )
    return fits


def fit_key(study: str, fit: str, seed: int) -> str:
    return f"{study}/{fit}/seed={seed:04d}"


def _fit_stages(app: AppConfig, study: StudyConfig, dataset: xr.Dataset | None) -> list[Stage]:
    """Fits of a measured dataset; a fit started from another fit's final population runs one
    stage after it."""
    if dataset is None:
        raise ValueError(f"study {study.name!r} fits a dataset: give data.path=FILE")
    records = tuple(data_records(dataset))
    labels = [r[0] for r in records]
    fits = _fit_list(study, labels)
    by_name = {f.name: f for f in fits}
    depth: dict[str, int] = {}

    def stage_of(f: FitConfig, seen: tuple[str, ...] = ()) -> int:
        if f.name in seen:
            raise ValueError(f"fits of study {study.name!r} start from each other in a cycle: {seen}")
        if f.name not in depth:
            depth[f.name] = 1 if f.init is None else 1 + stage_of(by_name[f.init], (*seen, f.name))
        return depth[f.name]

    m = study.model or app.model
    data = replace(
        app.data,
        fs=float(dataset.attrs["fs"]),
        n_samples=int(dataset.sizes["time"]),
        input_kind=str(dataset.attrs["input_kind"]),
        output_kind=str(dataset.attrs["output_kind"]),
    )
    base = RunSpec(
        key="",
        study=study.name,
        model=m.name,
        param_names=m.param_names,
        true_params=m.reference,
        lower=m.lower,
        upper=m.upper,
        free=m.free,
        scale=m.scale,
        data=data,
        de=study.de,
        root_seed=app.seed,
        noise_kind="measured",
        records=records,
        model_module=m.module,
    )
    stages: dict[int, list[RunSpec]] = {}
    for f in fits:
        number = stage_of(f)
        for seed in range(study.seeds):
            stages.setdefault(number, []).append(
                replace(
                    base,
                    key=fit_key(study.name, f.name, seed),
                    stage=number,
                    seed=seed,
                    fit_on=f.on,
                    experiment="+".join(f.on),
                    fit=f.name,
                    init_from="" if f.init is None else fit_key(study.name, f.init, seed),
                )
            )
    return [Stage(study, n, tuple(stages[n])) for n in sorted(stages)]


def _with_init(store_path: Path, specs: tuple[RunSpec, ...]) -> tuple[RunSpec, ...]:
    """Give each spec that starts from another run's final population that population."""
    if not any(s.init_from for s in specs):
        return specs
    ds = open_results(store_path)
    out = []
    for s in specs:
        if not s.init_from:
            out.append(s)
            continue
        if s.init_from not in ds.run.values:
            raise RuntimeError(f"run {s.key} starts from {s.init_from}, which is not done")
        pop = ds.final_population.sel(run=s.init_from, param=list(s.param_names)).values
        if not np.all(np.isfinite(pop)):
            raise ValueError(
                f"run {s.key} cannot start from {s.init_from}: that run's model lacks some "
                f"of the parameters {list(s.param_names)}"
            )
        out.append(replace(s, init=pop))
    return tuple(out)


def reduced_range(best: np.ndarray, free: np.ndarray, lower: np.ndarray, upper: np.ndarray):
    """Eq. 13: the box ``mean +- std`` over runs of the best vectors ``best (runs, D)``; fixed
    parameters keep their box."""
    mean = best.mean(axis=0)
    half = np.maximum(best.std(axis=0, ddof=1), MIN_RELATIVE_HALF_WIDTH * np.abs(mean))
    new_lower = np.where(free, mean - half, lower)
    new_upper = np.where(free, mean + half, upper)
    return new_lower, new_upper


def _stage_bounds(store_path: Path, app: AppConfig, stage: Stage) -> tuple[np.ndarray, np.ndarray]:
    """The box of a ranges stage: eq. 13 over the best vectors of the previous stage's runs that
    did not diverge."""
    ds = open_results(store_path)
    prev = ds.isel(run=((ds.study == stage.study.name) & (ds.stage == stage.number - 1)).values)
    expected = len(stage.specs)
    if prev.sizes["run"] != expected:
        raise RuntimeError(
            f"stage {stage.number - 1} of {stage.study.name!r} has {prev.sizes['run']} of "
            f"{expected} runs done; cannot reduce its range"
        )
    done = prev.isel(run=(prev.status == STATUS_DONE).values)
    if done.sizes["run"] < 2:
        raise RuntimeError(
            f"stage {stage.number - 1} of {stage.study.name!r} has {done.sizes['run']} runs that did not "
            "diverge; the range reduction (eq. 13) needs at least 2"
        )
    best = done["best_params"].isel(generation=-1).values
    return reduced_range(best, np.array(app.model.free), done["lower"].values[0], done["upper"].values[0])


# ---------------------------------------------------------------- identity and provenance


def _flatten(tree: Any, prefix: str) -> dict[str, Any]:
    """Dotted keys of nested mappings; anything else (lists included) is a value."""
    if isinstance(tree, dict):
        out: dict[str, Any] = {}
        for k, v in tree.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(tree, tuple | list):
        return {prefix: [_plain(v) for v in tree]}
    return {prefix: _plain(tree)}


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return {k: _plain(v) for k, v in dataclasses.asdict(value).items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def dataset_digest(dataset: xr.Dataset) -> str:
    """SHA-256 of what a run sees of a dataset: its signals, labels, time axis, lengths and kinds
    (a file moved or converted to another format keeps its digest; one changed sample does not)."""
    h = hashlib.sha256()
    for name in ("input", "output", "time", "experiment", "n_samples"):
        if name in dataset.variables:
            values = dataset[name].values
            h.update(name.encode())
            h.update(str(values.dtype.kind).encode())
            h.update(
                np.ascontiguousarray(values.astype(str) if values.dtype.kind in "OUS" else values).tobytes()
            )
    for key in ("fs", "input_kind", "output_kind"):
        h.update(f"{key}={dataset.attrs.get(key)!r}".encode())
    return h.hexdigest()


#: the version of the diagnosis's protocol (pipeline.diagnose.core); raise it when the rules that
#: produce a diagnosis's fits change, so that an older diagnosis folder is refused, not resumed
DIAGNOSIS_PROTOCOL = 4


def identity(app: AppConfig, dataset: xr.Dataset | None = None, keys: Sequence[str] | None = None) -> dict:
    """Everything that determines the runs' results, as flat dotted keys (the command line's
    names where there is one): the resolved DE settings, the root seed, the model with its bounds,
    free flags and scales, the data settings (input hold, substeps, noise, ...) and a content hash
    of the dataset, every study as it will run (its own DE settings, seeds, levels, model), the
    diagnosis settings, and the run keys. The cluster and the store's name are not in it."""
    out: dict[str, Any] = {}
    if dataset is not None:
        # first: a data box (pipeline.databox) follows the data, so a changed record is named as such
        out["data.content_sha256"] = dataset_digest(dataset)
    out.update(_flatten(_plain(app.de), "de"))
    m = app.model
    out["model.name"] = m.name
    for field, values in _plain(m).items():
        if isinstance(values, list) and len(values) == len(m.param_names) and field != "param_names":
            for p, v in zip(m.param_names, values, strict=True):
                out[f"model.params.{p}.{field}"] = v
    out.update(_flatten({k: v for k, v in _plain(app.data).items() if k != "path"}, "data"))
    out["seed"] = app.seed
    if app.sweep is not None:
        out["sweep.name"] = app.sweep.name
        for study in app.sweep.studies:
            out.update(_flatten(_plain(study), f"sweep.studies.{study.name}"))
    if app.diagnose is not None:
        out.update(_flatten(_plain(app.diagnose), "diagnose"))
        # the diagnosis's own rules (choice on training data, polished and continued fits, step
        # checks): a store made under other rules holds other fits under the same keys
        out["diagnose.protocol"] = DIAGNOSIS_PROTOCOL
    if keys is not None:
        out["runs.count"] = len(keys)
        out["runs.sha256"] = hashlib.sha256("\n".join(keys).encode()).hexdigest()
    return out


def _command() -> str:
    args = sys.argv[1:]
    name = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python"
    return " ".join(["pipeline" if name in ("__main__.py", "pipeline") else name, *args])


def provenance() -> dict[str, str]:
    """Versions, commit and command as JSON attributes (``versions``, ``provenance``)."""
    from pipeline import __version__

    versions = {"pipeline": __version__, "python": sys.version.split()[0]}
    for pkg in ("numpy", "numba", "scipy", "dask", "distributed", "xarray", "zarr", "hydra-core"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "absent"
    try:
        commit = (
            subprocess.run(
                ["git", "rev-parse", "HEAD"],
                capture_output=True,
                text=True,
                cwd=Path(__file__).parent,
                timeout=5,
            ).stdout.strip()
            or "unknown"
        )
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    prov = {
        "git_commit": commit,
        "command": _command(),
        "host": platform.node(),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "versions": versions,
    }
    return {"versions": json.dumps(versions), "provenance": json.dumps(prov), "git_commit": commit}


def store_attrs(
    app: AppConfig, model: str, dt: float, ident: dict, dataset: xr.Dataset | None = None
) -> dict[str, Any]:
    """The dataset attributes of a new store: CF ``title`` and ``history``, the resolved config and
    the identity as JSON, provenance, and what tables need to resimulate (model, dt, substeps)."""
    name = app.sweep.name if app.sweep else "identify"
    prov = provenance()
    created = json.loads(prov["provenance"])["created"]
    return {
        "title": f"pipeline results: {name} ({model})",
        "history": f"{created} {_command()}",
        "sweep": name,
        "model": model,
        "dt": dt,
        "substeps": app.data.substeps,
        "input_hold": app.data.input_hold,
        **(
            {
                k: dataset.attrs[k]
                for k in ("input_kind", "output_kind", "input_units", "output_units")
                if k in dataset.attrs
            }
            if dataset is not None
            else {}
        ),
        **(
            {
                # what the fits tables' notes say of their scores: steady-state and warm-up figures
                "periodic_experiments": json.dumps(
                    [
                        str(e)
                        for e, p in zip(dataset.experiment.values, dataset["periodic"].values, strict=True)
                        if p
                    ]
                ),
                "periods": app.data.periods,
                "warmup": app.data.warmup,
            }
            if dataset is not None and "periodic" in dataset.coords
            else {"warmup": app.data.warmup}
            if dataset is not None
            else {}
        ),
        "config": json.dumps(app.resolved, default=str),
        # where each parameter's box came from (pipeline.databox): data, user or model
        **(
            {"search_box": json.dumps(dict(zip(app.model.param_names, app.model.box_source, strict=True)))}
            if app.model.box_source
            else {}
        ),
        "identity": json.dumps(ident),
        **prov,
    }


def dataset_extra(dataset: xr.Dataset) -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
    """A measured dataset as stored once beside its fits: ``data_input``, ``data_output`` and the
    experiments' lengths."""
    extra = {
        "data_input": (("experiment", "time"), dataset["input"].values),
        "data_output": (("experiment", "time"), dataset["output"].values),
    }
    if "n_samples" in dataset.variables:
        extra["data_n_samples"] = (("experiment",), dataset["n_samples"].values.astype("int64"))
    return extra


# ---------------------------------------------------------------- the store's plan


#: tasks per worker a sweep is cut into at least, so that no worker idles long at the end
TASKS_PER_WORKER = 8
#: runs per block once each worker still gets four tasks: at most one file per 50 runs per array
MIN_BLOCK = 50
#: tasks per worker below which blocks are not grown to :data:`MIN_BLOCK` runs
MIN_TASKS_PER_WORKER = 4
#: the largest uncompressed chunk of any array (memory of a task, granularity of reading)
MAX_CHUNK_BYTES = 32 * 2**20


def block_size(runs_per_stage: float, n_workers: int, row_bytes: int) -> int:
    """Runs per block (one task, one chunk along ``run``).

    ``B = min(cap, max(ceil(R / (8 W)), min(50, ceil(R / (4 W)))))`` for ``R`` runs per stage and
    ``W`` workers: at least 8 tasks per worker for load balance, but at least 50 runs per block as
    long as every worker still gets four tasks; ``cap`` keeps the largest chunk within 32 MiB.
    """
    w = max(1, n_workers)
    balance = math.ceil(runs_per_stage / (TASKS_PER_WORKER * w))
    floor = min(MIN_BLOCK, math.ceil(runs_per_stage / (MIN_TASKS_PER_WORKER * w)))
    cap = max(1, MAX_CHUNK_BYTES // max(row_bytes, 1))
    return max(1, min(cap, max(balance, floor)))


@dataclass
class StorePlan:
    """What a new store holds before any run: run coordinates, variables, axes, dataset, attrs."""

    coords: dict[str, np.ndarray]
    variables: dict[str, tuple[str, ...]]
    axes: dict[str, np.ndarray]
    extra: dict[str, tuple[tuple[str, ...], np.ndarray]]
    attrs: dict[str, Any]
    kinds: tuple[str | None, str | None]

    def row_bytes(self) -> int:
        """Bytes of one run's row of the largest variable."""
        sizes = {d: len(v) for d, v in self.axes.items()}
        return 8 * max(math.prod(sizes[d] for d in dims[1:]) for dims in self.variables.values())

    def expected(self) -> dict[str, np.ndarray]:
        """The arrays the driver writes, as they must read back."""
        out = {**self.coords}
        out.update({d: np.asarray(v) for d, v in self.axes.items()})
        out.update({n: np.asarray(v) for n, (_, v) in self.extra.items()})
        return out

    def create(self, path: Path, block: int) -> ResultsStore:
        return ResultsStore.create(
            path,
            coords=self.coords,
            variables=self.variables,
            axes=self.axes,
            attrs=self.attrs,
            block=block,
            extra=self.extra,
            kinds=self.kinds,
        )


def plan_store(app: AppConfig, stages: list[Stage], dataset: xr.Dataset | None, ident: dict) -> StorePlan:
    """The template of the sweep's store."""
    specs = [s for st in stages for s in st.specs]
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ValueError(f"two runs of the sweep share the key {dup!r}")
    n_gen = specs[0].de.generations + 1
    n_mem = max(s.de.pop_size for s in specs)  # smaller populations leave NaN members
    for s in specs:
        if s.de.generations + 1 != n_gen:
            raise ValueError("every study of one sweep must use the same de.generations")
    on_data = [s.records is not None for s in specs]
    if any(on_data) and not all(on_data):
        raise ValueError("one sweep cannot mix studies of simulated records and of a measured dataset")
    params: list[str] = []
    for s in specs:  # the union of every model's parameters, in order of first appearance
        params += [p for p in s.param_names if p not in params]
    axes = {
        "generation": np.arange(n_gen),
        "member": np.arange(n_mem),
        "param": string_array(params),
    }
    variables = dict(VARIABLES)
    extra = {}
    model = get_model(specs[0].model)
    kinds = (model.input_kind, model.output_kind)
    if dataset is None:
        variables.update(SIMULATED_VARIABLES)
        axes["time"] = np.arange(app.data.n_samples) / app.data.fs
        dt = app.data.dt
    else:
        variables.update(DATA_VARIABLES)
        axes["experiment"] = string_array(dataset.experiment.values)
        axes["time"] = dataset.time.values
        extra = dataset_extra(dataset)
        dt = 1.0 / float(dataset.attrs["fs"])
        kinds = (dataset.attrs["input_kind"], dataset.attrs["output_kind"])
    return StorePlan(
        coords=spec_coords(specs, on_data=all(on_data)),
        variables=variables,
        axes=axes,
        extra=extra,
        attrs=store_attrs(app, specs[0].model, dt, ident, dataset),
        kinds=kinds,
    )


def open_or_create(
    path: Path, store_plan: StorePlan, ident: dict, runs_per_stage: float, n_workers: int, map_fn=None
) -> ResultsStore:
    """Create the store, or reopen it to resume: its identity checked (again: another process may
    have created it meanwhile), its template repaired, every finished block verified and any
    damaged one marked pending, naming the file."""
    if not path.exists():
        return store_plan.create(path, block_size(runs_per_stage, n_workers, store_plan.row_bytes()))
    check_identity(path, ident)
    store = ResultsStore(path)
    for name in store.check_template(store_plan.expected()):
        log.warning("%s was damaged and has been rewritten from the plan", path / name)
    verify(store, map_fn)
    return store


def verify(store: ResultsStore, map_fn=None) -> int:
    """Mark pending every finished run whose block fails verification (on the executor's workers
    when ``map_fn`` is its ``map``); return how many."""
    status, damage = store.status()
    damage += store.verify(status, map_fn)
    rows = sorted({r for d in damage for r in d.rows})
    for d in damage:
        log.warning(
            "%s is damaged (%s): its %d run(s) will be recomputed", store.path / d.file, d.reason, len(d.rows)
        )
    if rows:
        store.mark_pending(rows)
    return len(rows)


# ---------------------------------------------------------------- running blocks


@dataclass(frozen=True)
class BlockOutcome:
    """What a block's task returns to the driver: counts and timings only."""

    rows: tuple[int, ...]
    done: int
    diverged: tuple[str, ...]
    failures: tuple[tuple[str, str], ...]
    run_seconds: float
    write_seconds: float
    #: wall-clock start and end of the task (``time.time()``, for timelines across processes)
    started: float = 0.0
    finished: float = 0.0


def run_block(layout: Layout, rows: tuple[int, ...], specs: Sequence[RunSpec]) -> BlockOutcome:
    """The task of one block: run every spec, then write them all into their rows of the store,
    ``status`` last. A run that raises is reported and left pending; the others are stored."""
    started = time.time()
    start = time.perf_counter()
    runs, failures = [], []
    for spec in specs:
        try:
            runs.append(run_one(spec))
        except Exception as err:
            runs.append(None)
            failures.append((spec.key, repr(err)))
    ran = time.perf_counter()
    written = write_block(layout, rows, runs)
    return BlockOutcome(
        rows=tuple(rows),
        done=written.done,
        diverged=written.diverged,
        failures=tuple(failures),
        run_seconds=ran - start,
        write_seconds=written.write_seconds,
        started=started,
        finished=time.time(),
    )


class RunService:
    """Runs specs into their rows of a store on an executor, one task per block: the one path of
    every sweep and of the diagnosis.

    Parameters
    ----------
    store : the store whose rows the specs fill (created, and verified on resume).
    ex : an executor from :func:`pipeline.cluster.executor`.
    bar : an optional progress bar, advanced as each block is stored.
    """

    def __init__(self, store: ResultsStore, ex, bar: tqdm | None = None):
        self.store, self.ex, self.bar = store, ex, bar
        self.layout = store.layout()
        self.runs = self.tasks = 0
        self.run_time = self.write_time = 0.0
        self.diverged: list[str] = []
        self.failures: list[tuple[str, str]] = []
        #: (rows, worker-side start, end) of every block, for timelines
        self.timeline: list[tuple[tuple[int, ...], float, float]] = []

    def run(self, items: Sequence[tuple[int, RunSpec]]) -> None:
        """Run ``(row, spec)`` pairs and store them; returns once all are stored (or failed).

        The rows are grouped by block; no two tasks of one call share a block, and a block that
        earlier calls wrote in part is completed only now, after they returned.
        """
        by_row = dict(items)
        tasks = [
            (self.layout, tuple(rows), [by_row[r] for r in rows])
            for rows in self.store.blocks_of(list(by_row)).values()
        ]
        for index, out, err in self.ex.map(run_block, tasks):
            rows = tasks[index][1]
            self.tasks += 1
            if err is not None:  # the task itself failed: its runs stay pending
                self.failures += [(by_row[r].key, repr(err)) for r in rows]
                log.error("block of runs %d-%d failed: %r", rows[0], rows[-1], err)
            else:
                self.runs += out.done
                self.run_time += out.run_seconds
                self.write_time += out.write_seconds
                self.diverged += out.diverged
                self.failures += out.failures
                self.timeline.append((out.rows, out.started, out.finished))
                for key, msg in out.failures:
                    log.error("run %s failed: %s", key, msg)
            if self.bar is not None:
                self.bar.update(len(rows))

    def write_share(self) -> float:
        """The share of the workers' time spent writing the store."""
        return self.write_time / max(self.run_time + self.write_time, 1e-12)


# ---------------------------------------------------------------- the sweep


def load_dataset(app: AppConfig) -> xr.Dataset | None:
    """The measured dataset the sweep fits, validated, or None for simulated studies."""
    if app.data.kind == "simulated":
        return None
    if app.data.kind == "valve_surrogate":
        from pipeline.surrogate import valve_surrogate

        return valve_surrogate(seed=app.data.seed)
    from pipeline.data import load

    return load(
        app.data.path,
        input_kind=app.data.input_kind,
        output_kind=app.data.output_kind,
        input_channels=app.data.input_channels,
    )


def check_models_fit_data(app: AppConfig, dataset: xr.Dataset) -> None:
    """Refuse a dataset nothing can be identified from, and a model that cannot be fitted on it
    (its kinds, channels or lengths), naming what differs."""
    check_identifiable(dataset)
    info = describe(dataset)
    for study in app.sweep.studies if app.sweep else ():
        m = study.model or app.model
        get_model(m.name, module=m.module or None).check_data(**info)


def run(
    app: AppConfig,
    *,
    progress: bool = True,
    stats: dict | None = None,
    on_accept: Callable[[], None] | None = None,
) -> Path:
    """Run (or resume) every stage of ``app``'s sweep into its store; return the store path.

    Runs already finished (and verified) are not recomputed. A run that raises is logged and left
    pending, so rerunning the same command retries it. ``on_accept`` is called once the sweep is
    accepted: the store is locked and open, before any run is dispatched (the app writes its
    provenance then).

    Raises
    ------
    ConfigError
        for bad input, before anything is created.
    StoreError
        if the store belongs to other settings, is foreign, or is being written; it is left untouched.
    ClusterError
        if the cluster has no scheduler or no worker; nothing is created.
    SweepInterrupted
        on Ctrl-C, once the cluster is closed; the blocks stored so far are kept.
    """
    stats = {} if stats is None else stats
    t0 = time.perf_counter()
    try:  # everything that can be wrong with the input is found here, before anything is created
        dataset = load_dataset(app)
        app = replace(app, data=replace(app.data, input_hold=resolve_hold(app.data.input_hold, dataset)))
        if dataset is not None:
            check_models_fit_data(app, dataset)
            app = resolve_box(app, dataset)  # the data box where the user set no bounds
        stages = plan(app, dataset)
        keys = [s.key for st in stages for s in st.specs]
        ident = identity(app, dataset, keys)
        store_plan = plan_store(app, stages, dataset, ident)
    except (ValueError, FileNotFoundError) as err:
        raise ConfigError(str(err)) from err
    path = app.output_dir / app.store_name
    if path.exists():
        check_identity(path, ident)
    check_not_busy(path)
    stats["plan_seconds"] = time.perf_counter() - t0
    try:
        t1 = time.perf_counter()
        with executor(app.cluster, sorted({s.model_ref for st in stages for s in st.specs})) as ex:
            stats["cluster_seconds"] = time.perf_counter() - t1
            path.parent.mkdir(parents=True, exist_ok=True)
            with writer_lock(path):
                t2 = time.perf_counter()
                store = open_or_create(path, store_plan, ident, len(keys) / len(stages), ex.n_workers, ex.map)
                stats["open_seconds"] = time.perf_counter() - t2
                if on_accept is not None:
                    on_accept()
                _dispatch(app, stages, store, ex, progress, stats)
    except KeyboardInterrupt:
        stored = 0
        if path.exists():  # read back: blocks running at Ctrl-C may have been stored since
            with contextlib.suppress(Exception):
                stored = int(np.isin(ResultsStore(path, mode="r").status()[0], FINISHED).sum())
        raise SweepInterrupted(
            f"interrupted: {stored} of {len(keys)} runs are stored in {path}; rerun the same command "
            "to resume"
        ) from None
    return path


def _dispatch(
    app: AppConfig,
    stages: list[Stage],
    store: ResultsStore,
    ex,
    progress: bool,
    stats: dict,
) -> None:
    index_of = {key: i for i, key in enumerate(s.key for st in stages for s in st.specs)}
    n_total = len(index_of)
    status, _ = store.status()
    n_done = int(np.isin(status, FINISHED).sum())
    if n_done:
        log.info("resuming %s: %d of %d runs already done", store.path, n_done, n_total)
    with tqdm(
        total=n_total,
        initial=n_done,
        desc=app.sweep.name if app.sweep else "identify",
        unit="run",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
    ) as bar:
        if getattr(ex, "dashboard_link", None) and progress:
            print(f"Dask dashboard: {ex.dashboard_link}", flush=True)
        service = RunService(store, ex, bar)
        start = time.perf_counter()  # from dispatch: the cluster's start-up is not the sweep's work
        dispatched = time.time()
        for stage in stages:
            specs = stage.specs
            todo = [index_of[s.key] for s in specs if status[index_of[s.key]] not in FINISHED]
            if not todo:
                continue
            if stage.study.kind == "ranges" and stage.number > 1:
                lower, upper = _stage_bounds(store.path, app, stage)
                specs = _study_stage(app, stage.study, stage.number, (lower, upper)).specs
            specs = _with_init(store.path, specs)
            by_index = {index_of[s.key]: s for s in specs}
            service.run([(i, by_index[i]) for i in todo])
        elapsed = time.perf_counter() - start
    t = time.perf_counter()
    if service.tasks:
        store.set_attrs(history=f"{store.attrs['history']}\n{_now()} {_command()}: {service.runs} runs")
    if service.tasks or not (store.path / ".zmetadata").exists():
        store.finish()
    stats.update(
        runs=service.runs,
        tasks=service.tasks,
        block=store.block,
        workers=ex.n_workers,
        elapsed=elapsed,
        run_time=service.run_time,
        write_time=service.write_time,
        write_share=service.write_share(),
        diverged=list(service.diverged),
        timeline=[(rows[0], a - dispatched, b - dispatched) for rows, a, b in service.timeline],
        finish_seconds=time.perf_counter() - t,
    )
    diverged = ""
    if service.diverged:
        shown = ", ".join(service.diverged[:3]) + (", ..." if len(service.diverged) > 3 else "")
        diverged = f"; {len(service.diverged)} diverged (non-finite best cost): {shown}"
    log.info(
        "%d runs in %.1f s (%.1f %% of it writing the store)%s",
        service.runs,
        elapsed,
        100 * service.write_share(),
        diverged,
    )
    if service.failures:
        key, msg = service.failures[0]
        raise RuntimeError(
            f"{len(service.failures)} of {n_total} runs failed (first: {key}: {msg}); "
            "rerun the same command to retry them"
        )


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
