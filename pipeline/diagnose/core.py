"""``diagnose``: where a nominal model misses measured data, which unmodelled effect causes it, and
how far the gap on a held-out experiment shrinks once the effect is added.

Protocol
--------
Every choice is made on the training experiments (all but ``heldout``); the held-out experiment's
output is read once, at the end, to report the gap before and after (its *input* is used before
that, which is known in advance: to set the motion scales of the effect boxes and to check that
every candidate integrates stably on it). Changing the held-out output therefore changes no fit
and no choice, only the reported figures (``tests/test_diagnose_protocol.py``).

Every DE fit goes through the caller's :data:`~pipeline.diagnose.fitting.FitFn`, in batches of
independent jobs.

1. **Baseline**: the nominal model fitted by DE on the training experiments (summed eq. 8 cost),
   ``seeds`` independent seeds, each refined by least squares (:mod:`pipeline.polish`), run until
   the seeds agree (:func:`_converge`). Preconditions: the noise floor of each training experiment
   (:func:`pipeline.diagnose.gap.noise_floor`), the integrator step, identifiability.
2. **Rounds**, one per effect, at most ``max_effects`` (:func:`_round`), each from the current model
   ``M`` (the nominal, then the nominal with the effects accepted so far); a further round only
   while ``M``'s criterion is above ``gap_factor`` times its floor and ``M``'s training cost above
   ``gap_factor`` times the training experiments' summed noise floors:

   a. score tests of every remaining effect at ``M``'s fit (:func:`pipeline.diagnose.which.score_tests`);
   b. the ``top_k`` candidates ``M + e`` refitted (warm-started from ``M``'s seeds) and a *control*,
      ``M`` itself continued with the same budget, so that no effect is credited with what more
      DE would have found;
   c. the **criterion**, on training data only (``criterion``): by default (``"fpe"``) Akaike's
      final prediction error of the fit to every training experiment,
      :math:`FPE = C\\,(N_{eff} + k) / (N_{eff} - k)`, ``C`` the summed training cost, ``k`` the
      free parameters and :math:`N_{eff}` the sample counts of the training experiments, each
      deflated by its residual's lag-one autocorrelation (refused by name when
      :math:`N_{eff} \\le k + 1`: a residual so smooth, as on a quasi-static record, counts too
      few independent samples to charge ``k`` parameters; cross-validation then decides). With
      ``"cv"`` and two or more training experiments, leave-one-training-experiment-out
      cross-validation, :math:`CV = \\sum_v \\mathrm{MSE}_v`, the eq. 8 MSE on training
      experiment ``v`` of the model refitted (warm, polished) on the others; each fold refit starts
      from its seed's all-training fit (jittered, ``fold_generations``, polished), so the
      validation experiment only picks the basin it starts in. FPE is the default since protocol
      4: the training experiments of a diagnosis are usually levels of one test, and a fold fit to
      one level leaves an effect's parameter confounded with the nominal's (an added spring with
      the hysteretic stiffness at a single amplitude), so the right family, at its noise floor on
      the training experiments together, extrapolated to the other level worse than the nominal
      did (tuning seeds 5-6 and retired scoring seed 20261223 of the blind study). The floor of
      the criterion is the sum of the training (validation) experiments' noise floors;
   d. the candidate with the lowest criterion is **accepted** when the control's criterion is
      significantly above its floor (``gap_factor``), the gain beats ``3`` robust seed spreads
      (:func:`robust_spread` over the converged seeds only), a share ``min_gain`` of the control's
      gap above the floor and a tenth of the floor, and an **ablation** (``M`` refitted from the
      very same start, the effect's own parameters held off, same budget) does not reach the same
      gain. When none of the ``top_k`` is accepted on a significant gap, the rest are refitted too.
3. **Verdict**: the first accepted effect; ``none`` when the training gap is not significant;
   ``unknown`` when it is and no candidate closes at least ``min_gain`` of it (with its ablation
   refuted). The strength is the share of the criterion's gap closed, with its spread over the
   converged seeds.
4. **Held-out report**: ``gap = {before, after, floor, shrink}`` on the held-out experiment, with
   ``shrink = (before - after) / (before - floor)``, before from the round-1 control, after from
   the final model (per converged seed too).

Converged fits (:func:`_converge`): a group of seeds agrees when every seed's training cost is
within ``agree_rtol`` (relative) of the best; seeds that do not are continued from their own final
population for as many generations again and polished, at most ``max_extensions`` times, and
stop early once an extension gains less than ``agree_rtol`` (a stall: another basin).
``diagnosis.json`` records for every fit group whether it converged.

Stable integration (:func:`_check_step`): every fitted model (baseline, controls, candidates,
ablations) is simulated on every experiment's input, the held-out one included, at its substeps
and at twice as many; when it diverges or the two differ by more than ``step_tol`` of the smallest
training noise floor, the group is refitted at twice the substeps (at most ``max_substeps``). A
group still diverging at that cap is reported as ``diverged``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import xarray as xr
from scipy import stats

from pipeline.data import records as data_records
from pipeline.databox import diagnosis_box
from pipeline.diagnose import gap as gapmod
from pipeline.diagnose import priors
from pipeline.diagnose import where as wheremod
from pipeline.diagnose import which as whichmod
from pipeline.diagnose.checks import check_diagnosable
from pipeline.diagnose.fitting import FitFn, FitJob, FitResult, job_seed
from pipeline.models import effects, effects_motion, get_model
from pipeline.settings import DIAGNOSIS_CRITERIA as CRITERIA

log = logging.getLogger("pipeline.diagnose")

#: default search boxes of the nominal families: DESIGN.md's, one order of magnitude either side
#: of the paper's reference values (conf/model/*.yaml)
NOMINAL_BOUNDS: dict[str, dict[str, tuple[float, float]]] = {
    "linear": {"m": (0.1, 10.0), "c": (2.0, 200.0), "k": (668.0, 66800.0)},
    "boucwen": {
        "m": (0.1, 10.0),
        "c": (2.0, 200.0),
        "alpha": (0.15, 15.0),
        "beta": (-15.0, -0.15),
        "A": (668.0, 66800.0),
    },
    "valve_linear": {"P1": (0.5, 60.0), "P2": (2000.0, 20000.0), "P3": (0.1, 5.0)},
    # motion-driven (conf/model/viscous_damper.yaml, boucwen_damper.yaml: damper records in cm, N)
    "viscous_damper": {"c0": (-60.0, 60.0), "k0": (-700.0, 700.0), "f0": (-500.0, 500.0)},
    "boucwen_damper": {
        "c0": (-100.0, 100.0),
        "k0": (-50.0, 50.0),
        "x0": (-50.0, 50.0),
        "alpha": (1e-2, 1e4),
        "A": (0.1, 10.0),
        "beta": (1e-3, 1e4),
        "gamma": (1e-3, 1e4),
        "n": (0.5, 4.0),
    },
}

#: what each verdict means and what to try next (report.md and diagnosis.json)
VERDICT_HELP = {
    "effect": (
        "the named effect, refitted on the training experiments, closes most of their cross-validated "
        "gap beyond re-tuning the nominal (its ablation does not reach the same gain); the held-out "
        "figures say how well it extrapolates. Next: check the fitted effect parameters are physical, "
        "and test on another record."
    ),
    "none": (
        "the nominal model fits the training experiments to their noise floor: there is no gap to "
        "explain. Next: if the held-out gap is still large, the held-out record differs (level, "
        "sensor, drift) and more varied training data would show how."
    ),
    "unknown": (
        "a significant gap on the training experiments that no effect of the library closes by at "
        "least the required share (or whose gain re-tuning alone reaches). Next: look at the where "
        "maps (frequency, amplitude, state) for the mechanism, widen the nominal box if parameters "
        "sit on its edges, try more seeds or generations if fits did not converge."
    ),
}


def _jsonable(obj):
    """Plain Python types for ``json.dump``: numpy to float/int/list, NaN and inf to None."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating | float):
        v = float(obj)
        return v if np.isfinite(v) else None
    return obj


def robust_spread(values: Sequence[float]) -> float:
    """Robust seed-to-seed spread: :math:`1.4826\\, \\mathrm{median}|v - \\mathrm{median}(v)|`.

    The normal-consistent MAD: one seed stuck in another basin does not inflate it. 0 for fewer than
    two finite values.
    """
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    if v.size < 2:
        return 0.0
    return float(stats.median_abs_deviation(v, scale="normal"))


@dataclass(frozen=True)
class _Spec:
    """A model to fit: its name, parameter order, box and free mask, and the full fixed vector."""

    name: str
    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    free: np.ndarray
    fixed: np.ndarray

    @property
    def n_free(self) -> int:
        return int(np.sum(self.free))


@dataclass
class _Group:
    """One model fitted by every seed on the training experiments, and its criterion."""

    label: str
    spec: _Spec
    seeds: list[FitResult]
    substeps: int
    converged: bool = False
    agreeing: list[int] = field(default_factory=list)
    extensions: int = 0
    diverged: bool = False
    step: dict = field(default_factory=dict)
    folds: dict[str, list[FitResult]] = field(default_factory=dict)
    crit: list[float] = field(default_factory=list)

    @property
    def best_index(self) -> int:
        return int(np.argmin([r.best_cost for r in self.seeds]))

    @property
    def best(self) -> FitResult:
        return self.seeds[self.best_index]

    @property
    def value(self) -> float:
        """The criterion of the seed with the lowest training cost (never a held-out figure)."""
        return float(self.crit[self.best_index]) if self.crit else float("inf")

    @property
    def status(self) -> str:
        """``diverged`` when the fit (at the largest substeps) or its criterion's refits diverge."""
        if self.diverged or (self.crit and not np.isfinite(self.value)):
            return "diverged"
        return "fitted"

    @property
    def spread(self) -> float:
        return robust_spread([self.crit[k] for k in self.agreeing]) if self.crit else 0.0

    def record(self, heldout: str | None = None) -> dict:
        """The group's entry of ``diagnosis.json`` (held-out figures only when ``heldout`` is given)."""
        out = {
            "model": self.spec.name,
            "converged": self.converged,
            "agreeing_seeds": list(self.agreeing),
            "extensions": self.extensions,
            "substeps": self.substeps,
            "status": self.status,
            "train_cost": [r.best_cost for r in self.seeds],
            "criterion": list(self.crit),
            "criterion_best_seed": self.value,
            "criterion_spread": self.spread,
            "params": dict(zip(self.best.param_names, self.best.best, strict=True)),
            "step_check": self.step,
        }
        if heldout is not None:
            out["heldout_mse"] = [r.mse.get(heldout) for r in self.seeds]
        return out


class _Diagnosis:
    """State shared by the steps of one diagnosis (kept private: :func:`diagnose` is the API)."""

    def __init__(self, dataset, nominal, heldout, fit, settings, progress) -> None:
        self.ds = dataset
        self.nominal = nominal
        self.heldout = heldout
        self.fit = fit
        self.cfg = settings
        self.say = progress
        recs = data_records(dataset)
        self.records = [(r.label, r.input, r.output) for r in recs]
        self.labels = [lab for lab, _, _ in self.records]
        self.train = [lab for lab in self.labels if lab != heldout]
        self.train_records = [rec for rec in self.records if rec[0] != heldout]
        self.inputs = {lab: u for lab, u, _ in self.records}
        # the samples each experiment is scored on: all of them, or the held-out's weighted ones
        # (a score window after a stretch simulated from the record's start; checks.py)
        self.scored = {r.label: slice(None) if r.weight is None else r.weight > 0 for r in recs}
        # a motion-driven nominal reads the record's input kind (displacement or velocity)
        self.record = effects_motion.kind_kwargs(nominal, dataset.attrs.get("input_kind"))
        self.fs = float(dataset.attrs["fs"])
        self.dt = 1.0 / self.fs
        self.n_fits = 0
        self.fit_time = 0.0
        # criterion folds: (validation experiment, experiments fitted); none for FPE or with one
        # training record
        cv = settings["criterion"] == "cv" and len(self.train) > 1
        self.folds = [(v, tuple(e for e in self.train if e != v)) for v in self.train] if cv else []
        # integration tolerance from the training outputs alone (their high-frequency noise level)
        out_floor = [gapmod.noise_floor(y, None, self.fs)["floor"] for _, _, y in self.train_records]
        self.step_tol = settings["step_tol"] * min(out_floor)

    def key(self, *parts: str) -> str:
        return "/".join([p for p in (self.cfg["key_prefix"], *parts) if p])

    def run(self, jobs: Sequence[FitJob]) -> list[FitResult]:
        if not jobs:
            return []
        results = self.fit(list(jobs))
        if len(results) != len(jobs):
            raise RuntimeError(f"the fit function returned {len(results)} results for {len(jobs)} jobs")
        for job, res in zip(jobs, results, strict=True):
            if res.key != job.key:
                raise RuntimeError(f"fit result {res.key!r} returned for job {job.key!r}: order lost")
        self.n_fits += len(jobs)
        self.fit_time += sum(r.wall_time for r in results)
        return results

    def job(self, key, spec: _Spec, experiments, generations, init, substeps) -> FitJob:
        c = self.cfg
        return FitJob(
            key=key,
            model=spec.name,
            param_names=spec.names,
            lower=spec.lower,
            upper=spec.upper,
            free=spec.free,
            fixed=spec.fixed,
            experiments=tuple(experiments),
            pop_size=c["pop_size"],
            generations=generations,
            F=c["F"],
            CR=c["CR"],
            strategy=c["strategy"],
            seed=job_seed(c["seed"], key),
            init=init,
            substeps=substeps,
            hold=c["hold"],
            polish=c["polish"],
        )

    def rng(self, key: str) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence(job_seed(self.cfg["seed"], key + "/init")))

    def predict(self, res: FitResult, label: str, substeps: int) -> np.ndarray:
        return get_model(res.model).simulate(
            res.best, self.inputs[label], self.dt, substeps=substeps, hold=self.cfg["hold"], **self.record
        )


def _jittered(population: np.ndarray, best: np.ndarray, free: np.ndarray, rng, lower, upper) -> np.ndarray:
    """A continuation population: the final one with 2 % relative jitter, member 0 the best."""
    pop = population * (1.0 + 0.02 * rng.standard_normal(population.shape))
    pop = np.where(free[None, :], pop, population)
    pop[0] = best
    return np.clip(pop, lower, upper)[:, free]


# --------------------------------------------------------------------------------------------------
# fits that converge, integrate stably and carry their criterion


def _converge(
    d: _Diagnosis, groups: Mapping[str, tuple[_Spec, list[FitJob]]], substeps: int
) -> dict[str, _Group]:
    """Run each group's seed jobs (one batch), then continue seeds that disagree until they agree.

    A seed agrees when its training cost is within ``agree_rtol`` (relative) of the group's best.
    Disagreeing seeds are continued from their own final population (member 0 their best) for the
    same number of generations, polished, in one batch over all groups, at most ``max_extensions``
    times; a seed that gains less than ``agree_rtol`` in an extension has stalled (another basin)
    and is not continued again.
    """
    rtol = d.cfg["agree_rtol"]
    order = [(g, k) for g, (_s, jobs) in groups.items() for k in range(len(jobs))]
    flat = d.run([groups[g][1][k] for g, k in order])
    results = {g: [None] * len(groups[g][1]) for g in groups}
    for (g, k), r in zip(order, flat, strict=True):
        results[g][k] = r
    stalled = {g: set() for g in groups}
    ext = {g: 0 for g in groups}

    def agreeing(rs):
        costs = np.array([r.best_cost for r in rs])
        best = np.min(costs)
        if not np.isfinite(best):
            return []
        return [k for k, c in enumerate(costs) if c <= best * (1.0 + rtol) + 1e-12]

    for n_ext in range(1, d.cfg["max_extensions"] + 1):
        todo = []
        for g, (spec, jobs) in groups.items():
            ok = set(agreeing(results[g]))
            for k, r in enumerate(results[g]):
                if k in ok or k in stalled[g] or not np.isfinite(r.best_cost):
                    continue
                job = jobs[k]
                pop = np.array(r.population, float)
                pop[0] = r.best
                init = np.clip(pop, spec.lower, spec.upper)[:, spec.free]
                todo.append(
                    (
                        g,
                        k,
                        replace(
                            job,
                            key=f"{job.key}/x{n_ext}",
                            init=init,
                            seed=job_seed(d.cfg["seed"], f"{job.key}/x{n_ext}"),
                        ),
                    )
                )
        if not todo:
            break
        new = d.run([j for _g, _k, j in todo])
        for (g, k, _j), r in zip(todo, new, strict=True):
            old = results[g][k]
            if not r.best_cost < old.best_cost * (1.0 - rtol):
                stalled[g].add(k)
            if r.best_cost <= old.best_cost:
                results[g][k] = r
            ext[g] = n_ext
    out = {}
    for g, (spec, jobs) in groups.items():
        ok = agreeing(results[g])
        out[g] = _Group(
            label=g,
            spec=spec,
            seeds=results[g],
            substeps=substeps,
            converged=len(ok) == len(jobs),
            agreeing=ok,
            extensions=ext[g],
        )
    return out


def _check_step(d: _Diagnosis, grp: _Group) -> bool:
    """Whether the group's best fit integrates stably and accurately on every experiment's input.

    Simulated at the group's substeps and at twice as many; records the eq. 8 change (percent) per
    experiment. Only inputs are read, the held-out one included.
    """
    res = grp.best
    change, finite = {}, True
    for lab in d.labels:
        p1 = d.predict(res, lab, grp.substeps)
        p2 = d.predict(res, lab, 2 * grp.substeps)
        if not (np.all(np.isfinite(p1)) and np.all(np.isfinite(p2))):
            change[lab] = float("inf")
            finite = False
            continue
        var = float(np.var(p2))
        change[lab] = float(100.0 * np.mean((p1 - p2) ** 2) / var) if var > 0 else 0.0
    ok = finite and max(change.values()) <= d.step_tol
    # a fit that diverges even at the largest substeps diverges physically on that input (more
    # substeps cannot help: DE never saw that input), so it is not refitted
    physical = not finite and any(
        not np.all(np.isfinite(d.predict(res, lab, d.cfg["max_substeps"])))
        for lab, c in change.items()
        if not np.isfinite(c)
    )
    grp.step = {
        "substeps": [grp.substeps, 2 * grp.substeps],
        "change": change,
        "tolerance": d.step_tol,
        "finite": finite,
        "diverges_at_max_substeps": physical,
        "ok": ok,
    }
    return ok


def _fit_groups(
    d: _Diagnosis,
    stage: str,
    plans: Mapping[str, tuple[_Spec, list[np.ndarray | None]]],
    generations: int,
    substeps: int,
    *,
    criterion: bool = True,
) -> dict[str, _Group]:
    """Fit every planned group (one job per seed start), converged, at a stable step, with criterion.

    ``plans``: ``{label: (spec, [init per seed])}``. A group whose best fit fails the step check is
    refitted from the same starts at twice the substeps, up to ``max_substeps``; still failing, it
    is marked diverged when it still diverges on some input (a diverged candidate takes no part
    in any choice), and kept with its step check flagged when it is finite but inexact.
    """
    out: dict[str, _Group] = {}
    pending = dict(plans)
    s = substeps
    while pending:
        jobs = {}
        for g, (spec, inits) in pending.items():
            tag = "" if s == substeps else f"/ss{s}"
            jobs[g] = (
                spec,
                [
                    d.job(d.key(stage, g, f"s{k}") + tag, spec, d.train, generations, init, s)
                    for k, init in enumerate(inits)
                ],
            )
        fitted = _converge(d, jobs, s)
        retry = {}
        for g, grp in fitted.items():
            if _check_step(d, grp):
                out[g] = grp
            elif 2 * s <= d.cfg["max_substeps"] and not grp.step["diverges_at_max_substeps"]:
                retry[g] = pending[g]
                d.say(
                    f"  {stage} {g}: unstable or inexact at {s} substep(s) ({grp.step['change']}); "
                    f"refitting at {2 * s}"
                )
            else:
                # at the cap: a finite but inexact fit is kept (flagged by its step check); one that
                # still diverges on some experiment's input is reported as diverged
                grp.diverged = not grp.step["finite"]
                out[g] = grp
                d.say(
                    f"  {stage} {g}: "
                    + (
                        f"diverges on some input, also at {d.cfg['max_substeps']} substeps; "
                        "reported as diverged"
                        if grp.diverged
                        else f"still inexact at {s} substeps"
                    )
                    + f" ({grp.step['change']})"
                )
        pending = retry
        s *= 2
    if criterion:
        _criterion(d, stage, out)
    return out


def _criterion(d: _Diagnosis, stage: str, groups: Mapping[str, _Group]) -> None:
    """The training-only criterion of every seed of every group (cross-validation or FPE)."""
    # every group, diverged ones too: a reference that diverges on the held-out input is still
    # the reference on the training data (candidates that diverge are excluded by the judge)
    live = dict(groups)
    if d.folds:
        jobs, where = [], []
        for g, grp in live.items():
            spec = grp.spec
            for k, res in enumerate(grp.seeds):
                for v, fit_on in d.folds:
                    key = d.key(stage, g, f"s{k}", f"cv={v}")
                    init = _jittered(res.population, res.best, spec.free, d.rng(key), spec.lower, spec.upper)
                    jobs.append(d.job(key, spec, fit_on, d.cfg["fold_generations"], init, grp.substeps))
                    where.append((g, k, v))
        results = d.run(jobs)
        for grp in live.values():
            grp.folds = {v: [None] * len(grp.seeds) for v, _ in d.folds}
            grp.crit = [0.0] * len(grp.seeds)
        for (g, k, v), r in zip(where, results, strict=True):
            live[g].folds[v][k] = r
            m = r.mse.get(v)
            live[g].crit[k] += float(m) if m is not None and np.isfinite(m) else float("inf")
    else:
        for name, grp in live.items():
            grp.crit = [_fpe(d, name, res, grp.spec.n_free, grp.substeps) for res in grp.seeds]


def _fpe(d: _Diagnosis, name: str, res: FitResult, k: int, substeps: int) -> float:
    """Akaike's final prediction error :math:`C (N_{eff} + k) / (N_{eff} - k)` of one fit over every
    training experiment (:func:`_n_eff` summed over them); inf for a fit that diverges there.
    Raises :class:`Undecidable` when :math:`N_{eff} \\le k + 1`."""
    residuals = [y - d.predict(res, lab, substeps) for lab, _u, y in d.train_records]
    if not all(np.all(np.isfinite(r)) for r in residuals):
        return float("inf")  # a diverged fit: the judge excludes it
    n_eff = sum(_n_eff(r) for r in residuals)
    if n_eff <= k + 1:
        # not a divergence: the criterion is undefined, and no choice can be made on it
        one = len(d.train) == 1
        raise Undecidable(
            "Akaike's FPE on the "
            + (f"one training experiment {d.train[0]!r}" if one else f"training experiments {d.train}")
            + f" is undefined: the residual ({name}) is so smooth that it counts N_eff = "
            f"{n_eff:.1f} independent samples of {sum(r.size for r in residuals)}, not "
            f"more than {k} free parameters + 1; "
            + (
                "give two or more training experiments and diagnose.criterion=cv "
                "(cross-validation across them)"
                if one
                else "use diagnose.criterion=cv (cross-validation across them)"
            )
        )
    return res.best_cost * (n_eff + k) / (n_eff - k)


def _floor_of(d: _Diagnosis, grp: _Group, label: str) -> dict:
    """Noise floor of a training experiment read from a group's best residual (an upper bound;
    :func:`pipeline.diagnose.gap.noise_floor`), ``floor`` inf where the group diverged there."""
    u, y = {r[0]: (r[1], r[2]) for r in d.train_records}[label]
    p = d.predict(grp.best, label, grp.substeps)
    return gapmod.noise_floor(y, y - p, d.fs, input=u) if np.all(np.isfinite(p)) else {"floor": float("inf")}


class Undecidable(ValueError):
    """The diagnosis found, after fitting, that its training criterion cannot decide (raised
    with the reason and what to give instead; the fits made so far stay in the caller's store)."""


def _n_eff(r: np.ndarray) -> float:
    """Sample count deflated by the lag-one autocorrelation, :math:`N (1 - \\rho_1) / (1 + \\rho_1)`."""
    r = np.asarray(r, float) - np.mean(r)
    den = float(r @ r)
    rho = float(np.clip((r[1:] @ r[:-1]) / den if den > 0 else 0.0, -0.99, 0.99))
    return r.size * (1.0 - rho) / (1.0 + rho)


# --------------------------------------------------------------------------------------------------
# candidates


def _refit_plan(cur: _Group, effect: str, row, scales: priors.Scales, d: _Diagnosis, stage: str):
    """The spec of ``current + effect`` and its per-seed starts; and the ablation's starts (the same
    starts with the effect's parameters at their off values, projected onto the current model)."""
    spec0 = cur.spec
    eff = effects.EFFECT_SPECS[effect]
    b = priors.effect_bounds(effect, scales)
    fixed_vals = {p: b[p][0] for p in eff.fixed}
    inits, ablation = [], []
    spec = None
    for k, res in enumerate(cur.seeds):
        name, names, vec = whichmod.augmented_vector(spec0.name, res.best, effect, fixed_vals)
        lo = dict(zip(spec0.names, spec0.lower, strict=True))
        hi = dict(zip(spec0.names, spec0.upper, strict=True))
        fr = dict(zip(spec0.names, np.asarray(spec0.free, bool), strict=True))
        val = dict(zip(names, vec, strict=True))
        for p in eff.params:
            # a fixed constant's "box" is a point; widen it so the bounds check passes (not searched)
            lo[p], hi[p] = (val[p] - 1.0, val[p] + 1.0) if p in eff.fixed else b[p]
            fr[p] = p not in eff.fixed
        lower = np.array([lo[p] for p in names], float)
        upper = np.array([hi[p] for p in names], float)
        free = np.array([fr[p] for p in names], bool)
        fixed_full = np.array(vec, float)
        if spec is None:
            spec = _Spec(name, tuple(names), lower, upper, free, fixed_full)
        key = d.key(stage, effect, f"s{k}")
        init = whichmod.refit_init(
            res.population,
            res.param_names,
            spec0.free,
            names,
            vec,
            free,
            lower,
            upper,
            effect,
            row,
            d.rng(key),
        )
        inits.append(init)
        # the ablation: the same start, base columns only (the effect off)
        full = np.tile(vec, (init.shape[0], 1))
        full[:, free] = init
        cols = [names.index(p) for p in spec0.names]
        base_full = full[:, cols]
        ablation.append(np.clip(base_full, spec0.lower, spec0.upper)[:, spec0.free])
    # the augmented fixed vector: off values for the effect, the current best for the base
    return spec, inits, ablation


def credited(candidate: float, ablation: float, margin: float) -> bool:
    """Whether an effect is credited against its ablation: the ablation (the same refit from the
    same start with the effect's own parameters held off, same budget) must stay above the
    candidate's criterion by more than the acceptance margin. Otherwise what the refit gained is
    what re-tuning the nominal from that start gains, and the effect is not credited."""
    return bool(ablation - candidate > margin)


def acceptance(
    reference: float,
    reference_spread: float,
    candidate: float,
    candidate_spread: float,
    floor: float,
    *,
    min_gain: float,
    gap_factor: float,
) -> dict:
    """Whether a candidate's criterion beats the reference's, in the criterion's units (percent).

    The reference's gap is significant when :math:`R > \\max(g F, F + 10^{-3})` (``g`` =
    ``gap_factor``, ``F`` the criterion's floor); the candidate passes on a significant gap when its
    gain :math:`R - C` exceeds the margin

    .. math:: \\max(3 s_R,\\; 3 s_C,\\; \\text{min\\_gain}\\,(R - F),\\; 0.1 F),

    ``s`` the robust spreads over the converged seeds of each (:func:`robust_spread`), so that a seed
    stuck elsewhere widens nothing. The strength is the share of the gap closed, :math:`(R - C) / (R - F)`.
    """
    significant = bool(reference > max(gap_factor * floor, floor + 1e-3))
    gap = reference - floor
    gain = reference - candidate
    margin = max(3.0 * reference_spread, 3.0 * candidate_spread, min_gain * max(gap, 0.0), 0.1 * floor)
    return {
        "significant": significant,
        "gain": gain,
        "margin": margin,
        "strength": gain / gap if gap > 0 else None,
        "passed": bool(significant and gain > margin),
    }


def _judge(d: _Diagnosis, ref: _Group, cands: Mapping[str, _Group], min_gain: float) -> dict:
    """Choose and judge the candidates of one round on the training criterion only."""
    floor = _criterion_floor(d, ref, cands)
    ref_val = ref.value
    live = {e: c for e, c in cands.items() if not c.diverged and np.isfinite(c.value)}
    best = min(live, key=lambda e: live[e].value) if live else None
    out = {
        "criterion_floor": floor,
        "reference": ref_val,
        "reference_spread": ref.spread,
        "significant": bool(ref_val > max(d.cfg["gap_factor"] * floor, floor + 1e-3)),
        "best": best,
        "gain": None,
        "margin": None,
        "strength": None,
        "strength_spread": None,
        "passed": False,
    }
    if best is None:
        return out
    c = live[best]
    out.update(
        acceptance(
            ref_val, ref.spread, c.value, c.spread, floor, min_gain=min_gain, gap_factor=d.cfg["gap_factor"]
        )
    )
    gap = ref_val - floor
    per_seed = [(ref_val - c.crit[k]) / gap for k in c.agreeing] if gap > 0 else []
    out.update(strength_spread=robust_spread(per_seed), strength_per_seed=per_seed)
    return out


def _criterion_floor(d: _Diagnosis, ref: _Group, cands: Mapping[str, _Group]) -> float:
    """The criterion's noise floor: each validation (training) experiment's floor, read from the
    residuals of the reference and the candidates with their input
    (:func:`pipeline.diagnose.gap.combined_floor` of these upper bounds), or from its output alone
    when every fit diverged there."""
    labels = [v for v, _ in d.folds] or d.train
    fits = [ref, *(c for c in cands.values() if not c.diverged)]
    total = 0.0
    for lab in labels:
        u, y = {r[0]: (r[1], r[2]) for r in d.train_records}[lab]
        est = []
        for grp in fits:
            p = d.predict(grp.best, lab, grp.substeps)
            if np.all(np.isfinite(p)):
                est.append(gapmod.noise_floor(y, y - p, d.fs, input=u))
        total += gapmod.combined_floor(est) if est else gapmod.noise_floor(y, None, d.fs)["floor"]
    return total


def _round(
    d: _Diagnosis, r: int, cur: _Group, remaining: Sequence[str], scales: priors.Scales, min_gain: float
) -> dict:
    """One round: score tests, refits of the candidates and a control, choice, ablation."""
    c = d.cfg
    stage = f"round{r}"
    t0 = time.perf_counter()
    rows = whichmod.score_tests(
        cur.spec.name,
        cur.best.best,
        cur.spec.free,
        list(remaining),
        d.train_records,
        d.dt,
        scales,
        substeps=cur.substeps,
        hold=c["hold"],
        **d.record,
    )
    d.say(
        f"round {r} from {cur.spec.name}: score tests "
        + ", ".join(f"{row['effect']} {row['score']:.3g}" for row in rows[: c["top_k"]])
    )
    # the control: the current model continued with the refits' budget
    ctl_init = [
        _jittered(
            res.population,
            res.best,
            cur.spec.free,
            d.rng(d.key(stage, "control", f"s{k}")),
            cur.spec.lower,
            cur.spec.upper,
        )
        for k, res in enumerate(cur.seeds)
    ]
    plans = {"control": (cur.spec, ctl_init)}
    abl_inits = {}
    for row in rows[: c["top_k"]]:
        spec, inits, abl = _refit_plan(cur, row["effect"], row, scales, d, stage)
        plans[row["effect"]] = (spec, inits)
        abl_inits[row["effect"]] = abl
    groups = _fit_groups(d, stage, plans, c["refit_generations"], cur.substeps)
    ref = groups.pop("control")
    d.say(f"  control {ref.spec.name}: criterion {ref.value:.4g} (converged {ref.converged})")
    for e, grp in groups.items():
        d.say(f"  candidate {e}: criterion {grp.value:.4g} (converged {grp.converged}, {grp.status})")
    verdict = _judge(d, ref, groups, min_gain)
    rescued = False
    if not verdict["passed"] and verdict["significant"] and len(rows) > c["top_k"]:
        rescued = True
        plans = {}
        for row in rows[c["top_k"] :]:
            spec, inits, abl = _refit_plan(cur, row["effect"], row, scales, d, stage)
            plans[row["effect"]] = (spec, inits)
            abl_inits[row["effect"]] = abl
        more = _fit_groups(d, stage, plans, c["refit_generations"], cur.substeps)
        for e, grp in more.items():
            d.say(f"  candidate {e}: criterion {grp.value:.4g} (converged {grp.converged}, {grp.status})")
        groups.update(more)
        verdict = _judge(d, ref, groups, min_gain)
    ablation = None
    accepted = None
    if verdict["passed"]:
        best = verdict["best"]
        abl = _fit_groups(
            d, stage, {f"ablation-{best}": (cur.spec, abl_inits[best])}, c["refit_generations"], cur.substeps
        )[f"ablation-{best}"]
        abl_gain = ref.value - abl.value
        cand_val = groups[best].value
        refuted = credited(cand_val, abl.value, verdict["margin"])
        ablation = {
            **abl.record(),
            "gain": abl_gain,
            "effect_gain_over_ablation": abl.value - cand_val,
            "refuted": refuted,
        }
        d.say(
            f"  ablation of {best}: criterion {abl.value:.4g}; "
            f"the effect {'is' if refuted else 'is not'} credited"
        )
        if refuted:
            accepted = best
    d.say(f"round {r}: accepted {accepted!r} ({time.perf_counter() - t0:.0f} s)")
    return {
        "rows": rows,
        "reference": ref,
        "groups": groups,
        "judge": verdict,
        "rescued": rescued,
        "ablation": ablation,
        "accepted": accepted,
        "min_gain": min_gain,
        "seconds": time.perf_counter() - t0,
    }


# --------------------------------------------------------------------------------------------------
# the diagnosis


def diagnose(
    dataset: xr.Dataset,
    nominal: str,
    heldout: str,
    *,
    fit: FitFn,
    seeds: int = 4,
    pop_size: int = 30,
    generations: int = 150,
    refit_generations: int = 80,
    where_generations: int = 40,
    fold_generations: int | None = None,
    F: float = 0.5,
    CR: float = 0.9,
    strategy: str = "rand1bin",
    top_k: int = 3,
    max_effects: int = 2,
    candidates: Sequence[str] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    fixed: Mapping[str, float] | None = None,
    substeps: int = 1,
    hold: str = "zoh",
    seed: int = 0,
    min_gain: float = 0.5,
    min_gain_next: float = 0.5,
    gap_factor: float = 1.2,
    criterion: str = CRITERIA[0],
    polish: bool = True,
    agree_rtol: float = 1e-3,
    max_extensions: int = 2,
    step_tol: float = 0.1,
    max_substeps: int = 8,
    key_prefix: str = "",
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Diagnose the gap between ``nominal`` and ``dataset``; report it on the ``heldout`` experiment.

    Parameters
    ----------
    dataset : measured data in the layout of :mod:`pipeline.data`, at least two experiments.
    nominal : the nominal model, a family of :data:`pipeline.models.effects.FAMILIES`.
    heldout : label of the experiment kept out of every fit and every choice; its output is read
        only to report the gap before and after.
    fit : the fitting service (:func:`pipeline.diagnose.fitting.fit_local` or a Dask-backed one).
    seeds : independent DE runs per fit (their robust spread is the acceptance's yardstick).
    pop_size, generations : DE population and baseline generations.
    refit_generations : generations of the warm-started refits, controls and ablations.
    where_generations : generations of the single-experiment fits of the MSE matrix.
    fold_generations : generations of the cross-validation refits (default ``refit_generations``).
    F, CR, strategy : DE settings (every stage).
    top_k : candidates refitted per round before the rest are tried.
    max_effects : rounds (effects accepted) at most.
    candidates : effects to consider (default: every effect the family takes).
    bounds : nominal search box ``{param: (lo, hi)}``, per parameter; the others take the data box
        of the training experiments (:func:`pipeline.databox.diagnosis_box`).
    fixed : nominal parameters held at a known value (``{"m": 1.0}``).
    substeps : RK4 steps per sample to start from (raised per model where it is needed).
    hold : input hold between samples, ``"zoh"`` (default), ``"linear"`` or ``"bandlimited"``
        (:data:`pipeline.models.inputs.HOLDS`).
    seed : root of every random stream (each job's stream is keyed by its name).
    min_gain : share of the criterion's gap above its floor the first effect must close.
    min_gain_next : the same for a further effect.
    gap_factor : a criterion below ``gap_factor`` times its floor counts as "at the floor" (1.2:
        the no-effect sets of the blind study's tuning seeds stay below 1.11 on FPE, and their floor
        is measured on the same residuals, so noise does not move the ratio).
    criterion : ``"fpe"`` (Akaike's final prediction error of the fit to every training
        experiment) or ``"cv"`` (leave-one-training-experiment-out cross-validation; FPE with one
        training experiment); module docstring, step 2c.
    polish : refine every DE fit by least squares (:mod:`pipeline.polish`).
    agree_rtol : seeds agree when their training costs are within this relative tolerance.
    max_extensions : continuations of disagreeing seeds at most.
    step_tol : the integration check's tolerance, a share of the smallest training noise floor.
    max_substeps : the most RK4 substeps any model is raised to.
    key_prefix : prepended to every job key (a dataset id when several share a store).
    progress : called with one line per stage, round and candidate (default: ``logging`` INFO).

    Returns
    -------
    dict
        The ``diagnosis.json`` structure of DESIGN.md: ``nominal_model``, ``heldout``,
        ``baseline {params, mse, cost, seeds, converged}``, ``where``, ``ranking [{effect, score,
        p_value, heldout_mse, status}]``, ``effect`` (the first accepted effect, ``"none"`` or
        ``"unknown"``), ``gap {before, after, floor, shrink, shrink_per_seed, significant}`` on the
        held-out experiment; and ``chosen_by`` (the training-only criterion and its values),
        ``strength``, ``verdict_help``, ``effects``, ``model``, ``refit``, ``rounds``, ``fits``
        (every fit group: converged, substeps, status), ``preconditions``, ``settings``, ``timing``.
    """
    t_start = time.perf_counter()
    say = progress or log.info
    check_diagnosable(dataset, nominal, heldout)  # degenerate input refused before any fit
    if nominal not in effects.FAMILIES:
        raise ValueError(
            f"nominal model {nominal!r} has no effect library; known: {', '.join(effects.FAMILIES)}"
        )
    fam = effects.FAMILIES[nominal]
    labels = [str(lab) for lab in dataset["experiment"].values]
    if heldout not in labels:
        raise ValueError(f"diagnose.heldout={heldout!r} is not an experiment; the dataset has {labels}")
    if len(labels) < 2:
        raise ValueError("a diagnosis needs at least two experiments: one to fit, one held out")
    kinds = (dataset.attrs.get("input_kind"), dataset.attrs.get("output_kind"))
    if kinds[0] not in fam.input_kinds or kinds[1] != fam.output_kind:
        raise ValueError(
            f"model {nominal!r} takes {' or '.join(fam.input_kinds)} in and {fam.output_kind} out; the "
            f"dataset has input_kind={kinds[0]!r}, output_kind={kinds[1]!r}"
        )
    cand = list(fam.effects if candidates is None else candidates)
    if not cand:
        raise ValueError("candidates is empty: the diagnosis needs at least one effect to consider")
    for e in cand:
        effects.parse_name(f"{nominal}+{e}")  # refuses unknown or inapplicable effects
    if criterion not in CRITERIA:
        raise ValueError(f"diagnose.criterion={criterion!r} is not a criterion; known: {', '.join(CRITERIA)}")
    if seeds < 1 or top_k < 1 or max_effects < 1:
        raise ValueError(
            f"need seeds >= 1, top_k >= 1, max_effects >= 1; got {seeds}, {top_k}, {max_effects}"
        )
    if not (substeps >= 1 and max_substeps >= substeps):
        raise ValueError(
            f"need 1 <= substeps <= max_substeps; got substeps={substeps}, max_substeps={max_substeps}"
        )
    settings = dict(
        seeds=seeds,
        pop_size=pop_size,
        generations=generations,
        refit_generations=refit_generations,
        where_generations=where_generations,
        fold_generations=fold_generations or refit_generations,
        F=F,
        CR=CR,
        strategy=strategy,
        top_k=top_k,
        max_effects=max_effects,
        candidates=cand,
        substeps=substeps,
        hold=hold,
        seed=seed,
        min_gain=min_gain,
        min_gain_next=min_gain_next,
        gap_factor=gap_factor,
        criterion=criterion,
        polish=polish,
        agree_rtol=agree_rtol,
        max_extensions=max_extensions,
        step_tol=step_tol,
        max_substeps=max_substeps,
        key_prefix=key_prefix,
    )
    d = _Diagnosis(dataset, nominal, heldout, fit, settings, say)
    timing: dict[str, float] = {}

    # ---- 1. baseline -------------------------------------------------------------------------
    names = fam.nominal_params
    box, box_source = diagnosis_box(nominal, dataset, d.train, bounds, hold)  # the user's bounds win
    settings["search_box"] = {"source": box_source, "bounds": box}
    lower = np.array([box[p][0] for p in names], float)
    upper = np.array([box[p][1] for p in names], float)
    fixed = dict(fixed or {})
    free = np.array([p not in fixed for p in names])
    fixed_vec = np.array([fixed.get(p, 0.5 * (box[p][0] + box[p][1])) for p in names], float)
    base_spec = _Spec(nominal, tuple(names), lower, upper, free, fixed_vec)
    t0 = time.perf_counter()
    say(f"diagnosis of {nominal}, held out {heldout!r}, trained on {d.train}: baseline, {seeds} seeds")
    # the baseline needs no criterion of its own: each round's control (the same model continued
    # with the refits' budget) is the reference the candidates are judged against
    base = _fit_groups(
        d, "baseline", {nominal: (base_spec, [None] * seeds)}, generations, substeps, criterion=False
    )[nominal]
    if base.diverged:
        say(
            f"the nominal {nominal!r} fitted on {d.train} diverges on some experiment's input even at "
            f"{max_substeps} substeps ({base.step['change']}); diagnosing on, the held-out figures "
            "of a diverging model are reported as diverged"
        )
    timing["baseline"] = time.perf_counter() - t0
    say(
        f"baseline: training cost {base.best.best_cost:.4g} %, seeds converged {base.converged} "
        f"({len(base.agreeing)}/{seeds} agree), {base.substeps} substep(s)"
    )
    theta = base.best.best
    model = get_model(nominal)

    # ---- preconditions (training outputs only) ----------------------------------------------
    t0 = time.perf_counter()
    s0 = base.substeps

    def sim(p, u, dt, *, substeps=1):
        # the checks' substeps count in multiples of the baseline's own
        return model.simulate(p, u, dt, substeps=substeps * s0, hold=hold, **d.record)

    train_floors = {
        lab: gapmod.noise_floor(y, y - d.predict(base.best, lab, s0), d.fs, input=u)
        for lab, u, y in d.train_records
    }
    integ = gapmod.integrator_check(sim, theta, d.records, d.dt)
    ident = gapmod.identifiability(
        sim, theta, names, free, d.train_records, d.dt, residual_mse=base.best.best_cost
    )
    # motion scales from every input the nominal integrates (one it diverges on would make them inf)
    finite_inputs = [u for lab, u, _ in d.records if np.all(np.isfinite(d.predict(base.best, lab, s0)))]
    scales = priors.fit_scales(nominal, theta, finite_inputs, d.dt, substeps=s0, hold=hold, **d.record)
    timing["preconditions"] = time.perf_counter() - t0

    # where fits: the nominal on each training experiment alone (the held-out one is never fitted)
    t0 = time.perf_counter()
    where_jobs = []
    for lab in d.train:
        key = d.key("where", nominal, f"train={lab}")
        init = _jittered(base.best.population, theta, free, d.rng(key), lower, upper)
        where_jobs.append(d.job(key, base_spec, [lab], where_generations, init, s0))
    where_res = d.run(where_jobs)
    timing["where"] = time.perf_counter() - t0

    # ---- 2. rounds ---------------------------------------------------------------------------
    rounds: list[dict] = []
    accepted: list[str] = []
    cur = base
    for r in range(1, max_effects + 1):
        remaining = [e for e in cand if e not in accepted]
        if not remaining:
            break
        rnd = _round(d, r, cur, remaining, scales, min_gain if r == 1 else min_gain_next)
        timing[f"round{r}"] = rnd["seconds"]
        rounds.append(rnd)
        if rnd["accepted"] is None:
            break
        accepted.append(rnd["accepted"])
        cur = rnd["groups"][rnd["accepted"]]
        # a further round only on a gap the accepted model still leaves on the training data: in
        # its criterion, and in its fit of the training experiments themselves. Once that fit is at
        # their noise floor, what a further term gains in cross-validation is the estimation error
        # of the first effect from a single experiment (a fold refit), not a second effect
        j = rnd["judge"]
        train_floor = sum(
            gapmod.combined_floor([f, _floor_of(d, cur, lab)]) for lab, f in train_floors.items()
        )
        rnd["train_floor"] = train_floor
        if not cur.value > max(gap_factor * j["criterion_floor"], j["criterion_floor"] + 1e-3):
            break
        if not cur.best.best_cost > gap_factor * train_floor:
            say(
                f"no further round: {cur.spec.name} fits the training experiments to their noise floor "
                f"({cur.best.best_cost:.4g} % against {train_floor:.4g} %)"
            )
            break

    # ---- 3. verdict (training only) ---------------------------------------------------------
    first = rounds[0]
    j1 = first["judge"]
    if accepted:
        verdict = accepted[0]
    else:
        verdict = "unknown" if j1["significant"] else "none"
    reference = first["reference"]

    # ---- 4. the held-out experiment ---------------------------------------------------------
    s_h = d.scored[heldout]  # simulated from the record's start, judged on its scored samples
    u_h = d.inputs[heldout][s_h]
    y_h = next(y for lab, _, y in d.records if lab == heldout)[s_h]
    final = cur if accepted else reference
    pred_before = d.predict(reference.best, heldout, reference.substeps)[s_h]
    pred_after = d.predict(final.best, heldout, final.substeps)[s_h]
    before = reference.best.mse[heldout]
    after = final.best.mse[heldout] if accepted else before
    floors_h = [
        gapmod.noise_floor(y_h, y_h - pred, d.fs, input=u_h)
        for pred in (pred_before, pred_after)
        if np.all(np.isfinite(pred))
    ]
    floor_h = gapmod.combined_floor(floors_h) if floors_h else gapmod.noise_floor(y_h, None, d.fs)["floor"]
    held_significant = bool(before > max(gap_factor * floor_h, floor_h + 1e-3))
    shrink_seeds = []
    if accepted:
        for k in final.agreeing:
            s = gapmod.shrink(before, final.seeds[k].mse[heldout], floor_h)
            if s is not None:
                shrink_seeds.append(s)

    matrix = {r.experiments[0]: dict(r.mse) for r in where_res}
    matrix["joint"] = dict(base.best.mse)
    nominal_states = {}
    for lab, u, _ in d.records:
        st = effects.states(nominal, theta, u, d.dt, substeps=s0, hold=hold, **d.record)
        nominal_states[lab] = {"x": st["x"][d.scored[lab]], "v": st["v"][d.scored[lab]]}
    preds = {lab: d.predict(base.best, lab, s0)[d.scored[lab]] for lab in d.labels}
    scored = [(lab, u[d.scored[lab]], y[d.scored[lab]]) for lab, u, y in d.records]
    where = wheremod.where_maps(scored, preds, nominal_states, d.fs, matrix=matrix)
    where["summary"]["heldout_mse"] = base.best.mse[heldout]

    ranking = []
    for row in first["rows"]:
        grp = first["groups"].get(row["effect"])
        status = "not refitted" if grp is None else ("diverged" if grp.status == "diverged" else "refitted")
        ranking.append(
            {
                "effect": row["effect"],
                "score": row["score"],
                "p_value": row["p_value"],
                "criterion": None if grp is None else grp.value,
                "heldout_mse": None if grp is None or grp.diverged else grp.best.mse.get(heldout),
                "status": status,
            }
        )
    criterion_name = (
        "leave-one-training-experiment-out cross-validation: sum of eq. 8 MSE on each training "
        "experiment of the model refitted on the others"
        if d.folds
        else "Akaike's final prediction error of the training cost over every training experiment, "
        "C (N_eff + k) / (N_eff - k)"
    )
    fits = {"baseline": base.record()}
    for r_i, rnd in enumerate(rounds, start=1):
        fits[f"round{r_i}/control"] = rnd["reference"].record()
        for e, grp in rnd["groups"].items():
            fits[f"round{r_i}/{e}"] = grp.record()
    out = {
        "nominal_model": nominal,
        "heldout": heldout,
        "baseline": {
            "params": dict(zip(names, theta, strict=True)),
            "mse": dict(base.best.mse),
            "cost": base.best.best_cost,
            "converged": base.converged,
            "substeps": base.substeps,
            "seeds": {
                "train_cost": [r.best_cost for r in base.seeds],
                "agreeing": base.agreeing,
                "heldout_mse": [r.mse[heldout] for r in base.seeds],
            },
        },
        "where": where,
        "ranking": ranking,
        "effect": verdict,
        "effects": accepted,
        "model": final.spec.name if accepted else nominal,
        "chosen_by": {
            "on": "training data only",
            "training_experiments": d.train,
            "criterion": criterion_name,
            "folds": [{"validate": v, "fit_on": list(f)} for v, f in d.folds],
            "floor": j1["criterion_floor"],
            "reference": {"model": reference.spec.name, "value": reference.value, "spread": reference.spread},
            "values": {e: g.value for e, g in first["groups"].items()},
            "significant": j1["significant"],
            "margin": j1["margin"],
            "best": j1["best"],
        },
        "strength": {
            "share_of_training_gap": j1["strength"] if accepted else None,
            "spread_over_seeds": j1["strength_spread"] if accepted else None,
            "best_candidate": j1["best"],
            "best_candidate_share": j1["strength"],
        },
        "verdict_help": VERDICT_HELP["effect" if accepted else verdict],
        "refit": {
            "model": final.spec.name,
            "params": dict(zip(final.best.param_names, final.best.best, strict=True)),
            "mse": dict(final.best.mse),
            "converged": final.converged,
            "substeps": final.substeps,
        }
        if accepted
        else None,
        "gap": {
            "before": before,
            "after": after,
            "floor": floor_h,
            "shrink": gapmod.shrink(before, after, floor_h) if accepted else 0.0,
            "shrink_per_seed": shrink_seeds,
            "shrink_spread": robust_spread(shrink_seeds),
            "significant": held_significant,
            # which of the two held-out predictions diverge (their MSE is then null, never a number)
            "diverged": [k for k, v in (("before", before), ("after", after)) if not np.isfinite(v)],
        },
        "rounds": [
            {
                "ranking": [
                    {k: row[k] for k in ("effect", "score", "p_value", "grid_point")} for row in rnd["rows"]
                ],
                "refitted": list(rnd["groups"]),
                "rescued": rnd["rescued"],
                "judge": rnd["judge"],
                "ablation": rnd["ablation"],
                "accepted": rnd["accepted"],
                "min_gain": rnd["min_gain"],
                "train_floor": rnd.get("train_floor"),
                "heldout": {
                    e: (None if g.diverged else g.best.mse.get(heldout)) for e, g in rnd["groups"].items()
                },
                "status": {e: g.status for e, g in rnd["groups"].items()},
            }
            for rnd in rounds
        ],
        "fits": fits,
        "preconditions": {
            "noise_floor": {lab: f["floor"] for lab, f in train_floors.items()},
            "heldout_floor": floor_h,
            "noise_floor_detail": train_floors,
            "integrator": integ,
            "step_tolerance": d.step_tol,
            "identifiability": ident,
            "scales": {
                "x_rms": scales.x_rms,
                "v_rms": scales.v_rms,
                "v_rms_min": scales.v_rms_min,
                "travel": scales.travel,
                "k_ref": scales.k_ref,
                "omega": scales.omega,
            },
        },
        "settings": settings,
        "timing": {
            **timing,
            "total": time.perf_counter() - t_start,
            "fits": d.n_fits,
            "fit_time": d.fit_time,
        },
    }
    say(
        f"verdict {verdict!r}; held-out {heldout!r}: before {before:.4g} %, after {after:.4g} %, "
        f"floor {floor_h:.3g} % ({d.n_fits} fits, {time.perf_counter() - t_start:.0f} s)"
    )
    return _jsonable(out)
