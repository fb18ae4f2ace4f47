"""Figures (PNG) from the results store: overlays and hysteresis loops as in the paper's Figs 5-7,
convergence with quantile bands across seeds, and parameter scatter across seeds."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from pipeline.models import boucwen, get_model

#: seconds of record shown in time-domain overlays
WINDOW_S = 2.0
#: seconds of record drawn in hysteresis loops: longer records only overdraw the same loops
LOOP_WINDOW_S = 4.0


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


def _final_best(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    fin = ds[["best_params", "best_cost"]].isel(generation=-1).load()
    return fin.best_params.values, fin.best_cost.values


def _record(ds: xr.Dataset, name: str, run: int, n: int | None = None) -> np.ndarray:
    """One run's record, read alone: indexing before ``.values`` avoids loading every run."""
    return ds[name].isel(run=run, time=slice(0, n)).values


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def overlay(ds: xr.Dataset, path: Path, title: str) -> Path:
    """Per NSR level: the reference the fit saw against the best run's prediction (Fig. 7)."""
    model = get_model(ds.attrs["model"])
    dt, substeps = float(ds.attrs["dt"]), int(ds.attrs["substeps"])
    best, cost = _final_best(ds)
    levels = np.unique(ds.nsr.values)
    n = int(min(ds.sizes["time"], round(WINDOW_S / dt)))
    fig, axes = plt.subplots(
        int(np.ceil(len(levels) / 2)),
        2,
        figsize=(11, 1.9 * np.ceil(len(levels) / 2)),
        sharex=True,
        squeeze=False,
    )
    t = ds.time.values[:n]
    for ax, nsr in zip(axes.T.ravel(), levels, strict=False):
        at = np.flatnonzero((ds.nsr == nsr).values)
        i = at[np.argmin(cost[at])]
        u = _record(ds, "input", i, n)
        pred = model.simulate(best[i], u, dt, substeps=substeps)
        ax.plot(t, _record(ds, "reference", i, n), "k-", lw=0.8, label="reference")
        ax.plot(t, pred[:n], "r--", lw=0.8, label="identified")
        ax.set_title(f"NSR {nsr:g} %: MSE {cost[i]:.3g} %", fontsize=9)
    for ax in axes.T.ravel()[len(levels) :]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=8, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title)
    return _save(fig, path)


def hysteresis(ds: xr.Dataset, group: str, path: Path, title: str) -> Path:
    """Hysteretic force against displacement, reference against the best run of each group value
    (NSR level or stage), as in Figs 5-6."""
    dt, substeps = float(ds.attrs["dt"]), int(ds.attrs["substeps"])
    best, cost = _final_best(ds)
    groups = np.unique(ds[group].values)
    ncols = min(4, len(groups))
    nrows = int(np.ceil(len(groups) / ncols))
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(3.4 * ncols, 3 * nrows), squeeze=False, sharex=True, sharey=True
    )
    for ax in axes.ravel()[len(groups) :]:
        ax.axis("off")
    for ax, g in zip(axes.ravel(), groups, strict=False):
        at = np.flatnonzero((ds[group] == g).values)
        i = at[np.argmin(cost[at])]
        u = _record(ds, "input", i, round(LOOP_WINDOW_S / dt))
        ref_states = boucwen_states(ds.true_params.isel(run=i).values, u, dt, substeps)
        fit_states = boucwen_states(best[i], u, dt, substeps)
        ax.plot(ref_states[:, 0], ref_states[:, 2], "k-", lw=0.6, label="reference")
        ax.plot(fit_states[:, 0], fit_states[:, 2], "r--", lw=0.6, label="identified")
        ax.set_title(f"{group} {g:g}", fontsize=9)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 2))
    for ax in axes[-1]:
        ax.set_xlabel("x (m)")
    for ax in axes[:, 0]:
        ax.set_ylabel("z (N)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def convergence(ds: xr.Dataset, group: str, path: Path, title: str) -> Path:
    """Best cost per generation: median and 10-90 % band across the seeds of each group value."""
    fig, ax = plt.subplots(figsize=(7, 4))
    gen = ds.generation.values
    bc = ds.best_cost.load().values
    for g in np.unique(ds[group].values):
        at = (ds[group] == g).values
        q = np.nanquantile(np.where(np.isfinite(bc[at]), bc[at], np.nan), [0.1, 0.5, 0.9], axis=0)
        (line,) = ax.semilogy(gen, q[1], lw=1.2, label=f"{group} {g:g}")
        ax.fill_between(gen, q[0], q[2], color=line.get_color(), alpha=0.2)
    ax.set_xlabel("generation")
    ax.set_ylabel("best cost (MSE % + penalty)")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(title)
    return _save(fig, path)


def scatter(ds: xr.Dataset, group: str, path: Path, title: str) -> Path:
    """Every seed's final estimate of each parameter against the group value, reference dashed."""
    best, _ = _final_best(ds)
    names = [str(p) for p in ds.param.values]
    x = ds[group].values
    fig, axes = plt.subplots(1, len(names), figsize=(2.6 * len(names), 2.8), squeeze=False)
    for j, (ax, p) in enumerate(zip(axes[0], names, strict=True)):
        jitter = 1 + 0.04 * (np.random.default_rng(j).random(len(x)) - 0.5)  # fixed, only for legibility
        ax.plot(x * jitter, best[:, j], ".", ms=3, alpha=0.6)
        ax.axhline(float(ds.true_params.isel(run=0, param=j)), color="k", ls="--", lw=0.8)
        if group == "nsr" and np.all(x > 0):
            ax.set_xscale("log")
        ax.set_title(p)
        ax.set_xlabel(group)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def build_figures(ds: xr.Dataset, folder: Path) -> list[Path]:
    """Every figure the stored studies support."""
    paths = []
    for study in np.unique(ds.study.values):
        if "mse" in ds:
            paths += fit_figures(ds, str(study), folder)
            continue
        sub = ds.isel(run=(ds.study == study).values)
        is_boucwen = ds.attrs.get("model") == boucwen.MODEL.name
        if study == "identify":
            continue
        if sub.stage.values.max() > 1:
            paths.append(
                convergence(sub, "stage", folder / f"{study}_convergence.png", f"{study}: convergence")
            )
            paths.append(
                scatter(sub, "stage", folder / f"{study}_scatter.png", f"{study}: estimates per stage")
            )
            if is_boucwen:
                paths.append(
                    hysteresis(
                        sub,
                        "stage",
                        folder / f"{study}_hysteresis.png",
                        f"{study}: lowest-MSE run per stage (Figs 5-6)",
                    )
                )
            continue
        for kind in np.unique(sub.noise_kind.values):
            k = sub.isel(run=(sub.noise_kind == kind).values)
            stem = f"{study}_{kind}"
            paths.append(overlay(k, folder / f"{stem}_overlay.png", f"{stem}: best run per level (Fig. 7)"))
            paths.append(convergence(k, "nsr", folder / f"{stem}_convergence.png", f"{stem}: convergence"))
            paths.append(scatter(k, "nsr", folder / f"{stem}_scatter.png", f"{stem}: estimates across seeds"))
            if is_boucwen:
                paths.append(
                    hysteresis(k, "nsr", folder / f"{stem}_hysteresis.png", f"{stem}: hysteresis loops")
                )
    return paths


def _fit_predictions(ds: xr.Dataset, study: str):
    """Per fit of a study: its lowest-cost run's prediction of every experiment."""
    from pipeline.tables import fit_names

    dt, substeps = float(ds.attrs["dt"]), int(ds.attrs["substeps"])
    sub = ds.isel(run=(ds.study == study).values)
    fits = fit_names(sub)
    cost = sub.best_cost.isel(generation=-1).values
    out = {}
    for fit in dict.fromkeys(fits):
        at = np.flatnonzero(fits == fit)
        i = at[int(np.argmin(cost[at]))]
        model = get_model(str(sub.model.values[i]))
        best = sub.best_params.isel(run=i, generation=-1).sel(param=list(model.param_names)).values
        preds = {}
        # a family of the registry reads the record's kinds (a damper's velocity input); the store
        # keeps no extra channels, weights or periodic flags, so those figures are simulated without
        kinds = {k: ds.attrs[k] for k in ("input_kind", "output_kind") if k in ds.attrs and model.prepare}
        for e in ds.experiment.values:
            n = int(ds.data_n_samples.sel(experiment=e)) if "data_n_samples" in ds else ds.sizes["time"]
            u = ds.data_input.sel(experiment=e).values[:n]
            preds[str(e)] = (
                u,
                ds.data_output.sel(experiment=e).values[:n],
                model.simulate(
                    best, u, dt, substeps=substeps, hold=str(ds.attrs.get("input_hold", "zoh")), **kinds
                ),
            )
        out[fit] = (str(sub.fitted_on.values[i]), preds)
    return out


def fit_figures(ds: xr.Dataset, study: str, folder: Path) -> list[Path]:
    """For a fits study: measured against predicted output per fit and experiment, in time (a window)
    and in frequency (the H1 estimate of input-to-output transmissibility, Welch), as Figs 10-16."""
    from scipy import signal

    fs = 1.0 / float(ds.attrs["dt"])
    preds = _fit_predictions(ds, study)
    labels = [str(e) for e in ds.experiment.values]
    shape = (len(preds), len(labels))
    fig_t, ax_t = plt.subplots(*shape, figsize=(4.2 * shape[1], 2.2 * shape[0]), squeeze=False)
    fig_f, ax_f = plt.subplots(*shape, figsize=(4.2 * shape[1], 2.4 * shape[0]), squeeze=False, sharex=True)
    n_win = int(min(ds.sizes["time"], round(WINDOW_S * fs)))
    for r, (fit, (fitted_on, per_exp)) in enumerate(preds.items()):
        for c, e in enumerate(labels):
            u, y, p = per_exp[e]
            own = e in fitted_on.split("+")
            t = np.arange(len(y)) / fs
            mid = max(0, len(y) // 2 - n_win // 2)  # the strong part of a seismic-like record
            ax_t[r, c].plot(t[mid : mid + n_win], y[mid : mid + n_win], "k-", lw=0.7, label="measured")
            ax_t[r, c].plot(t[mid : mid + n_win], p[mid : mid + n_win], "r--", lw=0.7, label="model")
            ax_t[r, c].set_title(f"fit {fit} on {e} ({'own' if own else 'cross'})", fontsize=8)
            nper = min(512, len(u))
            f, pxx = signal.welch(u, fs, nperseg=nper)
            for series, style, lab in ((y, "k-", "measured"), (p, "r--", "model")):
                if np.all(np.isfinite(series)):
                    _, pxy = signal.csd(u, series, fs, nperseg=nper)
                    ax_f[r, c].semilogy(f, np.abs(pxy) / np.maximum(pxx, 1e-300), style, lw=0.8, label=lab)
            ax_f[r, c].set_title(f"fit {fit} on {e} ({'own' if own else 'cross'})", fontsize=8)
    ax_t[0, 0].legend(fontsize=7)
    ax_f[0, 0].legend(fontsize=7)
    for ax in ax_f[-1]:
        ax.set_xlabel("frequency (Hz)")
        ax.set_xlim(0, min(fs / 2, 60.0) if ds.attrs.get("input_kind") == "base_acceleration" else fs / 2)
    for ax in ax_t[-1]:
        ax.set_xlabel("time (s)")
    fig_t.suptitle(f"{study}: measured and predicted output")
    fig_f.suptitle(f"{study}: transmissibility |H1| measured and predicted")
    fig_t.tight_layout()
    fig_f.tight_layout()
    paths = [
        _save(fig_t, folder / f"{study}_overlay.png"),
        _save(fig_f, folder / f"{study}_transmissibility.png"),
    ]
    if any(str(m) == "valve_boucwen" for m in ds.model.values[(ds.study == study).values]):
        paths.append(valve_loops(ds, study, folder / f"{study}_hysteresis.png"))
    return paths


def valve_loops(ds: xr.Dataset, study: str, path: Path) -> Path:
    """Fig. 17: hysteretic force against relative displacement of each Bouc-Wen fit's best run on
    every experiment."""
    from pipeline.models.valve import boucwen_loops
    from pipeline.tables import fit_names

    dt, substeps = float(ds.attrs["dt"]), int(ds.attrs["substeps"])
    hold = str(ds.attrs.get("input_hold", "zoh"))
    sub = ds.isel(run=(ds.study == study).values)
    fits = fit_names(sub)
    cost = sub.best_cost.isel(generation=-1).values
    names = list(dict.fromkeys(fits))
    fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.4), squeeze=False)
    for ax, fit in zip(axes[0], names, strict=True):
        at = np.flatnonzero(fits == fit)
        i = at[int(np.argmin(cost[at]))]
        best = (
            sub.best_params.isel(run=i, generation=-1).sel(param=["P1", "P2", "P3", "P4", "P5", "P6"]).values
        )
        # largest record first, so the smaller loops are drawn on top of it
        for e in sorted(
            ds.experiment.values, key=lambda e: -float(np.nanstd(ds.data_input.sel(experiment=e)))
        ):
            n = int(ds.data_n_samples.sel(experiment=e)) if "data_n_samples" in ds else ds.sizes["time"]
            u = ds.data_input.sel(experiment=e).values[:n]
            rel, z = boucwen_loops(best, u, dt, substeps=substeps, hold=hold)
            ax.plot(rel, z, lw=0.5, label=str(e))
        ax.set_title(f"fit {fit} (on {sub.fitted_on.values[i]})", fontsize=9)
        ax.set_xlabel("relative displacement u (m)")
    axes[0, 0].set_ylabel("z (per unit mass)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{study}: hysteresis loops of the identified models (Fig. 17)")
    fig.tight_layout()
    return _save(fig, path)


def confusion_figure(confusion, path: Path) -> Path:
    """The blind study's confusion matrix (rows hidden effect, columns named), counts annotated."""
    fig, ax = plt.subplots(figsize=(1 + 0.7 * confusion.shape[1], 1 + 0.55 * confusion.shape[0]))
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
    fig.tight_layout()
    return _save(fig, path)
