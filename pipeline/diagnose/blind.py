"""Blind tests of the diagnosis: out-of-class datasets with one withheld mechanism (or none), and
their scoring.

Each dataset is a hidden truth of :mod:`pipeline.diagnose.truths` -- the nominal system (the
reference parameters jittered by 10 %) plus at most one mechanism written with *other* equations
than the effect library's, integrated by that module's own RK4 at 32 steps per sample from a
continuous-time input -- at several input levels (default three, ``low``, ``mid``, ``high`` at 30,
60 and 100 % of the paper's 9.92 N RMS). Per dataset the input is a random-phase multisine or a
Butterworth-filtered Gaussian record (read through a cubic spline), band-limited at 20-40 Hz
(1.5-3 times the nominal's resonance near 13 Hz), and
the measurement noise (2 % of each experiment's output RMS) white, AR(1) with a coefficient of
0.5-0.9, or 1/f. The diagnosis sees only the sampled records; the labels (mechanism, law, severity,
parameters, input and noise kinds) are returned separately. Nothing here calls the effect library's
kernel: it provides only the vocabulary (which labels each nominal can name).

The diagnosis reads the sampled input with the band-limited hold (``conf/sweep/blind.yaml``): the
truths' inputs are continuous and band-limited (an exact multisine, a spline through noise low-passed
at 20-40 Hz, 125 Hz Nyquist), which is what the README's rule for ``data.input_hold`` names. With
the linear hold (protocol 2, before the effect library took every hold) the nominal model at the
truth's parameters missed a nominal truth by 0.01-0.035 % (eq. 8 MSE) and, refitted, by
0.002-0.008 %, 5-20 % of the 0.04 % that a 2 % noise gives: an input-correlated residual on a correct
model, which under red noise turned nulls into ``unknown`` (tuning seeds 1-4 and scoring seed
20261222).

Severities are drawn log-uniformly in ranges relative to the truth's motion on the held-out input
(:data:`pipeline.diagnose.truths.SEVERITY`) and then kept visible: a first-order refit of the
nominal's parameters to the training experiments (least squares on the truth's own parameter
sensitivities) must leave, on the held-out experiment, a residual between ``visibility[0]`` and
``visibility[1]`` times the noise RMS, and on the training experiments themselves at least
``train_visibility`` times it; a draw outside is scaled by 1.5 (up to 12 times, and never past
:data:`pipeline.diagnose.truths.SEVERITY_CAP`). The second
condition follows from the protocol: the diagnosis chooses on the training experiments only, so a
mechanism they show below their noise is one it must answer ``none`` to (mechanisms that grow with
amplitude, scaled to be seen on the held-out ``high`` level only, showed 1.05-1.5 times the noise
floor on ``low`` and ``mid``; scoring seed 20261223). Mechanisms
the library cannot express for a nominal (``contact``, ``input_deadzone`` before they joined it) are
scored as correct when the diagnosis answers ``unknown``.

Seed split
----------
The datasets of root seed ``s`` are ``SeedSequence((s, i))``. **Tuning seeds 1-99**: anything
looked at while developing the study or adjusting the diagnosis. **Scoring seed 20261224** (the
default of ``conf/sweep/blind.yaml``): only for the reported figures, never for adjusting anything.
A scoring seed whose misses led to a change is retired (:data:`RETIRED_SCORING_SEEDS`) and a fresh
one takes its place: 20261222 scored protocol 2; 20261223 scored protocol 3, and its misses led to
the training visibility and to protocol 4 (the FPE criterion).

Scoring (:func:`score_blind`): confusion matrix of the named effect against the truth, top-1
accuracy, false-positive rate on the no-effect sets (an effect named where there is none), and the
median shrink where the effect was named correctly.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import xarray as xr

from pipeline.data import make_dataset
from pipeline.diagnose import truths
from pipeline.models import effects
from pipeline.models.boucwen import REFERENCE as BOUCWEN_REFERENCE

#: nominal truth per family (the paper's reference system)
TRUTH = {
    "linear": np.array([1.0, 20.0, 6680.0]),
    "boucwen": BOUCWEN_REFERENCE.copy(),
}
INPUT_RMS = {"linear": 9.92, "boucwen": 9.92}
#: the root seed of the reported figures; seeds 1-99 are for tuning (module docstring)
SCORING_SEED = 20261224
TUNING_SEEDS = range(1, 100)
#: former scoring seeds, now looked at: 20261222 scored protocol 2 with the linear hold, and its
#: misses showed the two changes of protocol 3 (band-limited hold, measured-noise floor); 20261223
#: scored protocol 3, and its misses showed mechanisms the training experiments did not show and a
#: criterion (cross-validation across levels) that penalised the right family
RETIRED_SCORING_SEEDS = (20261222, 20261223)


def _assign(n: int, candidates: Sequence[str], none_fraction: float, rng) -> list[str]:
    """``round(n none_fraction)`` 'none' labels and the rest spread evenly over the effects, shuffled."""
    n_none = round(n * none_fraction)
    labels = ["none"] * n_none
    labels += [candidates[i % len(candidates)] for i in range(n - n_none)]
    order = rng.permutation(n)
    return [labels[i] for i in order]


def _visibility(
    effect: Mapping[str, np.ndarray],
    jac: Mapping[str, np.ndarray],
    sigma: Mapping[str, float],
    heldout: str,
) -> tuple[float, float]:
    """Residual RMS over the noise RMS after a first-order refit of the nominal: on the held-out
    experiment, and on the training experiments it was refitted to.

    With ``d_e`` the effect's change of the output on experiment ``e``, ``J_e`` the nominal's
    sensitivities there and ``sigma_e`` the noise RMS, ``delta = argmin sum_train |(d_e - J_e
    delta) / sigma_e|^2``; the results are ``rms(d_h - J_h delta) / sigma_h`` and the RMS over
    every training sample of ``(d_e - J_e delta) / sigma_e``.
    """
    train = [e for e in effect if e != heldout]
    a = np.concatenate([jac[e] / sigma[e] for e in train])
    b = np.concatenate([effect[e] / sigma[e] for e in train])
    delta = np.linalg.lstsq(a, b, rcond=None)[0]
    r = effect[heldout] - jac[heldout] @ delta
    return float(np.sqrt(np.mean(r**2)) / sigma[heldout]), float(np.sqrt(np.mean((b - a @ delta) ** 2)))


def _sensitivities(
    nominal: str,
    theta: np.ndarray,
    us: np.ndarray,
    y0: np.ndarray,
    dt: float,
    substeps: int,
    eps: float = 1e-5,
) -> np.ndarray:
    """``d y / d ln theta_j`` of the nominal truth (output ``y0`` at ``theta``) by forward differences."""
    cols = []
    for j in range(theta.size):
        th = theta.copy()
        th[j] *= 1.0 + eps
        cols.append((truths.Truth(nominal, th).simulate_stages(us, y0.size, dt, substeps) - y0) / eps)
    return np.column_stack(cols)


def make_blind_datasets(
    n: int,
    *,
    seed: int,
    nominal: str = "linear",
    candidates: Sequence[str] | None = None,
    n_samples: int = 1500,
    levels: Mapping[str, float] | None = None,
    nsr: float = 2.0,
    none_fraction: float = 0.2,
    heldout: str = "high",
    fs: float = 250.0,
    jitter: float = 0.1,
    truth_substeps: int = 32,
    input_kinds: Sequence[str] = ("multisine", "gaussian"),
    noise_kinds: Sequence[str] = ("white", "ar1", "pink"),
    band: tuple[float, float] = (20.0, 40.0),
    visibility: tuple[float, float] = (2.0, 40.0),
    train_visibility: float = 1.0,
) -> tuple[list[xr.Dataset], list[dict]]:
    """Out-of-class withheld-mechanism datasets and their labels.

    Parameters
    ----------
    n : number of datasets.
    seed : root of every random stream (dataset ``i`` uses ``SeedSequence((seed, i))``); see the
        module docstring for which seeds are for tuning and which for scoring.
    nominal : ``"linear"`` or ``"boucwen"``.
    candidates : mechanisms to hide (default: every label of
        :data:`pipeline.diagnose.truths.TRUTH_LABELS` for the nominal); dealt round-robin so every
        one appears about equally often.
    n_samples : samples per experiment.
    levels : ``{label: input RMS as a fraction of the reference RMS}`` (default low 0.3, mid 0.6,
        high 1.0).
    nsr : output noise-to-signal ratio in percent (eq. 16), each experiment scaled to its own output.
    none_fraction : share of datasets without a mechanism.
    heldout : the label the diagnosis should hold out (recorded in the labels).
    fs : sampling rate in Hz.
    jitter : relative standard deviation of the nominal truth around :data:`TRUTH`.
    truth_substeps : RK4 steps per sample of the truth simulation.
    input_kinds : drawn per dataset among ``"multisine"`` and ``"gaussian"`` (filtered).
    noise_kinds : drawn per dataset among ``"white"``, ``"ar1"`` (coefficient 0.5-0.9), ``"pink"``.
    band : range of the input's upper band edge (Hz), drawn per dataset (the multisine starts at
        0.5 Hz).
    visibility : the accepted range of the held-out residual over the noise RMS after a
        first-order refit of the nominal (:func:`_visibility`).
    train_visibility : the least residual on the training experiments over the noise RMS after
        that refit (a mechanism the diagnosis can see on the data it may choose on).

    Returns
    -------
    ``(datasets, labels)``: the datasets (layout of :mod:`pipeline.data`, attrs carry nothing about
    the truth) and per dataset ``{"index", "effect", "law", "severity", "params", "nominal_params",
    "heldout", "nsr", "input", "band_hz", "noise", "ar1", "visibility", "train_visibility"}``.
    """
    if nominal not in truths.TRUTH_LABELS:
        raise ValueError(f"no blind truths for nominal {nominal!r}; known: {', '.join(truths.TRUTH_LABELS)}")
    cand = list(truths.TRUTH_LABELS[nominal] if candidates is None else candidates)
    bad = [c for c in cand if c not in truths.TRUTH_LABELS[nominal]]
    if bad:
        raise ValueError(f"no {nominal} truth hides {bad}; known: {', '.join(truths.TRUTH_LABELS[nominal])}")
    levels = dict(levels or {"low": 0.3, "mid": 0.6, "high": 1.0})
    if heldout not in levels:
        raise ValueError(f"heldout={heldout!r} is not one of the levels {list(levels)}")
    fam = effects.FAMILIES[nominal]
    names = truths.NOMINAL_PARAMS[nominal]
    dt = 1.0 / fs
    ns = truth_substeps
    t = np.arange(n_samples) * dt
    plan = _assign(n, cand, none_fraction, np.random.default_rng(np.random.SeedSequence((seed, n, 7))))
    datasets, labels = [], []
    for i, effect in enumerate(plan):
        rng = np.random.default_rng(np.random.SeedSequence((seed, i)))
        theta = TRUTH[nominal] * (1.0 + jitter * rng.standard_normal(TRUTH[nominal].size))
        if nominal == "boucwen":
            theta[3] = -abs(theta[3])  # keep beta's sign
        kind = str(rng.choice(list(input_kinds)))
        top = float(rng.uniform(*band))
        rms = {lab: INPUT_RMS[nominal] * a for lab, a in levels.items()}
        if kind == "multisine":
            cont = {lab: truths.multisine(n_samples, fs, r, (0.5, top), rng) for lab, r in rms.items()}
        elif kind == "gaussian":
            cont = {lab: truths.filtered_gaussian(n_samples, fs, r, top, rng) for lab, r in rms.items()}
        else:
            raise ValueError(f"unknown input kind {kind!r}; known: multisine, gaussian")
        stages = {lab: truths.stage_values(u, n_samples, dt, ns) for lab, u in cont.items()}
        inputs = {lab: u(t) for lab, u in cont.items()}
        nom = truths.Truth(nominal, theta)
        clean0 = {lab: nom.simulate_stages(us, n_samples, dt, ns) for lab, us in stages.items()}
        if not all(np.all(np.isfinite(c)) for c in clean0.values()):
            raise RuntimeError(f"blind dataset {i}: the nominal truth diverged")
        # the noise RMS the visibility is measured against (noise-free sets: a 0.1 % floor)
        sigma = {lab: (max(nsr, 0.1) / 100.0) * float(np.std(c)) for lab, c in clean0.items()}
        motion = truths.motion_of(nominal, theta, clean0[heldout], inputs[heldout], dt)
        law, values, severity, seen, seen_train = "none", {}, 0.0, None, None
        clean = clean0
        if effect != "none":
            jac = {lab: _sensitivities(nominal, theta, us, clean0[lab], dt, ns) for lab, us in stages.items()}
            lo, hi = truths.SEVERITY[effect]
            cap = truths.SEVERITY_CAP[effect]
            severity = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
            best = None
            for _attempt in range(12):
                law, values = truths.draw_mechanism(effect, severity, motion, nominal, rng)
                truth = truths.Truth(nominal, theta, law, values)
                out = {lab: truth.simulate_stages(us, n_samples, dt, ns) for lab, us in stages.items()}
                if not all(np.all(np.isfinite(c)) for c in out.values()):
                    severity /= 1.5  # a softening side may let a large excursion escape
                    continue
                change = {lab: out[lab] - clean0[lab] for lab in out}
                seen, seen_train = _visibility(change, jac, sigma, heldout)
                best = (law, values, severity, seen, seen_train, out)
                if (seen < visibility[0] or seen_train < train_visibility) and severity < cap:
                    severity = min(1.5 * severity, cap)
                elif seen > visibility[1] and seen_train > 1.5 * train_visibility:
                    severity /= 1.5  # (the residual is about proportional to the severity)
                else:
                    break  # in range, or as strong as the held-out level allows and seen in training
            if best is None:
                raise RuntimeError(f"blind dataset {i} ({effect}) diverged at every severity drawn")
            law, values, severity, seen, seen_train, clean = best
        noise = str(rng.choice(list(noise_kinds)))
        phi = float(rng.uniform(0.5, 0.9))
        outputs = {
            lab: c + truths.coloured_noise(noise, n_samples, rng, phi=phi) * (nsr / 100.0) * float(np.std(c))
            for lab, c in clean.items()
        }
        datasets.append(make_dataset(inputs, outputs, fs, fam.input_kind, fam.output_kind))
        labels.append(
            {
                "index": i,
                "effect": effect,
                "law": law,
                "severity": severity,
                "params": {p: float(v) for p, v in values.items()},
                "nominal_params": dict(zip(names, map(float, theta), strict=True)),
                "heldout": heldout,
                "nsr": nsr,
                "input": kind,
                "band_hz": top,
                "noise": noise,
                "ar1": phi if noise == "ar1" else None,
                "visibility": seen,
                "train_visibility": seen_train,
            }
        )
    return datasets, labels


def score_blind(results: Sequence[Mapping], expressible: Sequence[str] | None = None) -> dict:
    """Score diagnoses against their hidden truth.

    Parameters
    ----------
    results : ``[{"truth": effect or "none", "diagnosis": diagnosis dict}, ...]`` (a label dict
        with an ``"effect"`` key is accepted as ``truth`` too).
    expressible : the effects the diagnosis could name (its library's, for the nominal); a hidden
        mechanism outside them is answered correctly by ``unknown``. ``None``: every truth is
        expressible.

    Returns
    -------
    ``{"n", "classes", "confusion" {truth: {named: count}}, "top1_accuracy", "effect_accuracy",
    "false_positive_rate", "unknown_rate_on_none", "none_rate_on_none", "median_shrink_named",
    "per_effect"
    {truth: {"n", "correct", "median_shrink"}}}``. The false-positive rate is the share of no-effect
    datasets where an effect was named (``unknown`` is not a false positive but is counted in
    ``unknown_rate_on_none``); top-1 accuracy counts every dataset, ``none`` included.
    """
    truth, named, shrink = [], [], []
    for r in results:
        t = r["truth"]
        t = t["effect"] if isinstance(t, Mapping) else t
        dg = r["diagnosis"]
        truth.append(str(t))
        named.append(str(dg["effect"]))
        shrink.append(dg.get("gap", {}).get("shrink"))
    classes = sorted(set(truth) | set(named), key=lambda c: (c in effects.VERDICTS, c))
    confusion = {t: {c: 0 for c in classes} for t in classes if t in truth}
    for t, p in zip(truth, named, strict=True):
        confusion[t][p] += 1
    n = len(truth)

    def right(t: str, p: str) -> bool:
        if expressible is not None and t not in effects.VERDICTS and t not in expressible:
            return p == "unknown"
        return t == p

    correct = [right(t, p) for t, p in zip(truth, named, strict=True)]
    none_idx = [i for i, t in enumerate(truth) if t == "none"]
    eff_idx = [i for i, t in enumerate(truth) if t != "none"]
    fp = [named[i] not in effects.VERDICTS for i in none_idx]
    unk = [named[i] == "unknown" for i in none_idx]
    nulls = [named[i] == "none" for i in none_idx]
    named_ok = [shrink[i] for i in eff_idx if correct[i] and shrink[i] is not None]
    per_effect = {}
    for t in sorted(set(truth)):
        idx = [i for i, x in enumerate(truth) if x == t]
        sh = [shrink[i] for i in idx if correct[i] and shrink[i] is not None and t != "none"]
        per_effect[t] = {
            "n": len(idx),
            "correct": int(sum(correct[i] for i in idx)),
            "median_shrink": float(np.median(sh)) if sh else None,
        }
    return {
        "n": n,
        "classes": classes,
        "confusion": confusion,
        "top1_accuracy": float(np.mean(correct)) if n else None,
        "effect_accuracy": float(np.mean([correct[i] for i in eff_idx])) if eff_idx else None,
        "false_positive_rate": float(np.mean(fp)) if fp else None,
        "unknown_rate_on_none": float(np.mean(unk)) if unk else None,
        "none_rate_on_none": float(np.mean(nulls)) if nulls else None,
        "median_shrink_named": float(np.median(named_ok)) if named_ok else None,
        "per_effect": per_effect,
    }


def confusion_table(scores: Mapping) -> str:
    """The confusion matrix of :func:`score_blind` as a Markdown table (rows truth, columns named)."""
    classes = list(scores["classes"])
    head = "| truth \\ named | " + " | ".join(classes) + " |"
    rule = "|---" * (len(classes) + 1) + "|"
    rows = [
        f"| {t} | " + " | ".join(str(scores["confusion"][t].get(c, 0)) for c in classes) + " |"
        for t in classes
        if t in scores["confusion"]
    ]
    return "\n".join([head, rule, *rows])


def run_blind(
    n: int,
    *,
    seed: int,
    fit_factory: Callable[[xr.Dataset], Callable] | None = None,
    dataset_kwargs: Mapping | None = None,
    progress: Callable[[int, dict, dict, float], None] | None = None,
    **diagnose_kwargs,
) -> dict:
    """Generate ``n`` blind datasets, diagnose each (serially) and score the lot.

    Parameters
    ----------
    n, seed : as :func:`make_blind_datasets`.
    fit_factory : ``fit_factory(dataset) -> FitFn`` (default :func:`~pipeline.diagnose.fitting.fit_local`).
    dataset_kwargs : more keywords for :func:`make_blind_datasets`.
    progress : called as ``progress(i, label, diagnosis, seconds)`` after each dataset.
    diagnose_kwargs : keywords for :func:`~pipeline.diagnose.core.diagnose` (``seed`` excluded: each
        dataset's diagnosis uses ``seed + i``).

    Returns
    -------
    ``{"scores", "results" [{"truth", "label", "diagnosis", "seconds"}], "seconds"}``.
    """
    from pipeline.diagnose.core import diagnose
    from pipeline.diagnose.fitting import fit_local

    fit_factory = fit_factory or fit_local
    kw = dict(dataset_kwargs or {})
    t0 = time.perf_counter()
    datasets, labels = make_blind_datasets(n, seed=seed, **kw)
    nominal = kw.get("nominal", "linear")
    expressible = effects.FAMILIES[nominal].effects
    results = []
    for i, (ds, lab) in enumerate(zip(datasets, labels, strict=True)):
        t1 = time.perf_counter()
        dg = diagnose(ds, nominal, lab["heldout"], fit=fit_factory(ds), seed=seed + i, **diagnose_kwargs)
        dt = time.perf_counter() - t1
        results.append({"truth": lab["effect"], "label": lab, "diagnosis": dg, "seconds": dt})
        if progress is not None:
            progress(i, lab, dg, dt)
    return {
        "scores": score_blind(results, expressible),
        "results": results,
        "seconds": time.perf_counter() - t0,
    }
