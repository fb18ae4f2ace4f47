"""Figures from the results store: overlays and hysteresis loops as in the paper's Figs 5-7 and
10-17, convergence with quantile bands across seeds, parameter scatter across seeds, frequency
responses named by the data's input and output kinds, and residual analysis.

Every figure function returns a :class:`matplotlib.figure.Figure` built without pyplot (no backend,
no global figure list: a notebook shows it once, a script saves it with :func:`save_figure`);
:func:`figures` yields the figures a store supports and :func:`build_figures` writes them as PNG.
Figures read the tables' run summary (:func:`pipeline.tables.summarize`) and the records of the few
runs they draw.
"""

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np
import xarray as xr
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, MaxNLocator
from scipy import signal, stats

from pipeline.data import scored_span
from pipeline.models import get_model
from pipeline.schema import KIND_UNITS
from pipeline.tables import fit_labels, groups, lowest_cost, study_kinds, summarize

#: seconds of record shown in time-domain overlays
WINDOW_S = 2.0
#: seconds of record drawn in hysteresis loops: longer records only overdraw the same loops
LOOP_WINDOW_S = 4.0
#: the kinds of a motion-driven record (a damper, a structural member): its loops are force
#: against displacement and against velocity
MOTION_KINDS = ("displacement", "velocity")
#: experiments drawn at most per fit figure (a dataset of 65 tests would give a figure 30,000 px
#: wide): the fitted-on ones first, then the others in store order; the title says how many
MAX_PANELS = 6
#: the frequency-response function of an (input kind, output kind) pair
FRF_NAMES = {
    ("force", "displacement"): "receptance",
    ("force", "velocity"): "mobility",
    ("force", "acceleration"): "accelerance",
    ("base_acceleration", "acceleration"): "transmissibility",
    ("displacement", "force"): "dynamic stiffness",
    ("velocity", "force"): "mechanical impedance",
    ("acceleration", "force"): "apparent mass",
}
#: SI units of the parameters of the force-driven simulated models (paper eq. 11 and the linear
#: oscillator): z is a force, so alpha and beta are per metre per newton
PARAM_UNITS = {"m": "kg", "c": "N s m-1", "k": "N m-1", "A": "N m-1", "alpha": "m-1 N-1", "beta": "m-1 N-1"}
#: styles that tell a reference from a fit in black and white: a broad pale band under a thin line
REFERENCE_STYLE = {"color": "0.55", "lw": 2.6, "alpha": 0.6, "solid_capstyle": "round"}
FIT_STYLE = {"color": "tab:red", "lw": 1.0, "ls": "--"}


def save_figure(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as PNG at ``path`` (folders created) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)  # the constrained layout already fits the labels: no second draw
    return path


def boucwen_states(params: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1) -> np.ndarray:
    """States ``(N, 3)`` = (x, v, z) of eq. 11, by the same RK4 as the kernels, for plotting loops.

    A plain Python loop: one member, called a handful of times per figure.
    """
    m, c, alpha, beta, a = (float(p) for p in params)
    h = dt / substeps

    def rhs(s, f):
        _x, v, z = s
        return np.array([v, (f - c * v - z) / m, -alpha * abs(v) * z * abs(z) - beta * v * z * z + a * v])

    out = np.zeros((len(u), 3))
    s = np.zeros(3)
    for i in range(len(u) - 1):
        for _ in range(substeps):
            k1 = rhs(s, u[i])
            k2 = rhs(s + 0.5 * h * k1, u[i])
            k3 = rhs(s + 0.5 * h * k2, u[i])
            k4 = rhs(s + h * k3, u[i])
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[i + 1] = s
    return out


def signal_kinds(ds: xr.Dataset) -> tuple[str, str]:
    """The (input, output) kinds of the store's records: the dataset's, or its model's."""
    if "input_kind" in ds.attrs:
        return str(ds.attrs["input_kind"]), str(ds.attrs["output_kind"])
    model = get_model(str(ds.attrs["model"]))
    return model.input_kind, model.output_kind


def signal_units(ds: xr.Dataset, which: str) -> str:
    """Units of the store's ``which`` ("input" or "output") records: those the dataset declares
    (``input_units``/``output_units``), else the variable's CF ``units``, SI by kind for simulated
    records (:data:`pipeline.schema.KIND_UNITS`), else "units not recorded"."""
    if ds.attrs.get(f"{which}_units"):
        return str(ds.attrs[f"{which}_units"])
    for var in (f"data_{which}", which):
        if var in ds and ds[var].attrs.get("units"):
            return str(ds[var].attrs["units"])
    if "data_output" not in ds:
        return KIND_UNITS[signal_kinds(ds)[0 if which == "input" else 1]]
    return "units not recorded"


def signal_label(ds: xr.Dataset, which: str) -> str:
    """An axis label such as ``displacement (m)``."""
    kind = signal_kinds(ds)[0 if which == "input" else 1].replace("_", " ")
    return f"{kind} ({signal_units(ds, which)})"


def _param_label(ds: xr.Dataset, p: str) -> str:
    simulated = "data_output" not in ds and signal_kinds(ds)[0] == "force"
    unit = PARAM_UNITS.get(p) if simulated and str(ds.attrs.get("model")) in ("boucwen", "linear") else None
    return f"{p} ({unit})" if unit else p


def _group_label(group: str, g) -> str:
    if group == "nsr":
        return f"NSR {g:g} %"
    return f"{group} {g:g}" if isinstance(g, int | float | np.number) else str(g)


def _window(n: int, total: int, dt: float) -> str:
    """Which part of a record of ``total`` samples the first ``n`` are."""
    if n >= total:
        return f"the whole {total * dt:g} s record"
    return f"the first {n * dt:g} s of the {total * dt:g} s record"


def _record(ds: xr.Dataset, name: str, run: int, n: int | None = None) -> np.ndarray:
    """One run's record, read alone: indexing before ``.values`` avoids loading every run."""
    return np.asarray(ds[name].isel(run=run, time=slice(0, n)).values)


def _model_args(ds: xr.Dataset) -> dict:
    return {"substeps": int(ds.attrs["substeps"]), "hold": str(ds.attrs.get("input_hold", "zoh"))}


def _kinds(ds: xr.Dataset, model) -> dict:
    """The record's kinds, for a family of the registry (a damper's velocity input); the store keeps
    no extra channels, weights or periodic flags, so those figures are simulated without them."""
    if not getattr(model, "prepare", None):
        return {}
    return {k: ds.attrs[k] for k in ("input_kind", "output_kind") if k in ds.attrs}


def overlay(ds: xr.Dataset, title: str, *, summary: xr.Dataset | None = None) -> Figure:
    """Per NSR level: the reference the fit saw against the best run's prediction (Fig. 7), over
    the first :data:`WINDOW_S` seconds of the record."""
    s = summarize(ds) if summary is None else summary
    model = get_model(ds.attrs["model"])
    dt = float(ds.attrs["dt"])
    levels = groups(s.nsr.values)
    n = int(min(ds.sizes["time"], round(WINDOW_S / dt)))
    rows = int(np.ceil(len(levels) / 2))
    fig = Figure(figsize=(11, 0.6 + 1.9 * rows), layout="constrained")
    axes = fig.subplots(rows, 2, sharex=True, squeeze=False)
    t = ds.time.values[:n]
    for ax, (nsr, at) in zip(axes.T.ravel(), levels.items(), strict=False):
        i = lowest_cost(s, at)
        ax.plot(
            t, _record(ds, "reference", at[0] if i is None else i, n), **REFERENCE_STYLE, label="reference"
        )
        if i is not None:
            pred = model.simulate(
                s.estimate.values[i], _record(ds, "input", i, n), dt, substeps=_model_args(ds)["substeps"]
            )
            ax.plot(t, pred[:n], **FIT_STYLE, label="identified")
            ax.set_title(f"NSR {nsr:g} %: MSE {float(s.cost.values[i]):.3g} %", fontsize=9)
        else:
            ax.set_title(f"NSR {nsr:g} %: every run diverged", fontsize=9)
        ax.set_ylabel(signal_label(ds, "output"), fontsize=8)
    for ax in axes.T.ravel()[len(levels) :]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=8, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(f"{title}\n{_window(n, ds.sizes['time'], dt)}")
    return fig


def hysteresis(ds: xr.Dataset, group: str, title: str, *, summary: xr.Dataset | None = None) -> Figure:
    """Hysteretic force z against displacement x, reference against the best run of each group value
    (NSR level or stage), over the first :data:`LOOP_WINDOW_S` seconds, as in Figs 5-6."""
    s = summarize(ds) if summary is None else summary
    dt, substeps = float(ds.attrs["dt"]), int(ds.attrs["substeps"])
    by = groups(s[group].values)
    ncols = min(4, len(by))
    nrows = int(np.ceil(len(by) / ncols))
    fig = Figure(figsize=(3.4 * ncols, 0.6 + 3 * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True)
    for ax in axes.ravel()[len(by) :]:
        ax.axis("off")
    n = round(LOOP_WINDOW_S / dt)
    for ax, (g, at) in zip(axes.ravel(), by.items(), strict=False):
        i = lowest_cost(s, at)
        ax.set_title(_group_label(group, g), fontsize=9)
        if i is None:
            continue
        u = _record(ds, "input", i, n)
        ref = boucwen_states(s.true_params.values[i], u, dt, substeps)
        fit = boucwen_states(s.estimate.values[i], u, dt, substeps)
        ax.plot(ref[:, 0], ref[:, 2], **REFERENCE_STYLE, label="reference")
        ax.plot(fit[:, 0], fit[:, 2], **FIT_STYLE, label="identified")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 2))
        ax.xaxis.set_major_locator(MaxNLocator(4))
    for ax in axes[-1]:
        ax.set_xlabel("displacement x (m)")
    for ax in axes[:, 0]:
        ax.set_ylabel("hysteretic force z (N)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{title}\n{_window(n, ds.sizes['time'], dt)}")
    return fig


def convergence(ds: xr.Dataset, group: str, title: str, *, summary: xr.Dataset | None = None) -> Figure:
    """Best cost per generation: median across the seeds of each group value, with the 10-90 % band
    when there are few groups (diverged runs, whose cost is not finite, left out)."""
    s = summarize(ds) if summary is None else summary
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    gen = ds.generation.values
    bc = np.asarray(ds.best_cost.values, dtype=float)
    bc[~np.isfinite(bc)] = np.nan
    by = groups(s[group].values, sort=group != "de_setting")
    bands = len(by) <= 6
    for j, (g, at) in enumerate(by.items()):
        if np.isnan(bc[at]).all():
            continue
        q = np.nanquantile(bc[at], [0.1, 0.5, 0.9], axis=0)
        # ten colours, then the next line style: every group stays distinct
        (line,) = ax.semilogy(
            gen, q[1], lw=1.2, ls=("-", "--", ":")[j // 10 % 3], label=_group_label(group, g)
        )
        if bands:
            ax.fill_between(gen, q[0], q[2], color=line.get_color(), alpha=0.2)
    ax.set_xlabel("generation")
    ax.set_ylabel("best cost (eq. 8 MSE %, + penalty)")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(f"{title}\nmedian over seeds" + (", 10-90 % band" if bands else ""), fontsize=10)
    return fig


def scatter(ds: xr.Dataset, group: str, title: str, *, summary: xr.Dataset | None = None) -> Figure:
    """Every seed's final estimate of each parameter against the group value (NSR in percent, or
    stage), the reference as a dashed line."""
    s = summarize(ds) if summary is None else summary
    names = [str(p) for p in s.param.values]
    x = np.asarray(s[group].values, dtype=float)
    ok = np.isfinite(s.cost.values)
    fig = Figure(figsize=(2.6 * len(names), 3.2), layout="constrained")
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    jitter = 1 + 0.04 * (np.random.default_rng(0).random(len(x)) - 0.5)  # fixed, only for legibility
    for j, (ax, p) in enumerate(zip(axes, names, strict=True)):
        ax.plot((x * jitter)[ok], s.estimate.values[ok, j], ".", ms=3, alpha=0.6, label="estimates")
        ax.axhline(float(s.true_params.values[0, j]), color="k", ls="--", lw=0.8, label="reference")
        if group == "nsr" and np.all(x > 0):
            ax.set_xscale("log")
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.set_ylabel(_param_label(ds, p))
        ax.set_xlabel("NSR (%)" if group == "nsr" else group)
        if group == "stage":
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    return fig


def residual_correlations(
    u: np.ndarray, e: np.ndarray, *, max_lag: int = 25, confidence: float = 0.99
) -> dict:
    """Residual autocorrelation and input-residual cross-correlation with their confidence bounds,
    the whiteness and independence tests of MATLAB's ``resid`` (Ljung 1999, section 16.6).

    With means removed and :math:`N` samples,
    :math:`r_e(\\tau) = \\sum_t e_t e_{t+\\tau} / \\sum_t e_t^2` for :math:`\\tau = 0 \\dots M` and
    :math:`r_{ue}(\\tau) = \\sum_t u_t e_{t+\\tau} / \\sqrt{\\sum u_t^2 \\sum e_t^2}` for
    :math:`\\tau = -M \\dots M` (positive lags: the input leads the residual). If the residual is
    white, :math:`\\sqrt{N} r_e(\\tau) \\sim \\mathcal N(0, 1)` for :math:`\\tau \\ne 0`; if it is also
    independent of the input, :math:`\\sqrt{N} r_{ue}(\\tau) \\sim \\mathcal N(0, P)` with
    :math:`P = \\sum_{k=-M}^{M} r_e(k) r_u(k)`. The bounds are :math:`z \\sqrt{1/N}` and
    :math:`z \\sqrt{P/N}`, :math:`z` the two-sided normal quantile of ``confidence``.

    Returns
    -------
    dict with ``lags`` (0..M), ``auto``, ``auto_bound``, ``cross_lags`` (-M..M), ``cross``,
    ``cross_bound`` and ``n``.
    """
    u = np.asarray(u, dtype=float) - np.mean(u)
    e = np.asarray(e, dtype=float) - np.mean(e)
    n = e.size
    m = int(min(max_lag, n - 1))

    def corr(a, b, lag):  # sum_t a_t b_{t+lag}
        return float(a[: n - lag] @ b[lag:]) if lag >= 0 else float(a[-lag:] @ b[: n + lag])

    ee, uu = float(e @ e), float(u @ u)
    auto = np.array([corr(e, e, k) for k in range(m + 1)]) / ee
    ru = np.array([corr(u, u, k) for k in range(m + 1)]) / uu
    cross_lags = np.arange(-m, m + 1)
    cross = np.array([corr(u, e, k) for k in cross_lags]) / np.sqrt(ee * uu)
    p = max(float(auto[0] * ru[0] + 2 * auto[1:] @ ru[1:]), 0.0)
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    return {
        "lags": np.arange(m + 1),
        "auto": auto,
        "auto_bound": z / np.sqrt(n),
        "cross_lags": cross_lags,
        "cross": cross,
        "cross_bound": z * np.sqrt(p / n),
        "n": n,
    }


def residual_figure(
    records: Mapping[str, tuple[np.ndarray, np.ndarray]],
    *,
    title: str = "",
    max_lag: int = 25,
    confidence: float = 0.99,
    dt: float | None = None,
    lag_unit: str = "samples",
) -> Figure:
    """Residual analysis as MATLAB's ``resid``: per record, the residual autocorrelation (top) and the
    input-residual cross-correlation (bottom) against lag, with their ``confidence`` bounds
    (:func:`residual_correlations`). A model that has captured the dynamics leaves both inside.

    Parameters
    ----------
    records : ``{label: (u, e)}``, the input and the residual (measured minus predicted output) of
        each experiment, finite, of equal length per label.
    title : the figure's title (say which model and fit).
    max_lag : the largest lag, in samples.
    confidence : of the bounds (0.99 as in ``resid``).
    dt : sample interval in seconds; when given, the lag axis is labelled in samples and seconds.
    lag_unit : what one lag counts (``"load steps"`` on a quasi-static record).
    """
    fig = Figure(figsize=(3.6 * max(len(records), 1) + 0.6, 5.2), layout="constrained")
    axes = fig.subplots(2, max(len(records), 1), squeeze=False, sharex="row", sharey="row")
    for c, (label, (u, e)) in enumerate(records.items()):
        top, bottom = axes[0, c], axes[1, c]
        top.set_title(str(label), fontsize=9)
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(e))):
            top.text(0.5, 0.5, "prediction not finite", ha="center", transform=top.transAxes)
            continue
        r = residual_correlations(u, e, max_lag=max_lag, confidence=confidence)
        top.stem(r["lags"], r["auto"], basefmt="k-", markerfmt=".", linefmt="C0-")
        top.axhspan(-r["auto_bound"], r["auto_bound"], color="tab:orange", alpha=0.25, lw=0)
        bottom.stem(r["cross_lags"], r["cross"], basefmt="k-", markerfmt=".", linefmt="C0-")
        bottom.axhspan(-r["cross_bound"], r["cross_bound"], color="tab:orange", alpha=0.25, lw=0)
        outside = int(np.sum(np.abs(r["auto"][1:]) > r["auto_bound"]))
        top.text(
            0.98,
            0.95,
            f"{outside}/{r['lags'].size - 1} lags outside",
            ha="right",
            va="top",
            fontsize=7,
            transform=top.transAxes,
        )
        outside = int(np.sum(np.abs(r["cross"]) > r["cross_bound"]))
        bottom.text(
            0.98,
            0.95,
            f"{outside}/{r['cross'].size} lags outside",
            ha="right",
            va="top",
            fontsize=7,
            transform=bottom.transAxes,
        )
    lag_label = f"lag ({lag_unit})" if dt is None else f"lag ({lag_unit} of {dt:g} s)"
    for ax in axes[1]:
        ax.set_xlabel(lag_label)
    axes[0, 0].set_ylabel("residual autocorrelation (-)")
    axes[1, 0].set_ylabel("input-residual cross-correlation (-)")
    fig.suptitle(
        f"{title}\nshaded: {confidence:.0%} confidence region of a white residual independent of the input"
    )
    return fig


def _shown_experiments(labels: list[str], fitted_on: list[str]) -> list[str]:
    """At most :data:`MAX_PANELS` experiments: those any fit was fitted on first, then the rest,
    each group in store order."""
    on = {e for f in fitted_on for e in f.split("+")}
    return ([e for e in labels if e in on] + [e for e in labels if e not in on])[:MAX_PANELS]


class Shown(NamedTuple):
    """What a fit figure draws of one experiment: its input, measured and predicted output over
    the samples its score reads, from ``start`` in the record of ``n_record`` samples (the model
    was simulated from the record's start)."""

    u: np.ndarray
    y: np.ndarray
    p: np.ndarray
    start: int
    n_record: int


def _fit_predictions(
    ds: xr.Dataset, study: str, *, summary: xr.Dataset | None = None, recs: Mapping | None = None
) -> dict:
    """Per fit of a study: its lowest-cost run's fitted-on experiments and its prediction of the
    experiments shown (:func:`_shown_experiments`), ``{fit: (fitted_on, {experiment: (u, y,
    prediction)})}`` as :class:`Shown`. Extra input channels (a damper's voltage) and sample
    weights are read from the dataset file (:func:`_stored_dataset`): an experiment that is a score
    window is simulated from its record's start and shown over its scored samples only. A model
    that needs a channel neither the store nor the file has gets a NaN prediction (not drawn)
    rather than one simulated without it."""
    s = summarize(ds) if summary is None else summary
    dt = float(ds.attrs["dt"])
    data = ds[[v for v in ("data_input", "data_output", "data_n_samples") if v in ds]].load()
    sel = np.flatnonzero(s.study.values == study)
    best_runs = {}
    for fit, at in groups(fit_labels(s)[sel], sort=False).items():
        i = lowest_cost(s, sel[at])
        if i is not None:
            best_runs[fit] = i
    labels = [str(e) for e in data.experiment.values]
    shown = _shown_experiments(labels, [str(s.fitted_on.values[i]) for i in best_runs.values()])
    recs = stored_records(ds) if recs is None else recs
    out = {}
    for fit, i in best_runs.items():
        model = get_model(str(s.model.values[i]))
        best = s.estimate.isel(run=i).sel(param=list(model.param_names)).values
        needs = [
            ch
            for ch in getattr(model, "channels", ())
            if ch not in (*MOTION_KINDS, *model.input_kinds)
            and ch not in dict(getattr(model, "optional", ()))
        ]
        preds = {}
        for e in shown:
            n = int(data.data_n_samples.sel(experiment=e)) if "data_n_samples" in data else data.sizes["time"]
            u = data.data_input.sel(experiment=e).values[:n]
            rec = recs.get(e)
            channels = dict(rec.channels) if rec is not None and rec.channels else {}  # as the run had them
            if any(ch not in channels for ch in needs) or (getattr(model, "optional", ()) and not recs):
                pred = np.full(n, np.nan)  # its channels are unknown: no prediction passed off as the model's
            else:
                extra = {"channels": channels} if channels else {}
                pred = model.simulate(best, u, dt, **_model_args(ds), **_kinds(ds, model), **extra)
            a, b = scored_span(rec, n)
            y = data.data_output.sel(experiment=e).values[:n]
            preds[e] = Shown(u[a:b], y[a:b], pred[a:b], a, n)
        out[fit] = (str(s.fitted_on.values[i]), preds)
    return out


def _of_all(ds: xr.Dataset, preds: dict) -> str:
    """``" (6 of 65 experiments)"`` when the figure shows only some of the store's experiments."""
    n_all = ds.sizes.get("experiment", 0)
    n = len(next(iter(preds.values()))[1]) if preds else 0
    return f" ({n} of {n_all} experiments)" if n < n_all else ""


def _own(fitted_on: str, e: str) -> str:
    return "own" if e in fitted_on.split("+") else "cross"


def fit_overlay(ds: xr.Dataset, preds: dict, title: str, *, load_steps: bool = False) -> Figure:
    """Measured against predicted output per fit (rows) and experiment (columns), over a window of
    :data:`WINDOW_S` seconds in the middle of each record (the strong part of a seismic-like record);
    with ``load_steps`` (a quasi-static record whose time counts load steps, fitted by a
    rate-independent model) over the whole record, against the step."""
    fs = 1.0 / float(ds.attrs["dt"])
    labels = list(next(iter(preds.values()))[1])
    fig = Figure(figsize=(4.2 * len(labels), 0.8 + 2.2 * len(preds)), layout="constrained")
    axes = fig.subplots(len(preds), len(labels), squeeze=False)
    longest = max(len(per_exp[e].y) for _, per_exp in preds.values() for e in per_exp)
    n_win = longest if load_steps else round(WINDOW_S * fs)
    unit = "load steps" if load_steps else "s"
    spans: dict[str, list[str]] = {}  # the window shown, and the experiments shown over it
    for r, (fit, (fitted_on, per_exp)) in enumerate(preds.items()):
        for c, e in enumerate(labels):
            _, y, p, start, n_record = per_exp[e]
            mid = max(0, len(y) // 2 - n_win // 2)
            t = (start + np.arange(mid, min(len(y), mid + n_win))) / fs
            axes[r, c].plot(t, y[mid : mid + n_win], **REFERENCE_STYLE, label="measured")
            axes[r, c].plot(t, p[mid : mid + n_win], **FIT_STYLE, label="model")
            axes[r, c].set_title(f"fit {fit} on {e} ({_own(fitted_on, e)})", fontsize=8)
            if r == 0:
                total = f"{n_record / fs:.3g} {unit}"
                part = "the whole" if len(t) == n_record else f"t = {t[0]:.3g}-{t[-1] + 1 / fs:.3g} s of the"
                spans.setdefault(f"{part} {total}", []).append(e)
        axes[r, 0].set_ylabel(signal_label(ds, "output"), fontsize=8)
    axes[0, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("load step (-)" if load_steps else "time (s)")
    shown = "; ".join(
        f"{', '.join(labels)}: {span} record{'s' if len(labels) > 1 else ''}"
        for span, labels in spans.items()
    )
    fig.suptitle(f"{title}{_of_all(ds, preds)}\nshown: {shown}", fontsize=10)
    return fig


def frf_name(ds: xr.Dataset) -> str:
    """The frequency-response function of the store's records, by their input and output kinds."""
    return FRF_NAMES.get(signal_kinds(ds), "frequency response")


def frf(ds: xr.Dataset, preds: dict, title: str) -> Figure:
    """The H1 estimate (Welch) of the input-to-output frequency response, measured against predicted,
    per fit and experiment (Figs 10-16), named by the records' kinds (receptance, transmissibility...)."""
    fs = 1.0 / float(ds.attrs["dt"])
    labels = list(next(iter(preds.values()))[1])
    fig = Figure(figsize=(4.2 * len(labels), 0.8 + 2.4 * len(preds)), layout="constrained")
    axes = fig.subplots(len(preds), len(labels), squeeze=False, sharex=True)
    out_u, in_u = signal_units(ds, "output"), signal_units(ds, "input")
    unknown = "units not recorded"
    unit = unknown if unknown in (out_u, in_u) else "-" if out_u == in_u else f"{out_u} / {in_u}"
    for r, (fit, (fitted_on, per_exp)) in enumerate(preds.items()):
        for c, e in enumerate(labels):
            u, y, p = per_exp[e][:3]
            nper = min(512, len(u))
            f, pxx = signal.welch(u, fs, nperseg=nper)
            for series, style, lab in ((y, REFERENCE_STYLE, "measured"), (p, FIT_STYLE, "model")):
                if np.all(np.isfinite(series)):
                    _, pxy = signal.csd(u, series, fs, nperseg=nper)
                    axes[r, c].semilogy(f, np.abs(pxy) / np.maximum(pxx, 1e-300), **style, label=lab)
            axes[r, c].set_title(f"fit {fit} on {e} ({_own(fitted_on, e)})", fontsize=8)
        axes[r, 0].set_ylabel(f"|H1| ({unit})", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("frequency (Hz)")
        ax.set_xlim(0, min(fs / 2, 60.0) if signal_kinds(ds)[0] == "base_acceleration" else fs / 2)
    fig.suptitle(f"{title}: {frf_name(ds)} |H1| measured and predicted{_of_all(ds, preds)}")
    return fig


def fit_residuals(ds: xr.Dataset, preds: dict, fit: str, title: str, *, load_steps: bool = False) -> Figure:
    """:func:`residual_figure` of one fit's lowest-cost run on every experiment (lags in load steps
    with ``load_steps``)."""
    fitted_on, per_exp = preds[fit]
    records = {
        f"{e} ({_own(fitted_on, e)})": (u, y - p)
        for e, (u, y, p, *_) in per_exp.items()
        if np.all(np.isfinite(p))
    }
    return residual_figure(
        records,
        title=f"{title}: residuals of fit {fit!r} (on {fitted_on}){_of_all(ds, preds)}",
        dt=None if load_steps else float(ds.attrs["dt"]),
        lag_unit="load steps" if load_steps else "samples",
    )


def valve_loops(ds: xr.Dataset, study: str, *, summary: xr.Dataset | None = None) -> Figure:
    """Fig. 17: hysteretic force against relative displacement of each Bouc-Wen fit's best run on
    every experiment."""
    from pipeline.models.valve import boucwen_loops

    s = summarize(ds) if summary is None else summary
    dt = float(ds.attrs["dt"])
    data = ds[[v for v in ("data_input", "data_n_samples") if v in ds]].load()
    sel = np.flatnonzero(s.study.values == study)
    by = {f: sel[at] for f, at in groups(fit_labels(s)[sel], sort=False).items()}
    fig = Figure(figsize=(4.2 * len(by), 3.8), layout="constrained")
    axes = fig.subplots(1, len(by), squeeze=False)[0]
    # largest record first, so that the smaller loops are drawn on top of it
    order = sorted(data.experiment.values, key=lambda e: -float(np.nanstd(data.data_input.sel(experiment=e))))
    for ax, (fit, at) in zip(axes, by.items(), strict=True):
        i = lowest_cost(s, at)
        ax.set_title(f"fit {fit} (on {s.fitted_on.values[at[0]]})", fontsize=9)
        if i is None:
            continue
        best = s.estimate.isel(run=i).sel(param=["P1", "P2", "P3", "P4", "P5", "P6"]).values
        for e in order:
            n = int(data.data_n_samples.sel(experiment=e)) if "data_n_samples" in data else data.sizes["time"]
            rel, z = boucwen_loops(best, data.data_input.sel(experiment=e).values[:n], dt, **_model_args(ds))
            ax.plot(rel, z, lw=0.8, label=str(e))
        ax.ticklabel_format(style="sci", scilimits=(-2, 3))
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.yaxis.set_major_locator(MaxNLocator(5))
        ax.set_xlabel("relative displacement u (m)")
    axes[0].set_ylabel("z per unit mass (m/s^2)")
    axes[0].legend(fontsize=7, title="experiment", title_fontsize=7)
    fig.suptitle(f"{study}: hysteresis loops of the identified models (Fig. 17)")
    return fig


def stored_records(ds: xr.Dataset) -> dict:
    """``{label: pipeline.data.Record}`` of the dataset file the store's fits ran on (its channels
    and weights, which the store does not keep; :func:`_stored_dataset`), empty when it is gone.
    The fit figures take it as ``recs`` so that one figure build reads the file once."""
    from pipeline import data as data_mod

    stored = _stored_dataset(ds)
    return {} if stored is None else {r.label: r for r in data_mod.records(stored)}


def _stored_dataset(ds: xr.Dataset) -> xr.Dataset | None:
    """The dataset a store's fits were run on, read from the ``data.path`` of its resolved config,
    when that file is still there and holds the stored experiments (the store keeps the input and
    output, not the extra channels a damper's voltage needs); else ``None``."""
    import json

    from pipeline import data as data_mod

    try:
        path = json.loads(ds.attrs.get("config", "{}")).get("data", {}).get("path")
        if not path:
            return None
        dataset = data_mod.load(path)
    except (OSError, ValueError, TypeError, KeyError):
        return None
    stored = [str(e) for e in ds.experiment.values]
    return dataset if [str(e) for e in dataset.experiment.values] == stored else None


def _motion_units(ds: xr.Dataset) -> tuple[str, str]:
    """Units of the displacement and the velocity of a motion-driven store, from its input's:
    ``cm`` and ``cm/s`` whichever of the two was recorded (a unit not recorded stays so)."""
    unit = signal_units(ds, "input")
    if unit == "units not recorded":
        return unit, unit
    per_second = {"m s-1": "m", "m/s": "m"}
    if signal_kinds(ds)[0] == "velocity":
        disp = per_second.get(unit, unit[:-2] if unit.endswith("/s") else f"{unit} s")
        return disp, unit
    return unit, ("m s-1" if unit == "m" else f"{unit}/s")


def _loop_window(span: tuple[int, int], fs: float, whole: bool) -> slice:
    """The samples a loop shows of the scored ``span`` of a record (:func:`pipeline.data.scored_span`): all of
    it for a rate-independent model (its time counts load steps) or a short record, else
    :data:`LOOP_WINDOW_S` seconds from its middle."""
    a, b = span
    k = b - a if whole else min(b - a, round(LOOP_WINDOW_S * fs))
    start = a + (b - a - k) // 2
    return slice(start, start + k)


def _same_record(data: xr.Dataset, a: str, b: str) -> bool:
    """Whether experiments ``a`` and ``b`` of the stored data hold the same input and output."""
    pair = data.sel(experiment=[a, b])
    return all(np.array_equal(*pair[v].values, equal_nan=True) for v in ("data_input", "data_output"))


def damper_loops(
    ds: xr.Dataset, study: str, *, summary: xr.Dataset | None = None, recs: Mapping | None = None
) -> Figure | None:
    """Force against displacement and force against velocity, measured against model, for every fit
    of a motion-driven study (displacement or velocity in, force out): per fit (rows) its first
    fitted-on experiment and its first held-out one (not a view of the same record), each the
    lowest-cost run's prediction.

    The motion the model saw is rebuilt as it was (:func:`pipeline.models.inputs.channel_inputs`):
    the recorded channel, and the other one derived with the store's input hold, or read from the
    dataset file when that carries it (a recorded velocity, a damper's command voltage: see
    :func:`_stored_dataset`). A model that needs a channel neither has is drawn measured-only, so
    no prediction without its voltage is passed off as the model's. For a rate-independent model
    (``bwbn``; a quasi-static record whose time counts load steps) only the force-displacement loop
    is drawn, over the whole record; otherwise :data:`LOOP_WINDOW_S` seconds from the middle.

    Returns
    -------
    The figure, or ``None`` when the study has no fit with a finite best run.
    """
    from pipeline.models.inputs import DERIVABLE, channel_inputs

    s = summarize(ds) if summary is None else summary
    dt = float(ds.attrs["dt"])
    args = _model_args(ds)
    in_kind = signal_kinds(ds)[0]
    recs = stored_records(ds) if recs is None else recs
    data = ds[[v for v in ("data_input", "data_output", "data_n_samples") if v in ds]].load()
    labels = [str(e) for e in data.experiment.values]

    def length(e: str) -> int:
        return int(data.data_n_samples.sel(experiment=e)) if "data_n_samples" in data else data.sizes["time"]

    def span(e: str) -> tuple[int, int]:
        return scored_span(recs.get(e), length(e))

    sel = np.flatnonzero(s.study.values == study)
    rows = []
    for fit, at in groups(fit_labels(s)[sel], sort=False).items():
        i = lowest_cost(s, sel[at])
        if i is None:
            continue
        on = str(s.fitted_on.values[i]).split("+")
        own = [e for e in labels if e in on][:1]
        # a view of the same record over the same scored samples would draw the same loops again
        held = [
            e
            for e in labels
            if e not in on and not any(_same_record(data, e, o) and span(e) == span(o) for o in own)
        ]
        rows.append((fit, i, on, own + held[:1]))
    if not rows:
        return None
    model0 = get_model(str(s.model.values[rows[0][1]]))
    whole = bool(getattr(model0, "rate_independent", False))
    panels = 1 if whole else 2
    ncol = panels * max(len(r[3]) for r in rows)
    fig = Figure(figsize=(3.4 * ncol + 0.4, 0.9 + 2.9 * len(rows)), layout="constrained")
    axes = fig.subplots(len(rows), ncol, squeeze=False)
    x_unit, v_unit = _motion_units(ds)
    f_label = signal_label(ds, "output")
    other = "velocity" if in_kind == "displacement" else "displacement"
    for r, (fit, i, on, shown) in enumerate(rows):
        model = get_model(str(s.model.values[i]))
        best = s.estimate.isel(run=i).sel(param=list(model.param_names)).values
        for c, e in enumerate(shown):
            n = length(e)
            u = data.data_input.sel(experiment=e).values[:n]
            y = data.data_output.sel(experiment=e).values[:n]
            rec = recs.get(e)
            channels = dict(rec.channels) if rec is not None else {}
            if other in channels:
                motion = {in_kind: u, other: channels[other]}
            else:
                op = DERIVABLE[(in_kind, other)]
                motion = {
                    in_kind: u,
                    other: channel_inputs(u, dt, args["substeps"], args["hold"], operation=op)[0],
                }
            missing = [
                ch
                for ch in getattr(model, "channels", ())
                if ch not in (*MOTION_KINDS, *channels) and ch not in dict(getattr(model, "optional", ()))
            ]
            # without the dataset file, whether the fit had its optional channels is unknown
            unknown = not recs and bool(getattr(model, "optional", ()))
            pred = None
            if not missing and not unknown:
                pred = model.simulate(best, u, dt, **args, **_kinds(ds, model), channels=channels)
            win = _loop_window(span(e), 1.0 / dt, whole)
            own = "own" if e in on else "held out"
            for k, (kind, unit) in enumerate((("displacement", x_unit), ("velocity", v_unit))[:panels]):
                ax = axes[r, panels * c + k]
                xs = motion[kind][win]
                ax.plot(xs, y[win], **REFERENCE_STYLE, label="measured")
                if pred is not None and np.all(np.isfinite(pred)):
                    ax.plot(xs, pred[win], **FIT_STYLE, label="model")
                elif pred is None:
                    ax.text(
                        0.5,
                        0.05,
                        "model needs a channel the store lacks",
                        ha="center",
                        fontsize=7,
                        transform=ax.transAxes,
                    )
                ax.set_xlabel(f"{kind} ({unit})")
                ax.set_ylabel(f_label)
                ax.set_title(f"fit {fit}: {e} ({own})", fontsize=8)
                ax.xaxis.set_major_locator(MaxNLocator(5))
        for c in range(panels * len(shown), ncol):
            axes[r, c].set_axis_off()
    axes[0, 0].legend(fontsize=7)
    part = "the whole" if whole else f"{LOOP_WINDOW_S:g} s from the middle of the"
    fig.suptitle(f"{study}: force loops, measured and model ({part} scored part of each record)")
    return fig


def _widest_fit(preds: dict) -> str:
    """The fit trained on the most experiments (the first such): the one whose residuals say most."""
    return max(preds, key=lambda f: len(preds[f][0].split("+")))


def figures(ds: xr.Dataset, *, summary: xr.Dataset | None = None) -> Iterator[tuple[str, Figure]]:
    """Every figure the stored studies support, as ``(name, figure)``, one at a time.

    Parameters
    ----------
    ds : a results store (:func:`pipeline.results.open_results`).
    summary : its :func:`pipeline.tables.summarize`, when already loaded (else loaded here, once).
    """
    s_all = summarize(ds) if summary is None else summary
    boucwen = ds.attrs.get("model") == "boucwen"
    recs = None  # the dataset file's records, read once, when a fit figure first needs them
    for study, kind in study_kinds(s_all).items():
        sel = np.flatnonzero(s_all.study.values == study)
        sub, s = ds.isel(run=sel), s_all.isel(run=sel)
        if kind in ("fits", "diagnose"):
            recs = stored_records(ds) if recs is None else recs
            preds = _fit_predictions(sub, study, summary=s, recs=recs)
            if kind == "diagnose":  # the nominal model and the best augmented one: not every refit
                preds = _diagnose_pair(s, preds, str(ds.attrs["model"]))
            if not preds:
                continue
            # a rate-independent model's record counts load steps: no time axis, no spectrum
            steps = any(get_model(str(m)).rate_independent for m in np.unique(s.model.values))
            title = f"{study}: measured and predicted output"
            yield f"{study}_overlay", fit_overlay(sub, preds, title, load_steps=steps)
            if not steps:
                yield f"{study}_frf", frf(sub, preds, study)
            yield f"{study}_residuals", fit_residuals(sub, preds, _widest_fit(preds), study, load_steps=steps)
            if kind == "fits" and "valve_boucwen" in s.model.values:
                yield f"{study}_hysteresis", valve_loops(sub, study, summary=s)
            kinds = signal_kinds(sub)
            if kind == "fits" and kinds[0] in MOTION_KINDS and kinds[1] == "force":
                loops = damper_loops(sub, study, summary=s, recs=recs)
                if loops is not None:
                    yield f"{study}_loops", loops
        elif kind == "de_settings":
            title = f"{study}: convergence per DE setting"
            yield f"{study}_convergence", convergence(sub, "de_setting", title, summary=s)
        elif kind == "ranges":
            yield f"{study}_convergence", convergence(sub, "stage", f"{study}: convergence", summary=s)
            yield f"{study}_scatter", scatter(sub, "stage", f"{study}: estimates per stage", summary=s)
            if boucwen:
                title = f"{study}: lowest-MSE run per stage (Figs 5-6)"
                yield f"{study}_hysteresis", hysteresis(sub, "stage", title, summary=s)
        else:
            for nk, at in groups(s.noise_kind.values).items():
                k, sk, stem = sub.isel(run=at), s.isel(run=at), f"{study}_{nk}"
                yield f"{stem}_overlay", overlay(k, f"{stem}: best run per level (Fig. 7)", summary=sk)
                yield f"{stem}_convergence", convergence(k, "nsr", f"{stem}: convergence", summary=sk)
                yield f"{stem}_scatter", scatter(k, "nsr", f"{stem}: estimates across seeds", summary=sk)
                if boucwen:
                    title = f"{stem}: hysteresis loops (Figs 5-6)"
                    yield f"{stem}_hysteresis", hysteresis(k, "nsr", title, summary=sk)


def _diagnose_pair(s: xr.Dataset, preds: dict, nominal: str) -> dict:
    """Of a diagnosis's fits, the nominal model's lowest-cost one on the most experiments and the
    lowest-cost fit of another model on the same experiments."""
    best = {}
    for fit, at in groups(fit_labels(s), sort=False).items():
        i = lowest_cost(s, at)
        if fit in preds and i is not None:
            best[fit] = (str(s.model.values[i]), str(s.fitted_on.values[i]), float(s.cost.values[i]))
    base = [f for f, (m, _, _) in best.items() if m == nominal]
    if not base:
        return {}
    # on the most experiments (the diagnosis's training set), not a one-experiment probe
    b = min(base, key=lambda f: (-len(best[f][1].split("+")), best[f][2]))
    rivals = [f for f, (m, on, _) in best.items() if m != nominal and on == best[b][1]]
    pair = [b] + ([min(rivals, key=lambda f: best[f][2])] if rivals else [])
    return {f: preds[f] for f in pair}


def build_figures(ds: xr.Dataset, folder: Path, *, summary: xr.Dataset | None = None) -> list[Path]:
    """Write every figure of :func:`figures` as ``folder/NAME.png``; return the paths."""
    return [save_figure(fig, Path(folder) / f"{name}.png") for name, fig in figures(ds, summary=summary)]


def confusion_figure(confusion, path: Path) -> Path:
    """The blind study's confusion matrix (rows hidden effect, columns named), counts annotated."""
    fig = Figure(figsize=(1 + 0.7 * confusion.shape[1], 1 + 0.55 * confusion.shape[0]), layout="constrained")
    ax = fig.subplots()
    ax.imshow(confusion.values, cmap="Blues")
    ax.set_xticks(range(confusion.shape[1]), confusion.columns, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(confusion.shape[0]), confusion.index, fontsize=8)
    for (r, c), v in np.ndenumerate(confusion.values):
        if v:
            ax.text(
                c,
                r,
                str(v),
                ha="center",
                va="center",
                fontsize=8,
                color="white" if v > confusion.values.max() / 2 else "black",
            )
    ax.set_xlabel("named by the diagnosis")
    ax.set_ylabel("hidden effect")
    return save_figure(fig, path)
