"""``+sweep=diagnose`` and ``+sweep=blind``: the gap diagnosis on an executor, every DE fit stored.

The diagnosis (:func:`pipeline.diagnose.core.diagnose`) decides its fits as it goes (baseline seeds,
the experiment matrix, refits of the best-ranked effects), and hands each batch to a fitting
service. :class:`StoreFitter` is that service here: it turns each job into a run spec, runs the
batch on the sweep's executor through :func:`pipeline.runner.run_one` (the one DE path of the
package), appends the runs to ``results.zarr`` and writes each as it finishes. A job whose key is
already done in the store is read back instead of recomputed, so rerunning the command resumes it.
"""

import json
import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import xarray as xr

from pipeline.cluster import executor
from pipeline.config import AppConfig, ConfigError
from pipeline.data import experiment_arrays
from pipeline.diagnose.fitting import FitJob, FitResult, result_from_run, run_spec
from pipeline.models import effects
from pipeline.runner import RunSpec, run_one
from pipeline.schema import DATA_VARIABLES, STATUS_DONE, VARIABLES
from pipeline.store import ResultsStore, writer_lock
from pipeline.sweep import _provenance, load_dataset

log = logging.getLogger(__name__)


def parameter_union(nominal: str) -> list[str]:
    """Every parameter any augmentation of ``nominal`` can have: the store's ``param`` axis."""
    family = effects.FAMILIES[nominal]
    names = list(family.nominal_params)
    for effect in family.effects:
        names += [p for p in effects.param_names(nominal, (effect,)) if p not in names]
    return names


class StoreFitter:
    """A :data:`pipeline.diagnose.fitting.FitFn` that runs jobs on ``ex`` and keeps them in a store.

    Parameters
    ----------
    path : the ``results.zarr`` to create or extend.
    app : the resolved configuration (data settings, root seed, provenance).
    dataset : the dataset every job refers to; stored once with the template.
    ex : an executor from :func:`pipeline.cluster.executor`.
    generations, pop_size : the largest history and population of any job (the store's axes).
    prefix : prepended to every job key in the store (several diagnoses in one store).
    """

    def __init__(
        self,
        path: Path,
        app: AppConfig,
        dataset: xr.Dataset,
        ex,
        *,
        generations: int,
        pop_size: int,
        prefix: str = "",
    ):
        self.path, self.app, self.dataset, self.ex, self.prefix = Path(path), app, dataset, ex, prefix
        self.records = tuple((str(lab), u, y) for lab, u, y in experiment_arrays(dataset))
        self.data = replace(app.data, fs=float(dataset.attrs["fs"]), n_samples=int(dataset.sizes["time"]))
        self.nominal = app.model.name
        self.axes = {
            "generation": np.arange(generations + 1),
            "member": np.arange(pop_size),
            "param": np.array(parameter_union(self.nominal), dtype="<U32"),
            "experiment": dataset.experiment.values.astype("<U64"),
            "time": dataset.time.values,
        }
        self.variables = {**VARIABLES, **DATA_VARIABLES}
        self.store: ResultsStore | None = None
        self.n_fits = 0

    def _spec(self, job: FitJob) -> RunSpec:
        return run_spec(job, self.records, self.data, root_seed=self.app.seed, key=self.prefix + job.key)

    def _coords(self, specs: list[RunSpec]) -> dict[str, list]:
        return {
            "run_key": [s.key for s in specs],
            "study": [s.study for s in specs],
            "fitted_on": [s.experiment for s in specs],
            "model": [s.model for s in specs],
            "seed": [0 for _ in specs],
            "stage": [1 for _ in specs],
            "de_strategy": [s.de.strategy for s in specs],
            "de_F": [s.de.F for s in specs],
            "de_CR": [s.de.CR for s in specs],
            "de_pop_size": [s.de.pop_size for s in specs],
        }

    def _ensure_rows(self, specs: list[RunSpec]) -> dict[str, int]:
        """Rows for the specs' keys, created where missing; their indices by key."""
        if self.store is None:
            attrs = {
                "config": json.dumps(self.app.resolved, default=str),
                "sweep": self.app.sweep.name,
                "model": self.nominal,
                "dt": 1.0 / float(self.dataset.attrs["fs"]),
                "substeps": self.app.data.substeps,
                "input_hold": self.app.data.input_hold,
                "input_kind": self.dataset.attrs["input_kind"],
                "output_kind": self.dataset.attrs["output_kind"],
                **{
                    k: self.dataset.attrs[k]
                    for k in ("input_units", "output_units")
                    if k in self.dataset.attrs
                },
                **_provenance(),
            }
            extra = (
                self.dataset[["input", "output"]]
                .rename(input="data_input", output="data_output")
                .drop_attrs()
            )
            if "n_samples" in self.dataset.coords:
                extra = extra.drop_vars("n_samples")
                extra["data_n_samples"] = ("experiment", self.dataset["n_samples"].values.astype("int64"))
            self.store = ResultsStore.open_or_create(
                self.path, self._coords(specs), self.variables, self.axes, attrs, extra
            )
        keys = list(self.store.keys())
        new = [s for s in specs if s.key not in keys]
        if new:
            self.store.append_rows(self._coords(new), self.variables, self.axes)
            keys = list(self.store.keys())
        return {k: i for i, k in enumerate(keys)}

    def __call__(self, jobs) -> list[FitResult]:
        specs = [self._spec(j) for j in jobs]
        index = self._ensure_rows(specs)
        status = self.store.status()
        todo = [(index[s.key], s) for s in specs if status[index[s.key]] != STATUS_DONE]
        for batch in self.ex.map_batches(run_one, todo):
            failed = [(i, err) for i, _, err in batch if err is not None]
            if failed:
                raise RuntimeError(f"a diagnosis fit failed: {failed[0][1]!r}")
            self.store.write_runs([(i, result) for i, result, _ in batch])
        self.n_fits += len(todo)
        stored = xr.open_zarr(self.path, consolidated=False)
        return [
            result_from_run(stored.isel(run=index[s.key]).load(), j) for s, j in zip(specs, jobs, strict=True)
        ]


def _check_nominal(app: AppConfig, what: str) -> None:
    """Refuse a nominal model the effect library cannot augment, before any work."""
    if app.model.name not in effects.FAMILIES:
        raise ConfigError(
            f"model={app.model.name!r} has no effect library; {what} takes {', '.join(effects.FAMILIES)}"
        )


def _diagnose_kwargs(app: AppConfig) -> dict:
    d, m = app.diagnose, app.model
    return dict(
        # the nominal box and fixed parameters from conf/model/NAME.yaml and its command-line overrides
        bounds={p: (lo, hi) for p, lo, hi in zip(m.param_names, m.lower, m.upper, strict=True)},
        fixed={p: ref for p, ref, free in zip(m.param_names, m.reference, m.free, strict=True) if not free},
        seeds=d.seeds,
        pop_size=app.de.pop_size,
        generations=d.generations,
        refit_generations=d.refit_generations,
        where_generations=d.where_generations,
        F=app.de.F,
        CR=app.de.CR,
        strategy=app.de.strategy,
        top_k=d.top_k,
        max_effects=d.max_effects,
        candidates=d.candidates,
        substeps=app.data.substeps,
        hold=app.data.input_hold,
    )


def _max_generations(app: AppConfig) -> int:
    d = app.diagnose
    return max(d.generations, d.refit_generations, d.where_generations)


def run_diagnose(app: AppConfig) -> dict:
    """Diagnose ``data.path`` against ``model`` with ``diagnose.heldout`` held out; write
    ``diagnosis.json``, ``report.md`` and ``results.zarr`` into the output folder."""
    from pipeline.diagnose.core import diagnose
    from pipeline.diagnose.report import write_report

    _check_nominal(app, "the diagnosis")
    try:
        dataset = load_dataset(app)
    except (ValueError, FileNotFoundError) as err:
        raise ConfigError(str(err)) from err
    if dataset is None:
        raise ConfigError("+sweep=diagnose needs a measured dataset: data.path=FILE")
    labels = [str(e) for e in dataset.experiment.values]
    if app.diagnose.heldout not in labels:
        raise ConfigError(
            f"diagnose.heldout={app.diagnose.heldout!r} is not an experiment of the dataset; it has {labels}"
        )
    if len(labels) < 2:
        raise ConfigError(f"the diagnosis needs at least two experiments; the dataset has {labels}")
    app.output_dir.mkdir(parents=True, exist_ok=True)
    path = app.output_dir / app.store_name
    start = time.perf_counter()
    with writer_lock(path), executor(app.cluster, [app.model.name]) as ex:
        fitter = StoreFitter(
            path, app, dataset, ex, generations=_max_generations(app), pop_size=app.de.pop_size
        )
        result = diagnose(
            dataset, app.model.name, app.diagnose.heldout, fit=fitter, seed=app.seed, **_diagnose_kwargs(app)
        )
    result["seconds"] = time.perf_counter() - start
    result["fits_computed"] = fitter.n_fits
    (app.output_dir / "diagnosis.json").write_text(json.dumps(result, indent=2, default=float))
    write_report(result, app.output_dir, dataset)
    return result


def run_blind_study(app: AppConfig) -> dict:
    """Generate ``diagnose.datasets`` withheld-effect datasets, diagnose each without its label, and
    score the lot: ``blind/`` tables (Markdown, CSV, JSON) and a confusion-matrix figure; each
    dataset's fits in ``datasets/NNN/results.zarr`` beside its ``diagnosis.json``."""
    import pandas as pd

    from pipeline.diagnose.blind import confusion_table, run_blind
    from pipeline.plots import confusion_figure
    from pipeline.tables import write_table

    _check_nominal(app, "the blind study")
    d = app.diagnose
    app.output_dir.mkdir(parents=True, exist_ok=True)
    kwargs = _diagnose_kwargs(app)
    state = {"i": 0}
    with executor(app.cluster, [app.model.name]) as ex:

        def fitter_for(dataset: xr.Dataset) -> StoreFitter:
            folder = app.output_dir / "datasets" / f"{state['i']:03d}"
            folder.mkdir(parents=True, exist_ok=True)
            state["i"] += 1
            return StoreFitter(
                folder / app.store_name,
                app,
                dataset,
                ex,
                generations=_max_generations(app),
                pop_size=app.de.pop_size,
            )

        def progress(i, label, diagnosis, seconds):
            folder = app.output_dir / "datasets" / f"{i:03d}"
            (folder / "diagnosis.json").write_text(
                json.dumps({"truth": label, "diagnosis": diagnosis}, indent=2, default=float)
            )
            print(
                f"[{i + 1}/{d.datasets}] hidden {label['effect']!r}: named {diagnosis['effect']!r} "
                f"({seconds:.0f} s)",
                flush=True,
            )

        out = run_blind(
            d.datasets,
            seed=app.seed,
            fit_factory=fitter_for,
            progress=progress,
            dataset_kwargs={
                "nominal": app.model.name,
                "n_samples": d.blind_samples,
                "nsr": d.blind_nsr,
                "none_fraction": d.blind_none_fraction,
                "heldout": d.heldout or "high",
                **({"candidates": d.candidates} if d.candidates else {}),
            },
            **{k: v for k, v in kwargs.items() if k != "candidates"},
        )
    scores = out["scores"]
    folder = app.output_dir / "blind"
    folder.mkdir(exist_ok=True)
    (folder / "scores.json").write_text(json.dumps(scores, indent=2, default=float))
    confusion = pd.DataFrame(scores["confusion"]).T.fillna(0).astype(int)
    confusion.index.name = "truth"
    write_table(
        confusion, folder, "confusion", "rows: hidden effect; columns: the effect the diagnosis named"
    )
    summary = pd.DataFrame(
        [
            {
                k: scores[k]
                for k in (
                    "n",
                    "top1_accuracy",
                    "effect_accuracy",
                    "false_positive_rate",
                    "unknown_rate_on_none",
                    "median_shrink_named",
                )
            }
            | {"seconds": out["seconds"]}
        ]
    ).set_index("n")
    write_table(summary, folder, "summary", "false positives: an effect named on a no-effect dataset")
    per_effect = pd.DataFrame(scores["per_effect"]).T
    per_effect.index.name = "truth"
    write_table(per_effect, folder, "per_effect")
    confusion_figure(confusion, app.output_dir / "figures" / "blind_confusion.png")
    print(confusion_table(scores))
    print(summary.to_markdown())
    return out
