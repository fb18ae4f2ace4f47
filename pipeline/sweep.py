"""Expand a sweep into run specs, run them on an executor, store each as it finishes, resume.

A run's key names its place in the sweep (study, noise kind, level, stage, seed); the key fixes its
DE generator and the (kind, level, seed) triple fixes its noise, so results never depend on
scheduling order. The ``ranges`` study runs its stages in order: stage ``s + 1`` searches the box
``mean +- std`` of the stage-``s`` best vectors read back from the store (eq. 13).
"""

import logging
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from importlib import metadata
from pathlib import Path

import numpy as np
import xarray as xr
from tqdm import tqdm

from pipeline.cluster import executor
from pipeline.config import AppConfig, ConfigError, FitConfig, StudyConfig
from pipeline.data import experiment_arrays
from pipeline.models import get_model
from pipeline.results import open_results
from pipeline.runner import RunSpec, run_one
from pipeline.schema import DATA_VARIABLES, SIMULATED_VARIABLES, STATUS_DONE, VARIABLES
from pipeline.store import ResultsStore, writer_lock

log = logging.getLogger(__name__)

#: the smallest half-width of a reduced range, relative to its centre, so that a stage whose runs
#: all agree still leaves a searchable box
MIN_RELATIVE_HALF_WIDTH = 1e-9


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
    records = tuple((str(lab), u, y) for lab, u, y in experiment_arrays(dataset))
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
    data = replace(app.data, fs=float(dataset.attrs["fs"]), n_samples=int(dataset.sizes["time"]))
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
    ds = open_results(store_path)
    prev = ds.isel(run=((ds.study == stage.study.name) & (ds.stage == stage.number - 1)).values)
    expected = len(stage.specs)
    if prev.sizes["run"] != expected:
        raise RuntimeError(
            f"stage {stage.number - 1} of {stage.study.name!r} has {prev.sizes['run']} of "
            f"{expected} runs done; cannot reduce its range"
        )
    best = prev["best_params"].isel(generation=-1).values
    return reduced_range(best, np.array(app.model.free), prev["lower"].values[0], prev["upper"].values[0])


def _provenance() -> dict[str, str]:
    versions = {}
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
    return {"versions": str(versions), "git_commit": commit, "python": sys.version.split()[0]}


def open_store(app: AppConfig, stages: list[Stage], dataset: xr.Dataset | None = None) -> ResultsStore:
    """Create the sweep's template store, or reopen it to resume."""
    import json

    specs = [s for st in stages for s in st.specs]
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise ValueError("two runs of the sweep share a key; study names must be unique")
    n_gen = specs[0].de.generations + 1
    n_mem = max(s.de.pop_size for s in specs)  # smaller populations leave NaN members
    for s in specs:
        if s.de.generations + 1 != n_gen:
            raise ValueError("every study of one sweep must use the same de.generations")
    on_data = [s.records is not None for s in specs]
    if any(on_data) and not all(on_data):
        raise ValueError("one sweep cannot mix studies of simulated records and of a measured dataset")
    coords = {
        name: [getattr(s, attr) for s in specs]
        for name, attr in (
            ("run_key", "key"),
            ("study", "study"),
            ("noise_kind", "noise_kind"),
            ("nsr", "nsr"),
            ("stage", "stage"),
            ("seed", "seed"),
            ("experiment", "experiment"),
            ("model", "model"),
            ("init_from", "init_from"),
        )
    }
    # the DE settings of every run, so that studies with different settings stay comparable
    coords.update(
        {
            "de_setting": [s.de_setting for s in specs],
            "de_strategy": [s.de.strategy for s in specs],
            "de_F": [s.de.F for s in specs],
            "de_CR": [s.de.CR for s in specs],
            "de_pop_size": [s.de.pop_size for s in specs],
        }
    )
    if all(on_data):  # there ``experiment`` is the dataset's dimension
        coords["fitted_on"] = coords.pop("experiment")
    params: list[str] = []
    for s in specs:  # the union of every model's parameters, in order of first appearance
        params += [p for p in s.param_names if p not in params]
    axes = {
        "generation": np.arange(n_gen),
        "member": np.arange(n_mem),
        "param": np.array(params, dtype="<U32"),
    }
    variables = dict(VARIABLES)
    extra = None
    if dataset is None:
        variables.update(SIMULATED_VARIABLES)
        axes["time"] = np.arange(app.data.n_samples) / app.data.fs
        dt = app.data.dt
    else:
        variables.update(DATA_VARIABLES)
        axes["experiment"] = dataset.experiment.values.astype("<U64")
        axes["time"] = dataset.time.values
        extra = dataset[["input", "output"]].rename(input="data_input", output="data_output")
        extra = extra.assign_coords(experiment=axes["experiment"]).drop_attrs()
        if "n_samples" in dataset.coords:
            extra["data_n_samples"] = ("experiment", dataset["n_samples"].values.astype("int64"))
            extra = extra.drop_vars("n_samples", errors="ignore")
        dt = 1.0 / float(dataset.attrs["fs"])
    attrs = {
        "config": json.dumps(app.resolved, default=str),
        "sweep": app.sweep.name if app.sweep else "identify",
        "model": specs[0].model,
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
        **_provenance(),
    }
    app.output_dir.mkdir(parents=True, exist_ok=True)
    return ResultsStore.open_or_create(app.output_dir / app.store_name, coords, variables, axes, attrs, extra)


def load_dataset(app: AppConfig) -> xr.Dataset | None:
    """The measured dataset the sweep fits, validated, or None for simulated studies."""
    if app.data.kind == "simulated":
        return None
    if app.data.kind == "valve_surrogate":
        from pipeline.surrogate import valve_surrogate

        return valve_surrogate(seed=app.data.seed)
    from pipeline.data import load

    return load(app.data.path, input_kind=app.data.input_kind, output_kind=app.data.output_kind)


def check_models_fit_data(app: AppConfig, dataset: xr.Dataset) -> None:
    """Refuse a model whose input or output kind differs from the dataset's, naming both."""
    for study in app.sweep.studies if app.sweep else ():
        model = get_model((study.model or app.model).name)
        for key in ("input_kind", "output_kind"):
            if getattr(model, key) != dataset.attrs[key]:
                raise ValueError(
                    f"model {model.name!r} takes {key}={getattr(model, key)!r} but the dataset "
                    f"has {key}={dataset.attrs[key]!r}"
                )


def run(app: AppConfig, *, progress: bool = True, stats: dict | None = None) -> Path:
    """Run (or resume) every stage of ``app``'s sweep into its store; return the store path.

    Runs already marked done are not recomputed. A run that raises is logged and left pending,
    so rerunning the same command retries it.
    """
    try:  # everything that can be wrong with the input is found here, before any run is dispatched
        dataset = load_dataset(app)
        if dataset is not None:
            check_models_fit_data(app, dataset)
        stages = plan(app, dataset)
    except (ValueError, FileNotFoundError) as err:
        raise ConfigError(str(err)) from err
    app.output_dir.mkdir(parents=True, exist_ok=True)
    with writer_lock(app.output_dir / app.store_name):
        try:
            store = open_store(app, stages, dataset)
        except ValueError as err:
            raise ConfigError(str(err)) from err
        return _dispatch(app, stages, store, progress, {} if stats is None else stats)


def _dispatch(app: AppConfig, stages: list[Stage], store: ResultsStore, progress: bool, stats: dict) -> Path:
    index_of = {key: i for i, key in enumerate(s.key for st in stages for s in st.specs)}
    n_total = len(index_of)
    status = store.status()
    n_done = int(np.sum(status == STATUS_DONE))
    if n_done:
        log.info("resuming %s: %d of %d runs already done", store.path, n_done, n_total)
    failures = []
    write_time = 0.0
    with (
        executor(app.cluster, sorted({s.model for st in stages for s in st.specs})) as ex,
        tqdm(
            total=n_total,
            initial=n_done,
            desc=app.sweep.name if app.sweep else "identify",
            unit="run",
            disable=not progress,
            file=sys.stderr,
            dynamic_ncols=True,
        ) as bar,
    ):
        if getattr(ex, "dashboard_link", None):
            print(f"Dask dashboard: {ex.dashboard_link}", flush=True)
        start = time.perf_counter()  # from dispatch: the cluster's start-up is not the sweep's work
        for stage in stages:
            specs = stage.specs
            todo_idx = [index_of[s.key] for s in specs if status[index_of[s.key]] != STATUS_DONE]
            if not todo_idx:
                continue
            if stage.study.kind == "ranges" and stage.number > 1:
                lower, upper = _stage_bounds(store.path, app, stage)
                specs = _study_stage(app, stage.study, stage.number, (lower, upper)).specs
            specs = _with_init(store.path, specs)
            by_index = {index_of[s.key]: s for s in specs}
            for batch in ex.map_batches(run_one, [(i, by_index[i]) for i in todo_idx]):
                for index, _, err in batch:
                    if err is not None:
                        failures.append((by_index[index].key, err))
                        log.error("run %s failed: %r", by_index[index].key, err)
                t0 = time.perf_counter()
                store.write_runs([(index, result) for index, result, err in batch if err is None])
                write_time += time.perf_counter() - t0
                bar.update(len(batch))
        elapsed = time.perf_counter() - start  # before the cluster's shutdown
    stats.update(runs=n_total - n_done, elapsed=elapsed, write_time=write_time)
    log.info(
        "%d runs in %.1f s (%.1f %% of it writing the store)",
        n_total - n_done,
        elapsed,
        100 * write_time / max(elapsed, 1e-9),
    )
    if failures:
        raise RuntimeError(
            f"{len(failures)} of {n_total} runs failed (first: {failures[0][0]}: "
            f"{failures[0][1]!r}); rerun the same command to retry them"
        )
    return store.path
