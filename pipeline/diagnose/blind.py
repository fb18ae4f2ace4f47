"""Blind tests of the diagnosis: datasets with one withheld effect (or none), and their scoring.

Each dataset is the nominal truth (the reference parameters jittered by 10 %) plus at most one
hidden effect at a random severity, excited by Gaussian white force at several input levels
(default three, ``low``, ``mid``, ``high`` at 30, 60 and 100 % of the paper's 9.92 N RMS), with
white measurement noise on the output. The truth is integrated with 8 RK4 substeps per sample (a
closer stand-in for continuous time than the 1 substep the fits use), the input held over each
sample as everywhere in the package. The diagnosis sees only the datasets; the labels (effect,
severity, true parameters) are returned separately.

Severities are drawn log-uniformly (equal weight per decade) in ranges relative to the truth's
own motion on the ``high`` input (``X``, ``V`` RMS displacement and velocity, ``S`` travel, ``k``
stiffness, ``omega`` natural frequency), :data:`SEVERITY`; each spans an effect from barely visible
on the held-out ``high`` experiment above a 2 % noise-to-signal floor (a gap of a few times the
floor) to obvious.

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
from pipeline.models import effects, get_model
from pipeline.models.boucwen import REFERENCE as BOUCWEN_REFERENCE

#: nominal truth per family (the paper's reference system; valve: near Table 5's low-level fit)
TRUTH = {
    "linear": np.array([1.0, 20.0, 6680.0]),
    "boucwen": BOUCWEN_REFERENCE.copy(),
    "valve_linear": np.array([5.42, 9687.0, 1.22]),
}
INPUT_RMS = {"linear": 9.92, "boucwen": 9.92, "valve_linear": 1.0}
#: severity ranges (drawn log-uniformly) in the units of :func:`truth_effect`; the low ends leave a
#: held-out gap of about two to five times a 2 % NSR floor, the high ends one of tens of percent
SEVERITY = {
    "coulomb_friction": (0.01, 0.25),
    "cubic_stiffness": (0.02, 0.4),
    "quadratic_stiffness": (0.015, 0.12),
    "quadratic_damping": (0.03, 0.4),
    "bw_exponent": (0.1, 0.8),
    "linear_stiffness": (0.03, 0.4),
    "stiffness_degradation": (0.03, 0.3),
    "sensor_delay": (0.2, 2.5),
    "second_mode": (0.02, 0.12),
    "hysteresis": (0.05, 0.4),
    "contact": (0.1, 1.0),
    "input_deadzone": (0.035, 0.4),
}


def truth_effect(effect: str, severity: float, motion: Mapping[str, float], rng: np.random.Generator) -> dict:
    """Physical parameters of an effect at ``severity`` for a truth with the given ``motion``.

    ``motion`` holds ``X``, ``V``, ``S`` (RMS displacement, RMS velocity, final travel on the
    ``high`` input), ``k``, ``m`` and ``omega`` of the nominal truth, and ``dt``. Severity means:

    - ``coulomb_friction``: ``Fc = s k X`` (``v_eps = 0.02 V``, sharper than the diagnosis assumes);
    - ``cubic_stiffness``: ``k3 = s k / X^2``;  ``quadratic_stiffness``: ``k2 = +-s k / X``;
    - ``quadratic_damping``: ``c2 = s k X / V^2``;  ``linear_stiffness``: ``k = s A``;
    - ``bw_exponent``: ``dn = +-s``;  ``stiffness_degradation``: ``kd = s / S``;
    - ``sensor_delay``: ``tau = s dt``;  ``second_mode``: ``mu2 = s``, ``w2`` from 1.6 to 3 times
      ``omega``, ``zeta2`` from 0.01 to 0.05;
    - ``hysteresis``: ``A_h = s k``, yield displacement ``x_y`` from 0.7 to 1.5 ``X``, ``gamma_h``
      from 0.3 to 0.7 of ``1 / x_y^2`` and ``delta_h`` the rest of it;
    - ``contact``: ``kc = s k``, ``gap`` from 0.3 to 1 ``X`` on a random side;
    - ``input_deadzone``: ``fd = s k X`` (the elastic force at one RMS displacement, about 0.8 of
      the input's RMS here).
    """
    X, V, S, k, w, dt = (motion[key] for key in ("X", "V", "S", "k", "omega", "dt"))
    sign = 1.0 if rng.random() < 0.5 else -1.0
    if effect == "coulomb_friction":
        return {"Fc": severity * k * X, "v_eps": 0.02 * V}
    if effect == "cubic_stiffness":
        return {"k3": severity * k / X**2}
    if effect == "quadratic_stiffness":
        return {"k2": sign * severity * k / X}
    if effect == "quadratic_damping":
        return {"c2": severity * k * X / V**2}
    if effect == "bw_exponent":
        return {"dn": sign * severity}
    if effect == "linear_stiffness":
        return {"k": severity * k}
    if effect == "stiffness_degradation":
        return {"kd": severity / S}
    if effect == "sensor_delay":
        return {"tau": severity * dt}
    if effect == "second_mode":
        return {"mu2": severity, "w2": rng.uniform(1.6, 3.0) * w, "zeta2": rng.uniform(0.01, 0.05)}
    if effect == "hysteresis":
        xy = rng.uniform(0.7, 1.5) * X
        share = rng.uniform(0.3, 0.7)
        return {"A_h": severity * k, "gamma_h": share / xy**2, "delta_h": (1.0 - share) / xy**2}
    if effect == "contact":
        return {"kc": severity * k, "gap": sign * rng.uniform(0.3, 1.0) * X}
    if effect == "input_deadzone":
        return {"fd": severity * k * X}
    raise KeyError(f"unknown effect {effect!r}")


def _assign(n: int, candidates: Sequence[str], none_fraction: float, rng) -> list[str]:
    """``round(n none_fraction)`` 'none' labels and the rest spread evenly over the effects, shuffled."""
    n_none = round(n * none_fraction)
    labels = ["none"] * n_none
    labels += [candidates[i % len(candidates)] for i in range(n - n_none)]
    order = rng.permutation(n)
    return [labels[i] for i in order]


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
    truth_substeps: int = 8,
) -> tuple[list[xr.Dataset], list[dict]]:
    """Withheld-effect datasets and their labels.

    Parameters
    ----------
    n : number of datasets.
    seed : root of every random stream (dataset ``i`` uses ``SeedSequence((seed, i))``).
    nominal : the nominal family (its effects are the candidates).
    candidates : effects to hide (default: all the family takes); they are dealt round-robin so
        every effect appears about equally often.
    n_samples : samples per experiment.
    levels : ``{label: input RMS as a fraction of the family's reference RMS}``
        (default low 0.3, mid 0.6, high 1.0).
    nsr : output noise-to-signal ratio in percent (eq. 16), each experiment scaled to its own output.
    none_fraction : share of datasets without an effect.
    heldout : the label the diagnosis should hold out (recorded in the labels).
    fs : sampling rate in Hz.
    jitter : relative standard deviation of the nominal truth around :data:`TRUTH`.
    truth_substeps : RK4 substeps of the truth simulation.

    Returns
    -------
    ``(datasets, labels)``: the datasets (layout of :mod:`pipeline.data`, attrs carry nothing about
    the truth) and per dataset ``{"index", "effect", "severity", "params", "nominal_params",
    "heldout", "nsr"}``.
    """
    if nominal not in effects.FAMILIES:
        raise ValueError(f"unknown nominal family {nominal!r}; known: {', '.join(effects.FAMILIES)}")
    fam = effects.FAMILIES[nominal]
    cand = list(fam.effects if candidates is None else candidates)
    levels = dict(levels or {"low": 0.3, "mid": 0.6, "high": 1.0})
    if heldout not in levels:
        raise ValueError(f"heldout={heldout!r} is not one of the levels {list(levels)}")
    dt = 1.0 / fs
    plan = _assign(n, cand, none_fraction, np.random.default_rng(np.random.SeedSequence((seed, n, 7))))
    datasets, labels = [], []
    for i, effect in enumerate(plan):
        rng = np.random.default_rng(np.random.SeedSequence((seed, i)))
        theta = TRUTH[nominal] * (1.0 + jitter * rng.standard_normal(TRUTH[nominal].size))
        if nominal == "boucwen":
            theta[3] = -abs(theta[3])  # keep beta's sign
        inputs = {lab: rng.standard_normal(n_samples) * INPUT_RMS[nominal] * a for lab, a in levels.items()}
        st = effects.states(nominal, theta, inputs[heldout], dt, substeps=truth_substeps)
        k, m = effects.nominal_stiffness(nominal, theta)
        motion = {
            "X": float(np.sqrt(np.mean(st["x"] ** 2))),
            "V": float(np.sqrt(np.mean(st["v"] ** 2))),
            "S": float(st["s"][-1]),
            "k": k,
            "m": m,
            "omega": float(np.sqrt(k / m)),
            "dt": dt,
        }
        # a softening effect may let a rare large excursion escape: draw the severity again (the
        # redraw is part of the dataset's own stream, so the set stays reproducible)
        for _attempt in range(8):
            if effect == "none":
                severity, values = 0.0, {}
                model = get_model(nominal)
                params = theta
            else:
                lo, hi = SEVERITY[effect]
                severity = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
                values = truth_effect(effect, severity, motion, rng)
                model = get_model(f"{nominal}+{effect}")
                params = np.concatenate([theta, [values[p] for p in effects.EFFECT_SPECS[effect].params]])
            clean = {lab: model.simulate(params, u, dt, substeps=truth_substeps) for lab, u in inputs.items()}
            if all(np.all(np.isfinite(c)) for c in clean.values()):
                break
        else:
            raise RuntimeError(f"blind dataset {i} ({effect}) diverged at every severity drawn")
        outputs = {
            lab: c + rng.standard_normal(n_samples) * (nsr / 100.0) * float(np.std(c))
            for lab, c in clean.items()
        }
        ds = make_dataset(inputs, outputs, fs, fam.input_kind, fam.output_kind)
        datasets.append(ds)
        labels.append(
            {
                "index": i,
                "effect": effect,
                "severity": severity,
                "params": {p: float(v) for p, v in values.items()},
                "nominal_params": dict(zip(fam.nominal_params, map(float, theta), strict=True)),
                "heldout": heldout,
                "nsr": nsr,
            }
        )
    return datasets, labels


def score_blind(results: Sequence[Mapping]) -> dict:
    """Score diagnoses against their hidden truth.

    Parameters
    ----------
    results : ``[{"truth": effect or "none", "diagnosis": diagnosis dict}, ...]`` (a label dict
        with an ``"effect"`` key is accepted as ``truth`` too).

    Returns
    -------
    ``{"n", "classes", "confusion" {truth: {named: count}}, "top1_accuracy", "effect_accuracy",
    "false_positive_rate", "unknown_rate_on_none", "median_shrink_named", "per_effect"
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
    correct = [t == p for t, p in zip(truth, named, strict=True)]
    none_idx = [i for i, t in enumerate(truth) if t == "none"]
    eff_idx = [i for i, t in enumerate(truth) if t != "none"]
    fp = [named[i] not in effects.VERDICTS for i in none_idx]
    unk = [named[i] == "unknown" for i in none_idx]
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
    results = []
    for i, (ds, lab) in enumerate(zip(datasets, labels, strict=True)):
        t1 = time.perf_counter()
        dg = diagnose(ds, nominal, lab["heldout"], fit=fit_factory(ds), seed=seed + i, **diagnose_kwargs)
        dt = time.perf_counter() - t1
        results.append({"truth": lab["effect"], "label": lab, "diagnosis": dg, "seconds": dt})
        if progress is not None:
            progress(i, lab, dg, dt)
    return {"scores": score_blind(results), "results": results, "seconds": time.perf_counter() - t0}
