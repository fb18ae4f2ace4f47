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
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import xarray as xr

from pipeline.cluster import executor
from pipeline.config import AppConfig, ConfigError
from pipeline.data import resolve_hold
from pipeline.databox import diagnosis_box
from pipeline.diagnose.checks import check_diagnosable
from pipeline.diagnose.core import Undecidable
from pipeline.diagnose.fitting import RUN_VARIABLES, FitJob, FitResult, fit_records, result_from_run, run_spec
from pipeline.models import effects, effects_motion
from pipeline.runner import RunSpec
from pipeline.schema import DATA_VARIABLES, FINISHED, VARIABLES, spec_coords, string_array
from pipeline.store import ResultsStore, check_identity, writer_lock
from pipeline.sweep import (
    RunService,
    StorePlan,
    block_size,
    dataset_extra,
    identity,
    load_dataset,
    store_attrs,
    verify,
)

log = logging.getLogger(__name__)


def parameter_union(nominal: str) -> list[str]:
    """Every parameter any augmentation of ``nominal`` can have: the store's ``param`` axis."""
    family = effects.FAMILIES[nominal]
    names = list(family.nominal_params)
    for effect in family.effects:
        names += [p for p in effects.param_names(nominal, (effect,)) if p not in names]
    return names


class StoreFitter:
    """A :data:`pipeline.diagnose.fitting.FitFn` that runs jobs through the sweeps'
    :class:`pipeline.sweep.RunService` and keeps them in a store.

    The store's identity (:func:`pipeline.sweep.identity`: the DE, model, data and every diagnosis
    setting, the held-out label included, and the dataset's content hash) is checked when the
    fitter is made, before any fit: a store of another diagnosis is refused, untouched.

    Parameters
    ----------
    path : the ``results.zarr`` to create or extend.
    app : the resolved configuration (data settings, root seed, diagnosis settings, provenance).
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
        self.records = fit_records(dataset)
        self.nominal = app.model.name
        # a motion-driven nominal's fits read the record's input kind (displacement or velocity)
        kind = effects_motion.kind_kwargs(self.nominal, dataset.attrs["input_kind"])
        self.data = replace(
            app.data, fs=float(dataset.attrs["fs"]), n_samples=int(dataset.sizes["time"]), **kind
        )
        self.identity = identity(app, dataset)
        if self.path.exists():
            check_identity(self.path, self.identity)
        self.plan = StorePlan(
            coords={},
            variables={**VARIABLES, **DATA_VARIABLES},
            axes={
                "generation": np.arange(generations + 1),
                "member": np.arange(pop_size),
                "param": string_array(parameter_union(self.nominal)),
                "experiment": string_array(dataset.experiment.values),
                "time": dataset.time.values,
            },
            extra=dataset_extra(dataset),
            attrs=store_attrs(app, self.nominal, 1.0 / float(dataset.attrs["fs"]), self.identity, dataset),
            kinds=(dataset.attrs["input_kind"], dataset.attrs["output_kind"]),
        )
        self.service: RunService | None = None
        self.n_fits = 0

    def _spec(self, job: FitJob) -> RunSpec:
        return run_spec(job, self.records, self.data, root_seed=self.app.seed, key=self.prefix + job.key)

    def _ensure_rows(self, specs: list[RunSpec]) -> dict[str, int]:
        """Rows for the specs' keys, created where missing; their indices by key."""
        if self.service is None:
            if self.path.exists():
                check_identity(self.path, self.identity)
                store = ResultsStore(self.path)
                verify(store, self.ex.map)
            else:
                self.plan.coords = spec_coords(specs, on_data=True)
                # blocks sized for the first batch: the diagnosis decides its fits as it goes
                block = block_size(len(specs), self.ex.n_workers, self.plan.row_bytes())
                store = self.plan.create(self.path, block)
            self.service = RunService(store, self.ex)
        store = self.service.store
        keys = list(store.keys())
        known = set(keys)
        new = [s for s in specs if s.key not in known]
        if new:
            store.append_rows(spec_coords(new, on_data=True))
            keys += [s.key for s in new]
        return {k: i for i, k in enumerate(keys)}

    def __call__(self, jobs) -> list[FitResult]:
        specs = [self._spec(j) for j in jobs]
        index = self._ensure_rows(specs)
        store = self.service.store
        status, _ = store.status()
        todo = [(index[s.key], s) for s in specs if status[index[s.key]] not in FINISHED]
        self.service.run(todo)
        if self.service.failures:
            key, msg = self.service.failures[0]
            raise RuntimeError(f"a diagnosis fit failed: {key}: {msg}")
        self.n_fits += len(todo)
        if todo or not (self.path / ".zmetadata").exists():
            store.finish()  # consolidated after every batch: the store reads cleanly at any pause
        stored = xr.open_zarr(self.path, consolidated=True)
        # one read of the batch's rows, of only what a result holds (not the generations' populations)
        wanted = [v for v in RUN_VARIABLES if v in stored]
        rows = stored[wanted].isel(run=[index[s.key] for s in specs]).load()
        return [result_from_run(rows.isel(run=k), j) for k, j in enumerate(jobs)]


def _check_nominal(app: AppConfig, what: str) -> None:
    """Refuse a nominal model the effect library cannot augment, before any work."""
    if app.model.name not in effects.FAMILIES:
        raise ConfigError(
            f"model={app.model.name!r} has no effect library; {what} takes {', '.join(effects.FAMILIES)}"
        )


def _diagnose_kwargs(app: AppConfig) -> dict:
    d, m = app.diagnose, app.model
    # a measured record: the data box (pipeline.databox) wherever the user set no bounds
    n = len(m.param_names)
    user = (
        (m.user_bounds or (False,) * n) if app.data.kind == "file" and app.data.box == "auto" else (True,) * n
    )
    return dict(
        # the nominal box and fixed parameters from conf/model/NAME.yaml and its command-line overrides
        bounds={p: (lo, hi) for p, lo, hi, u in zip(m.param_names, m.lower, m.upper, user, strict=True) if u},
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
        criterion=d.criterion,
        candidates=d.candidates,
        substeps=app.data.substeps,
        hold=app.data.input_hold,
    )


def _max_generations(app: AppConfig) -> int:
    d = app.diagnose
    return max(d.generations, d.refit_generations, d.where_generations)


def run_diagnose(app: AppConfig, *, on_accept: Callable[[], None] | None = None) -> dict:
    """Diagnose ``data.path`` against ``model`` with ``diagnose.heldout`` held out; write
    ``diagnosis.json``, ``report.md`` and ``results.zarr`` into the output folder. ``on_accept`` is
    called once the command is accepted and the store locked, before any fit."""
    from pipeline.diagnose.core import diagnose
    from pipeline.diagnose.report import write_report

    _check_nominal(app, "the diagnosis")
    try:
        dataset = load_dataset(app)
    except (ValueError, FileNotFoundError) as err:
        raise ConfigError(str(err)) from err
    if dataset is None:
        raise ConfigError("+sweep=diagnose needs a measured dataset: data.path=FILE")
    app = replace(app, data=replace(app.data, input_hold=resolve_hold(app.data.input_hold, dataset)))
    labels = [str(e) for e in dataset.experiment.values]
    if app.diagnose.heldout not in labels:
        raise ConfigError(
            f"diagnose.heldout={app.diagnose.heldout!r} is not an experiment of the dataset; it has {labels}"
        )
    if len(labels) < 2:
        raise ConfigError(f"the diagnosis needs at least two experiments; the dataset has {labels}")
    try:  # degenerate input, and a record that gives no data box, refused before anything is written
        check_diagnosable(dataset, app.model.name, app.diagnose.heldout)
        diagnosis_box(
            app.model.name,
            dataset,
            [e for e in labels if e != app.diagnose.heldout],
            _diagnose_kwargs(app)["bounds"],
            app.data.input_hold,
        )
    except ValueError as err:
        raise ConfigError(str(err)) from err
    app.output_dir.mkdir(parents=True, exist_ok=True)
    path = app.output_dir / app.store_name
    start = time.perf_counter()
    # the cluster first: a cluster that does not work leaves nothing behind, not even a lock
    with executor(app.cluster, [app.model.name]) as ex, writer_lock(path):
        if on_accept is not None:
            on_accept()
        fitter = StoreFitter(
            path, app, dataset, ex, generations=_max_generations(app), pop_size=app.de.pop_size
        )
        try:
            result = diagnose(
                dataset,
                app.model.name,
                app.diagnose.heldout,
                fit=fitter,
                seed=app.seed,
                **_diagnose_kwargs(app),
            )
        except Undecidable as err:
            raise ConfigError(f"{err} (the fits made so far are kept in {path})") from err
    result["seconds"] = time.perf_counter() - start
    result["fits_computed"] = fitter.n_fits
    (app.output_dir / "diagnosis.json").write_text(json.dumps(result, indent=2, default=float))
    write_report(result, app.output_dir, dataset)
    return result


def _by_condition(results: list[dict], expressible) -> list[dict]:
    """Scores of the datasets of each noise kind and each input kind (rows of ``by_condition``)."""
    from pipeline.diagnose.blind import score_blind

    rows = []
    for key in ("noise", "input"):
        for kind in sorted({r["label"][key] for r in results}):
            part = [r for r in results if r["label"][key] == kind]
            s = score_blind(part, expressible)
            rows.append(
                {"condition": f"{key}={kind}"}
                | {k: s[k] for k in ("n", "top1_accuracy", "none_rate_on_none", "false_positive_rate")}
                | {"median_shrink_named": s["median_shrink_named"]}
            )
    return rows


def _blind_tables(scores: dict, folder: Path, figure: Path, seconds: float, by_condition: list[dict]):
    """The blind study's ``blind/`` tables (Markdown, CSV, JSON) and its confusion figure; returns
    the summary row (a DataFrame)."""
    import pandas as pd

    from pipeline.plots import confusion_figure
    from pipeline.tables import write_table

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scores.json").write_text(json.dumps(scores, indent=2, default=float))
    confusion = pd.DataFrame(scores["confusion"]).T.fillna(0).astype(int)
    confusion.index.name = "truth"
    write_table(
        confusion, folder, "confusion", "rows: hidden effect; columns: the effect the diagnosis named"
    )
    keys = (
        "n",
        "top1_accuracy",
        "effect_accuracy",
        "false_positive_rate",
        "unknown_rate_on_none",
        "none_rate_on_none",
        "median_shrink_named",
    )
    summary = pd.DataFrame([{k: scores[k] for k in keys} | {"seconds": seconds}]).set_index("n")
    write_table(summary, folder, "summary", "false positives: an effect named on a no-effect dataset")
    per_effect = pd.DataFrame(scores["per_effect"]).T
    per_effect.index.name = "truth"
    write_table(per_effect, folder, "per_effect")
    write_table(
        pd.DataFrame(by_condition).set_index("condition"),
        folder,
        "by_condition",
        "the same scores on the datasets of each noise kind and each input kind",
    )
    confusion_figure(confusion, figure)
    return summary


def blind_nominals(app: AppConfig) -> tuple[str, ...]:
    """The nominals of ``+sweep=blind``: ``diagnose.blind_nominals``, else ``model``'s alone;
    refused before any work where the study has no truths for one."""
    from pipeline.diagnose.truths import TRUTH_LABELS

    names = tuple(app.diagnose.blind_nominals or (app.model.name,))
    bad = [n for n in names if n not in TRUTH_LABELS]
    if bad:
        raise ConfigError(
            f"diagnose.blind_nominals: no blind truths for {bad}; the study takes {', '.join(TRUTH_LABELS)}"
        )
    if len(set(names)) != len(names):
        raise ConfigError(f"diagnose.blind_nominals repeats a nominal: {list(names)}")
    return names


def run_blind_study(app: AppConfig, *, on_accept: Callable[[], None] | None = None) -> dict:
    """For each nominal of :func:`blind_nominals`: generate ``diagnose.datasets`` out-of-class
    withheld-mechanism datasets (:mod:`pipeline.diagnose.truths`), diagnose each without its label,
    and score the lot, in ``NOMINAL/`` of the output folder: ``blind/`` tables (Markdown, CSV,
    JSON, rewritten after every dataset so a stopped study shows its figures so far) and
    ``figures/blind_confusion.png``; each dataset's fits in ``datasets/NNN/results.zarr`` beside
    its ``diagnosis.json``. Rerunning the command resumes every store. Returns ``{nominal: out}``
    (:func:`pipeline.diagnose.blind.run_blind`)."""
    from pipeline.config import model_config

    # every nominal's model, hold and hidden mechanisms checked before anything is written
    subs = []
    for name in blind_nominals(app):
        model = app.model if app.model.name == name else model_config(name)  # the user's box wins
        # each nominal's stores are that nominal's alone: the list of nominals is not in their identity
        alone = replace(app.diagnose, blind_nominals=None)
        sub = replace(app, model=model, output_dir=app.output_dir / name, diagnose=alone)
        _check_nominal(sub, "the blind study")
        hidden = _hideable(app.diagnose.candidates, name) if app.diagnose.candidates else None
        subs.append((sub, hidden))
    app.output_dir.mkdir(parents=True, exist_ok=True)
    if on_accept is not None:
        on_accept()
    with executor(app.cluster, [sub.model.name for sub, _ in subs]) as ex:
        return {sub.model.name: _blind_one(sub, ex, hidden) for sub, hidden in subs}


def _blind_one(app: AppConfig, ex, hidden: list[str] | None) -> dict:
    """One nominal's blind study in ``app.output_dir`` (see :func:`run_blind_study`); ``hidden``:
    the mechanisms to hide (None: all the nominal's truths)."""
    from pipeline.diagnose.blind import confusion_table, run_blind, score_blind
    from pipeline.models import effects

    d = app.diagnose
    nominal = app.model.name
    app.output_dir.mkdir(parents=True, exist_ok=True)
    kwargs = _diagnose_kwargs(app)
    state = {"i": 0}
    done: list[dict] = []
    start = time.perf_counter()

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
        done.append({"truth": label["effect"], "label": label, "diagnosis": diagnosis})
        # the figures so far: a study stopped part way still reports what has finished
        expressible = effects.FAMILIES[nominal].effects
        _blind_tables(
            score_blind(done, expressible),
            app.output_dir / "blind",
            app.output_dir / "figures" / "blind_confusion.png",
            time.perf_counter() - start,
            _by_condition(done, expressible),
        )
        print(
            f"[{nominal} {i + 1}/{d.datasets}] hidden {label['effect']!r} ({label['law']}, "
            f"{label['input']}, {label['noise']} noise): named {diagnosis['effect']!r} ({seconds:.0f} s)",
            flush=True,
        )

    out = run_blind(
        d.datasets,
        seed=app.seed,
        fit_factory=fitter_for,
        progress=progress,
        dataset_kwargs={
            "nominal": nominal,
            "n_samples": d.blind_samples,
            "nsr": d.blind_nsr,
            "none_fraction": d.blind_none_fraction,
            "heldout": d.heldout or "high",
            **({"candidates": hidden} if hidden else {}),
        },
        **{k: v for k, v in kwargs.items() if k != "candidates"},
    )
    summary = _blind_tables(
        out["scores"],
        app.output_dir / "blind",
        app.output_dir / "figures" / "blind_confusion.png",
        out["seconds"],
        _by_condition(out["results"], effects.FAMILIES[nominal].effects),
    )
    print(f"## {nominal}")
    print(confusion_table(out["scores"]))
    print(summary.to_markdown())
    return out


def _hideable(candidates, nominal: str) -> list[str]:
    """The requested hidden mechanisms a ``nominal`` truth can hide (``diagnose.candidates`` serves
    every nominal of the study)."""
    from pipeline.diagnose.truths import TRUTH_LABELS

    keep = [c for c in candidates if c in TRUTH_LABELS[nominal]]
    if not keep:
        raise ConfigError(f"diagnose.candidates={list(candidates)}: no {nominal} truth hides any of them")
    return keep
