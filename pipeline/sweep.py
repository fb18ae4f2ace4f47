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
from tqdm import tqdm

from pipeline.cluster import executor
from pipeline.config import AppConfig, StudyConfig
from pipeline.results import open_results
from pipeline.runner import RunSpec, run_one
from pipeline.schema import STATUS_DONE
from pipeline.store import ResultsStore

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
    m = app.model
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
        data=app.data,
        de=study.de,
        stage=number,
        root_seed=app.seed,
    )
    specs = []
    for noise_kind in study.noise_kinds:
        for nsr in study.levels:
            for seed in range(study.seeds):
                key = run_key(study.name, noise_kind, nsr, number, seed)
                specs.append(replace(base, key=key, noise_kind=noise_kind, nsr=nsr, seed=seed))
    return Stage(study, number, tuple(specs))


def plan(app: AppConfig) -> list[Stage]:
    """Every stage of the sweep, in order; later ranges stages carry placeholder bounds."""
    if app.sweep is None:
        single = StudyConfig("identify", "noise", 1, app.de, ("output",), (0.0,), 1)
        stage = _study_stage(app, single, 1)
        return [Stage(single, 1, (replace(stage.specs[0], seed=app.seed, key="identify/reference"),))]
    stages = []
    for study in app.sweep.studies:
        for number in range(1, study.stages + 1):
            stages.append(_study_stage(app, study, number))
    return stages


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


def open_store(app: AppConfig, stages: list[Stage]) -> ResultsStore:
    """Create the sweep's template store, or reopen it to resume."""
    import json

    specs = [s for st in stages for s in st.specs]
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise ValueError("two runs of the sweep share a key; study names must be unique")
    sizes = {"generation": stages[0].specs[0].de.generations + 1, "member": stages[0].specs[0].de.pop_size}
    for s in specs:
        if s.de.generations + 1 != sizes["generation"] or s.de.pop_size != sizes["member"]:
            raise ValueError("every study of one sweep must use the same de.generations and de.pop_size")
    coords = {
        "run_key": keys,
        "study": [s.study for s in specs],
        "noise_kind": [s.noise_kind for s in specs],
        "nsr": [s.nsr for s in specs],
        "stage": [s.stage for s in specs],
        "seed": [s.seed for s in specs],
        "experiment": [s.experiment for s in specs],
    }
    time_axis = np.arange(app.data.n_samples) / app.data.fs
    attrs = {
        "config": json.dumps(app.resolved, default=str),
        "sweep": app.sweep.name if app.sweep else "identify",
        "model": app.model.name,
        "dt": app.data.dt,
        "substeps": app.data.substeps,
        **_provenance(),
    }
    app.output_dir.mkdir(parents=True, exist_ok=True)
    return ResultsStore.open_or_create(
        app.output_dir / app.store_name, coords, time_axis, sizes, list(app.model.param_names), attrs
    )


def run(app: AppConfig, *, progress: bool = True) -> Path:
    """Run (or resume) every stage of ``app``'s sweep into its store; return the store path.

    Runs already marked done are not recomputed. A run that raises is logged and left pending,
    so rerunning the same command retries it.
    """
    stages = plan(app)
    store = open_store(app, stages)
    index_of = {key: i for i, key in enumerate(s.key for st in stages for s in st.specs)}
    n_total = len(index_of)
    status = store.status()
    n_done = int(np.sum(status == STATUS_DONE))
    if n_done:
        log.info("resuming %s: %d of %d runs already done", store.path, n_done, n_total)
    failures = []
    write_time = 0.0
    start = time.perf_counter()
    with (
        executor(app.cluster) as ex,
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
        for stage in stages:
            specs = stage.specs
            todo_idx = [index_of[s.key] for s in specs if status[index_of[s.key]] != STATUS_DONE]
            if not todo_idx:
                continue
            if stage.study.kind == "ranges" and stage.number > 1:
                lower, upper = _stage_bounds(store.path, app, stage)
                specs = _study_stage(app, stage.study, stage.number, (lower, upper)).specs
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
    elapsed = time.perf_counter() - start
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
