"""``diagnose``: where a nominal model misses measured data, which unmodelled effect causes it, and
how far the gap on a held-out experiment shrinks once the effect is added.

Steps (every DE fit goes through the caller's :data:`~pipeline.diagnose.fitting.FitFn`, in batches
of independent jobs: the baseline; the refits with the control and the where fits; a rescue batch
when needed; one batch per further round):

1. **Baseline** (batch 1): the nominal model fitted by DE on every experiment but the held-out one
   (summed eq. 8 cost), ``seeds`` independent seeds. Then the preconditions: the noise floor of each
   experiment (:func:`pipeline.diagnose.gap.noise_floor`), the integrator step check and the
   identifiability of the nominal parameters (:mod:`pipeline.diagnose.gap`).
2. **Which**, cheaply: a score test of every applicable effect at the baseline
   (:func:`pipeline.diagnose.which.score_tests`), ranked by the share of the residual it explains
   beyond re-tuning the nominal.
3. Batch 2: the ``top_k`` candidates refitted by DE (nominal + effect, warm-started from each seed's
   baseline population, :func:`pipeline.diagnose.which.refit_init`); a control that continues the
   nominal for the same generations (so an effect is never credited with what more DE would have
   found); and the **where** fits: the nominal on each experiment alone (warm-started, fewer
   generations) for the train/test MSE matrix.
4. **Acceptance** on the held-out experiment only: the candidate with the lowest held-out MSE
   (each candidate's seed chosen by its training cost) is accepted when its improvement beats the
   seed-to-seed spread and a share of the gap (:func:`pipeline.diagnose.which.accept`). The held-out
   experiment thus chooses among the refits as well as judging them: a mild optimism, bounded by
   the few candidates. When none of the ``top_k`` is accepted and the gap is above ``gap_factor``
   times the floor, the remaining candidates are refitted too (one more batch) before giving up.
   No acceptance: ``"none"`` when the held-out MSE is within ``gap_factor`` of the noise floor,
   else ``"unknown"`` (a gap no candidate explains).
5. With one effect accepted and a gap still above ``gap_factor`` times the floor, steps 2-4 are
   repeated from the accepted model for a second effect (batch 3), up to ``max_effects``, unless
   the rest is within twice the accepted model's integrator step change (1 against 2 substeps)
   or the accepted model already fits the training experiments to ``gap_factor`` times their
   floors (then a second term could only be tuned to the held-out extrapolation).
6. **How much**: ``gap = {before, after, floor, shrink}`` on the held-out experiment, with
   ``shrink = (before - after) / (before - floor)``.

DE settings per stage (defaults; F 0.5, CR 0.9, rand1bin, population 30 throughout). The baseline
starts from the whole box and needs to converge, since its seed spread is the acceptance yardstick:
150 generations bring the four seeds of the linear nominal to within about 1e-7 % of each other on the
blind sets. The refits start at the baseline's population moved along the score test's one-step
estimate and need about half (80); the nominal control gets the same 80 so that the comparison is
fair. The where fits only rank experiments against each other: 40 warm-started generations.
Measured on the project's 2-core machine (shared, one core per diagnosis): a linear diagnosis of
three experiments of 1500 samples takes 5-8 s, of 4000 samples about 18 s; a blind batch of 40
such 1500-sample sets 290 s. Models with ``bw_exponent`` run on the scalar kernel (a ``pow``
per step) and make Bouc-Wen diagnoses that refit it 3-7 times slower (20-45 s at 1500 samples).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping, Sequence

import numpy as np
import xarray as xr

from pipeline.data import experiment_arrays
from pipeline.databox import diagnosis_box
from pipeline.diagnose import gap as gapmod
from pipeline.diagnose import where as wheremod
from pipeline.diagnose import which as whichmod
from pipeline.diagnose.checks import check_diagnosable
from pipeline.diagnose.fitting import FitFn, FitJob, FitResult, job_seed
from pipeline.models import effects, get_model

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


def _scales(nominal: str, params: np.ndarray, records, dt: float, substeps: int, hold: str) -> effects.Scales:
    """Motion scales of the fitted nominal on every experiment's input (no output is used)."""
    x_rms, v_rms, travel = [], [], []
    for _, u, _y in records:
        st = effects.states(nominal, params, u, dt, substeps=substeps, hold=hold)
        x_rms.append(float(np.sqrt(np.mean(st["x"] ** 2))))
        v_rms.append(float(np.sqrt(np.mean(st["v"] ** 2))))
        travel.append(float(st["s"][-1]))
    k_ref, m_ref = effects.nominal_stiffness(nominal, params)
    return effects.Scales(
        x_rms=max(x_rms),
        v_rms=max(v_rms),
        v_rms_min=min(v_rms),
        travel=max(travel),
        k_ref=k_ref,
        m_ref=m_ref,
        dt=dt,
    )


class _Diagnosis:
    """State shared by the steps of one diagnosis (kept private: :func:`diagnose` is the API)."""

    def __init__(self, dataset, nominal, heldout, fit, settings) -> None:
        self.ds = dataset
        self.nominal = nominal
        self.heldout = heldout
        self.fit = fit
        self.cfg = settings
        self.records = experiment_arrays(dataset)
        self.labels = [lab for lab, _, _ in self.records]
        self.train = [lab for lab in self.labels if lab != heldout]
        self.train_records = [rec for rec in self.records if rec[0] != heldout]
        self.fs = float(dataset.attrs["fs"])
        self.dt = 1.0 / self.fs
        self.n_fits = 0
        self.fit_time = 0.0

    def key(self, *parts: str) -> str:
        return "/".join([p for p in (self.cfg["key_prefix"], *parts) if p])

    def run(self, jobs: Sequence[FitJob]) -> list[FitResult]:
        results = self.fit(list(jobs))
        if len(results) != len(jobs):
            raise RuntimeError(f"the fit function returned {len(results)} results for {len(jobs)} jobs")
        for job, res in zip(jobs, results, strict=True):
            if res.key != job.key:
                raise RuntimeError(f"fit result {res.key!r} returned for job {job.key!r}: order lost")
        self.n_fits += len(jobs)
        self.fit_time += sum(r.wall_time for r in results)
        return results

    def job(self, key, model, names, lower, upper, free, fixed, experiments, generations, init=None):
        c = self.cfg
        return FitJob(
            key=key,
            model=model,
            param_names=tuple(names),
            lower=np.asarray(lower, float),
            upper=np.asarray(upper, float),
            free=np.asarray(free, bool),
            fixed=np.asarray(fixed, float),
            experiments=tuple(experiments),
            pop_size=c["pop_size"],
            generations=generations,
            F=c["F"],
            CR=c["CR"],
            strategy=c["strategy"],
            seed=job_seed(c["seed"], key),
            init=init,
            substeps=c["substeps"],
            hold=c["hold"],
        )

    def rng(self, key: str) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence(job_seed(self.cfg["seed"], key + "/init")))


def _jittered(population: np.ndarray, best: np.ndarray, free: np.ndarray, rng, lower, upper) -> np.ndarray:
    """A continuation population: the final one with 2 % relative jitter, member 0 the best."""
    pop = population * (1.0 + 0.02 * rng.standard_normal(population.shape))
    pop = np.where(free[None, :], pop, population)
    pop[0] = best
    return np.clip(pop, lower, upper)[:, free]


def _pick(results: Sequence[FitResult]) -> FitResult:
    """The result with the lowest training cost (never the held-out MSE)."""
    return min(results, key=lambda r: r.best_cost)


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
    min_gain: float = 0.2,
    min_gain_next: float = 0.5,
    gap_factor: float = 1.5,
    key_prefix: str = "",
) -> dict:
    """Diagnose the gap between ``nominal`` and ``dataset``, proven on the ``heldout`` experiment.

    Parameters
    ----------
    dataset : measured data in the layout of :mod:`pipeline.data`, at least two experiments.
    nominal : the nominal model, a family of :data:`pipeline.models.effects.FAMILIES`.
    heldout : label of the experiment kept out of every fit and used to judge the effects.
    fit : the fitting service (:func:`pipeline.diagnose.fitting.fit_local` or a Dask-backed one).
    seeds : independent DE runs per fit (their spread is the acceptance margin's yardstick).
    pop_size, generations : DE population and baseline generations.
    refit_generations : generations of the warm-started refits and of the nominal control.
    where_generations : generations of the single-experiment fits of the MSE matrix.
    F, CR, strategy : DE settings (every stage).
    top_k : candidates refitted per round.
    max_effects : effects accepted at most (1 or 2 rounds; more rounds are allowed).
    candidates : effects to consider (default: every effect the family takes).
    bounds : nominal search box ``{param: (lo, hi)}``, per parameter; the others take the data box
        of the training experiments (:func:`pipeline.databox.diagnosis_box`).
    fixed : nominal parameters held at a known value (``{"m": 1.0}``).
    substeps : RK4 steps per sample in every fit.
    hold : input hold between samples, ``"zoh"`` (default) or ``"linear"``.
    seed : root of every random stream (each job's stream is keyed by its name).
    min_gain : share of the gap above the floor an accepted effect must close at least.
    min_gain_next : the same for a second (third, ...) effect: stricter, because once the main
        effect is in, an extra term mostly buys a little of the first refit's unconverged rest.
    gap_factor : a held-out MSE below ``gap_factor`` times the floor counts as "at the floor".
    key_prefix : prepended to every job key (a dataset id when several share a store).

    Returns
    -------
    dict
        The ``diagnosis.json`` structure of DESIGN.md: ``nominal_model``, ``heldout``,
        ``baseline {params, mse, cost, seeds}``, ``where {...}``, ``ranking [{effect, score,
        p_value, heldout_mse}]``, ``effect`` (the first accepted effect, ``"none"`` or
        ``"unknown"``), ``gap {before, after, floor, shrink}``; and ``effects`` (every accepted
        effect in order), ``model`` (the final model name), ``refit {model, params, mse}``,
        ``rounds`` (per round: ranking, candidates' held-out MSE per seed, margin), ``preconditions``
        (noise floors, integrator step, identifiability), ``settings`` and ``timing``.
    """
    t_start = time.perf_counter()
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
    if kinds != (fam.input_kind, fam.output_kind):
        raise ValueError(
            f"model {nominal!r} takes {fam.input_kind} in and {fam.output_kind} out; the dataset has "
            f"input_kind={kinds[0]!r}, output_kind={kinds[1]!r}"
        )
    cand = list(fam.effects if candidates is None else candidates)
    for e in cand:
        effects.parse_name(f"{nominal}+{e}")  # refuses unknown or inapplicable effects
    if seeds < 1 or top_k < 1 or max_effects < 1:
        raise ValueError(
            f"need seeds >= 1, top_k >= 1, max_effects >= 1; got {seeds}, {top_k}, {max_effects}"
        )
    settings = dict(
        seeds=seeds,
        pop_size=pop_size,
        generations=generations,
        refit_generations=refit_generations,
        where_generations=where_generations,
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
        key_prefix=key_prefix,
    )
    d = _Diagnosis(dataset, nominal, heldout, fit, settings)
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
    t0 = time.perf_counter()
    base_jobs = [
        d.job(
            d.key("baseline", nominal, f"s{k}"),
            nominal,
            names,
            lower,
            upper,
            free,
            fixed_vec,
            d.train,
            generations,
        )
        for k in range(seeds)
    ]
    base_res = d.run(base_jobs)
    timing["baseline"] = time.perf_counter() - t0
    base_best = _pick(base_res)
    theta = base_best.best
    model = get_model(nominal)

    # ---- preconditions ----------------------------------------------------------------------
    t0 = time.perf_counter()
    simulate = functools.partial(model.simulate, hold=hold)
    preds = {lab: simulate(theta, u, d.dt, substeps=substeps) for lab, u, _ in d.records}
    floors = {lab: gapmod.noise_floor(y, y - preds[lab], d.fs) for lab, _, y in d.records}
    floor = floors[heldout]["floor"]
    integ = gapmod.integrator_check(simulate, theta, d.records, d.dt)
    ident = gapmod.identifiability(
        simulate, theta, names, free, d.train_records, d.dt, residual_mse=base_best.best_cost
    )
    scales = _scales(nominal, theta, d.records, d.dt, substeps, hold)
    timing["preconditions"] = time.perf_counter() - t0

    # ---- 2. score tests, round 1 ------------------------------------------------------------
    t0 = time.perf_counter()
    rows1 = whichmod.score_tests(
        nominal, theta, free, cand, d.train_records, d.dt, scales, substeps=substeps, hold=hold
    )
    timing["score_tests"] = time.perf_counter() - t0

    # ---- 3. batch 2: control, refits, where fits ---------------------------------------------
    t0 = time.perf_counter()
    control_jobs = []
    for k, res in enumerate(base_res):
        key = d.key("control", nominal, f"s{k}")
        init = _jittered(res.population, res.best, free, d.rng(key), lower, upper)
        control_jobs.append(
            d.job(key, nominal, names, lower, upper, free, fixed_vec, d.train, refit_generations, init)
        )
    refit_jobs, refit_meta = _refit_jobs(
        d, nominal, base_res, lower, upper, free, rows1[:top_k], scales, "refit1"
    )
    where_jobs = []
    for lab in d.labels:
        key = d.key("where", nominal, f"train={lab}")
        init = _jittered(base_res[0].population, base_res[0].best, free, d.rng(key), lower, upper)
        where_jobs.append(
            d.job(key, nominal, names, lower, upper, free, fixed_vec, [lab], where_generations, init)
        )
    res2 = d.run([*control_jobs, *refit_jobs, *where_jobs])
    timing["refit1"] = time.perf_counter() - t0
    control_res = res2[: len(control_jobs)]
    refit_res = res2[len(control_jobs) : len(control_jobs) + len(refit_jobs)]
    where_res = res2[len(control_jobs) + len(refit_jobs) :]

    # the nominal per seed: baseline or its continuation, whichever trains better
    nominal_per_seed = [_pick([b, c]) for b, c in zip(base_res, control_res, strict=True)]
    current = _pick(nominal_per_seed)
    before = current.mse[heldout]
    spread = _spread([r.mse[heldout] for r in nominal_per_seed])

    round1 = _judge(d, rows1, refit_meta, refit_res, before, floor, spread, min_gain)
    round1 = _rescue(
        d,
        round1,
        nominal,
        base_res,
        lower,
        upper,
        free,
        rows1,
        refit_meta,
        refit_res,
        scales,
        "refit1",
        floor,
    )
    floor = round1["floor"]
    rounds = [round1]
    accepted: list[str] = []
    final = current
    final_per_seed = nominal_per_seed
    baseline_before = before
    if round1["accepted"] is not None:
        accepted.append(round1["accepted"])
        final = round1["result"]
        final_per_seed = round1["per_seed"]

    # ---- 5. further rounds ------------------------------------------------------------------
    while (
        accepted
        and len(accepted) < max_effects
        and final.mse[heldout] > gap_factor * floor
        and rounds[-1]["accepted"] is not None
    ):
        # what is left may be the integrator's: the accepted model at 2 substeps against 1
        step_change = _step_change(d, final)
        rounds[-1]["step_change"] = step_change
        if final.mse[heldout] - floor < 2.0 * step_change:
            break
        # and a further effect must show on the data it is fitted to: once the accepted model fits
        # the training experiments to their noise floor, a held-out gain from one more term is the
        # extrapolation of the first effect's estimate, not a second effect
        train_floor = sum(min(floors[lab]["floor"], _floor_from(d, final, lab)) for lab in d.train)
        rounds[-1]["train_floor"] = train_floor
        if not final.best_cost > gap_factor * train_floor:
            break
        t0 = time.perf_counter()
        stage = f"refit{len(accepted) + 1}"
        base_name = final.model
        base_free, base_lower, base_upper = (rounds[-1][k] for k in ("free", "lower", "upper"))
        remaining = [e for e in cand if e not in accepted]
        if not remaining:
            break
        rows = whichmod.score_tests(
            base_name,
            final.best,
            base_free,
            remaining,
            d.train_records,
            d.dt,
            scales,
            substeps=substeps,
            hold=hold,
        )
        ctl_jobs = []
        for k, res in enumerate(final_per_seed):
            key = d.key("control", base_name, f"s{k}")
            init = _jittered(res.population, res.best, base_free, d.rng(key), base_lower, base_upper)
            ctl_jobs.append(
                d.job(
                    key,
                    base_name,
                    res.param_names,
                    base_lower,
                    base_upper,
                    base_free,
                    res.best,
                    d.train,
                    refit_generations,
                    init,
                )
            )
        r_jobs, r_meta = _refit_jobs(
            d, base_name, final_per_seed, base_lower, base_upper, base_free, rows[:top_k], scales, stage
        )
        res_n = d.run([*ctl_jobs, *r_jobs])
        ctl = res_n[: len(ctl_jobs)]
        per_seed = [_pick([a, b]) for a, b in zip(final_per_seed, ctl, strict=True)]
        cur = _pick(per_seed)
        b_n = cur.mse[heldout]
        s_n = _spread([r.mse[heldout] for r in per_seed])
        rnd = _judge(d, rows, r_meta, res_n[len(ctl_jobs) :], b_n, floor, s_n, min_gain_next)
        rnd = _rescue(
            d,
            rnd,
            base_name,
            final_per_seed,
            base_lower,
            base_upper,
            base_free,
            rows,
            r_meta,
            res_n[len(ctl_jobs) :],
            scales,
            stage,
            floor,
        )
        timing[stage] = time.perf_counter() - t0
        floor = rnd["floor"]
        rounds.append(rnd)
        if rnd["accepted"] is None:
            final, final_per_seed = cur, per_seed
            break
        accepted.append(rnd["accepted"])
        final = rnd["result"]
        final_per_seed = rnd["per_seed"]

    # ---- 6. verdict and gap -----------------------------------------------------------------
    after = final.mse[heldout] if accepted else baseline_before
    gap_significant = bool(baseline_before > max(gap_factor * floor, floor + 1e-3))
    if accepted:
        verdict = accepted[0]
    else:
        verdict = "unknown" if gap_significant else "none"

    matrix = {r.experiments[0]: dict(r.mse) for r in where_res}
    matrix["joint"] = dict(current.mse)
    nominal_states = {}
    for lab, u, _ in d.records:
        st = effects.states(nominal, current.best, u, d.dt, substeps=substeps, hold=hold)
        nominal_states[lab] = {"x": st["x"], "v": st["v"]}
    preds = {lab: simulate(current.best, u, d.dt, substeps=substeps) for lab, u, _ in d.records}
    where = wheremod.where_maps(d.records, preds, nominal_states, d.fs, matrix=matrix)
    where["summary"]["heldout_mse"] = before

    ranking = []
    for row in rows1:
        ranking.append(
            {
                "effect": row["effect"],
                "score": row["score"],
                "p_value": row["p_value"],
                "heldout_mse": round1["heldout"].get(row["effect"]),
            }
        )
    out = {
        "nominal_model": nominal,
        "heldout": heldout,
        "baseline": {
            "params": dict(zip(names, current.best, strict=True)),
            "mse": dict(current.mse),
            "cost": current.best_cost,
            "seeds": {
                "heldout_mse": [r.mse[heldout] for r in nominal_per_seed],
                "train_cost": [r.best_cost for r in nominal_per_seed],
                "spread": spread,
            },
        },
        "where": where,
        "ranking": ranking,
        "effect": verdict,
        "effects": accepted,
        "model": final.model if accepted else nominal,
        "refit": {
            "model": final.model,
            "params": dict(zip(final.param_names, final.best, strict=True)),
            "mse": dict(final.mse),
        }
        if accepted
        else None,
        "gap": {
            "before": baseline_before,
            "after": after,
            "floor": floor,
            "shrink": gapmod.shrink(baseline_before, after, floor) if accepted else 0.0,
            "significant": gap_significant,
        },
        "rounds": [
            {k: v for k, v in rnd.items() if k not in ("result", "per_seed", "free", "lower", "upper")}
            for rnd in rounds
        ],
        "preconditions": {
            "noise_floor": {lab: f["floor"] for lab, f in floors.items()},
            "heldout_floor": floor,
            "noise_floor_detail": floors,
            "integrator": integ,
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
    return _jsonable(out)


def _spread(values: Sequence[float]) -> float:
    v = np.asarray(values, float)
    return float(np.std(v, ddof=1)) if v.size > 1 else 0.0


def _refit_jobs(
    d: _Diagnosis, base_name, base_results, base_lower, base_upper, base_free, rows, scales, stage
):
    """Jobs refitting ``base + effect`` for each score-test row and seed, and their bookkeeping."""
    jobs, meta = [], []
    for row in rows:
        effect = row["effect"]
        spec = effects.EFFECT_SPECS[effect]
        b = effects.effect_bounds(effect, scales)
        fixed_vals = {p: b[p][0] for p in spec.fixed}
        for k, res in enumerate(base_results):
            name, names, vec = whichmod.augmented_vector(base_name, res.best, effect, fixed_vals)
            # by name: the canonical order may put the new effect's parameters between the base's
            lo = dict(zip(res.param_names, base_lower, strict=True))
            hi = dict(zip(res.param_names, base_upper, strict=True))
            fr = dict(zip(res.param_names, np.asarray(base_free, bool), strict=True))
            val = dict(zip(names, vec, strict=True))
            for p in spec.params:
                # a fixed constant's "box" is a point; widen it so the bounds check passes (not searched)
                lo[p], hi[p] = (val[p] - 1.0, val[p] + 1.0) if p in spec.fixed else b[p]
                fr[p] = p not in spec.fixed
            lower = np.array([lo[p] for p in names], float)
            upper = np.array([hi[p] for p in names], float)
            free = np.array([fr[p] for p in names], bool)
            key = d.key(stage, name, f"s{k}")
            init = whichmod.refit_init(
                res.population,
                res.param_names,
                base_free,
                names,
                vec,
                free,
                lower,
                upper,
                effect,
                row,
                d.rng(key),
            )
            jobs.append(
                d.job(key, name, names, lower, upper, free, vec, d.train, d.cfg["refit_generations"], init)
            )
            meta.append((effect, k, jobs[-1]))
    return jobs, meta


def _rescue(d, rnd, base_name, base_results, lower, upper, free, rows, meta, results, scales, stage, floor):
    """When no top-``k`` candidate is accepted but the gap is real, refit the rest and judge all.

    The score test is a local screen: an effect whose derivative at zero the nominal's own
    parameters can mimic (a linear spring beside a Bouc-Wen element with ``alpha + beta = 0``)
    scores near zero yet closes the gap at a finite size. So ``unknown`` is only said after every
    candidate has been refitted.
    """
    g = d.cfg["gap_factor"]
    before = rnd["before"]
    floor = rnd["floor"]
    if rnd["accepted"] is not None or len(rows) <= len(rnd["refitted"]):
        return rnd
    if not before > max(g * floor, floor + 1e-3):
        return rnd
    jobs, meta2 = _refit_jobs(
        d, base_name, base_results, lower, upper, free, rows[len(rnd["refitted"]) :], scales, stage
    )
    res2 = d.run(jobs)
    out = _judge(d, rows, [*meta, *meta2], [*results, *res2], before, floor, rnd["spread"], rnd["min_gain"])
    out["rescued"] = True
    return out


def _step_change(d: _Diagnosis, res: FitResult) -> float:
    """Eq. 8 change (percent) of a fit's held-out prediction from 1 to 2 RK4 substeps."""
    ((_, u, _y),) = experiment_arrays(d.ds, d.heldout)
    sim = get_model(res.model).simulate
    hold = d.cfg["hold"]
    s = d.cfg["substeps"]
    p1 = sim(res.best, u, d.dt, substeps=s, hold=hold)
    p2 = sim(res.best, u, d.dt, substeps=2 * s, hold=hold)
    return float(100.0 * np.mean((p1 - p2) ** 2) / np.var(p2))


def _floor_from(d: _Diagnosis, res: FitResult, label: str | None = None) -> float:
    """Noise floor of an experiment (default the held-out one) read from a fit's residual (an
    upper bound, like the baseline's)."""
    ((_, u, y),) = experiment_arrays(d.ds, label or d.heldout)
    pred = get_model(res.model).simulate(res.best, u, d.dt, substeps=d.cfg["substeps"], hold=d.cfg["hold"])
    if not np.all(np.isfinite(pred)):
        return float("inf")
    return gapmod.noise_floor(y, y - pred, d.fs)["floor"]


def _judge(d: _Diagnosis, rows, meta, results, before, floor, spread, min_gain) -> dict:
    """Pick and judge the refitted candidates of one round on the held-out experiment.

    The held-out floor is first tightened with the best candidate's residual: every estimate is an
    upper bound (signal or misfit reaching the noise band adds to it), and a model closer to the
    data leaves less misfit there, which matters for an acceleration output whose misfit is
    broadband.
    """
    heldout = d.heldout
    by_effect: dict[str, list[FitResult]] = {}
    job_of: dict[str, FitJob] = {}
    for (effect, _k, job), res in zip(meta, results, strict=True):
        by_effect.setdefault(effect, []).append(res)
        job_of[effect] = job
    chosen = {e: _pick(rs) for e, rs in by_effect.items()}
    held = {e: r.mse[heldout] for e, r in chosen.items()}
    best_effect = min(held, key=held.get) if held else None
    ok, margin = (False, 0.0)
    floor_in = floor
    if best_effect is not None:
        floor = min(floor, _floor_from(d, chosen[best_effect]))
        ok, margin = whichmod.accept(before, held[best_effect], floor, spread, min_gain=min_gain)
    rnd = {
        "ranking": [
            {
                "effect": r["effect"],
                "score": r["score"],
                "p_value": r["p_value"],
                "grid_point": r["grid_point"],
            }
            for r in rows
        ],
        "refitted": list(by_effect),
        "rescued": False,
        "before": before,
        "spread": spread,
        "margin": margin,
        "min_gain": min_gain,
        "floor": floor,
        "floor_before_round": floor_in,
        "heldout": held,
        "heldout_per_seed": {e: [r.mse[heldout] for r in rs] for e, rs in by_effect.items()},
        "train_cost": {e: r.best_cost for e, r in chosen.items()},
        "params": {e: dict(zip(r.param_names, r.best, strict=True)) for e, r in chosen.items()},
        "accepted": best_effect if ok else None,
        "result": chosen.get(best_effect) if ok else None,
        "per_seed": by_effect.get(best_effect) if ok else None,
    }
    # the accepted model's free mask and box, for the next round
    job = job_of.get(best_effect) if ok else None
    rnd["free"], rnd["lower"], rnd["upper"] = (
        (job.free, job.lower, job.upper) if job is not None else (None, None, None)
    )
    return rnd
