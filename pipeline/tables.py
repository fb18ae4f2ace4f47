"""Statistics tables built from the results store alone (never recomputing a run).

Every table reads one in-memory summary of the store (:func:`summarize`: each run's coordinates and
final estimate, loaded once, so that building a table costs time linear in the runs and never indexes
the lazy store row by row). Each table is a ``pandas.DataFrame`` with the paper's published figures in
``*_paper`` columns beside ours; its ``attrs`` hold a ``note`` (what the columns are, which runs
diverged) and ``compact``, the columns of the terminal view (:func:`terminal_view`). :func:`write_table`
writes the full table as Markdown and CSV.
"""

import json
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from pipeline.noise import mse_floor
from pipeline.results import final_estimate
from pipeline.schema import STATUS_DIVERGED

PARAMS = ("m", "c", "alpha", "beta", "A")

#: Kyprianou, Worden & Panet (2001) Table 4: best of 20 runs per output-noise level
PAPER_TABLE4 = pd.DataFrame(
    [
        [0.1, 1.00, 19.99, 1.50, -1.47, 6685, 1.54e-4],
        [1, 0.99, 19.96, 1.50, -1.61, 6682, 0.01],
        [10, 0.99, 19.90, 1.50, -1.12, 6701, 0.98],
        [20, 0.9993, 20.19, 1.54, -1.41, 6679, 3.88],
        [40, 0.98, 20.00, 1.47, -2.07, 6583, 13.63],
        [60, 0.99, 19.43, 1.54, -0.95, 6765, 26.03],
        [80, 1.01, 20.01, 1.52, -2.03, 6790, 39.89],
        [100, 0.98, 20.07, 1.52, -0.66, 6631, 49.57],
    ],
    columns=["nsr", *PARAMS, "mse"],
).set_index("nsr")

#: Tables 1-3: per stage, (lowest-MSE vector, mean, std) per parameter, and the stage's best MSE (%)
PAPER_RANGES = {
    1: {
        "lmse": [0.9915, 20.28, 1.421, -1.433, 6636],
        "mean": [1.0652, 20.666, 1.8135, -4.076, 6964],
        "std": [0.1313, 2.0141, 0.6843, 3.5959, 847.2],
        "best_mse": 0.0208,
    },
    2: {
        "lmse": [1.0010, 19.95, 1.485, -1.366, 6690],
        "mean": [1.0009, 19.9656, 1.4863, -1.4863, 6685],
        "std": [0.0030, 0.0475, 0.0148, 0.1337, 20.151],
        "best_mse": 0.0025,
    },
    3: {
        "lmse": [1.0, 20.0, 1.5, -1.5, 6680],
        "mean": [1.0003, 19.9824, 1.4937, -1.4965, 6681],
        "std": [0.0016, 0.0310, 0.0094, 0.0856, 8.0826],
        "best_mse": 1.332e-10,
    },
}


#: an estimate closer to a search bound than this share of the box width (in the coordinates DE
#: searched: ln|p| for a log-scaled parameter) is flagged as on the edge
EDGE_TOL = 1e-3
#: per-run variables small enough to hold in memory for every table and figure
SUMMARY_VARIABLES = ("mse_clean", "true_params", "lower", "upper", "log_search", "mse", "fit_percent", "rmse")


def summarize(ds: xr.Dataset) -> xr.Dataset:
    """The per-run summary every table and figure reads, in memory: run coordinates, each run's final
    estimate ``estimate (run, param)``, its cost ``cost (run)`` (the fitted eq. 8 MSE in percent,
    penalty included) and whether it is the refined one, ``polished (run)``
    (:func:`pipeline.results.final_estimate`), and the small per-run variables of
    :data:`SUMMARY_VARIABLES` present in the store.

    Parameters
    ----------
    ds : a results store from :func:`pipeline.results.open_results` (or a selection of its runs), or
        a summary already, returned unchanged.
    """
    if "estimate" in ds and "cost" in ds:
        return ds
    fin = final_estimate(ds)
    small = ds[[v for v in SUMMARY_VARIABLES if v in ds]]
    return small.assign(estimate=fin.final_params, cost=fin.final_cost, polished=fin.polished).load()


def diverged(summary: xr.Dataset) -> np.ndarray:
    """Runs whose DE diverged (status, or no finite cost): left out of every best run and spread."""
    bad = ~np.isfinite(summary.cost.values)
    if "status" in summary.coords:
        bad |= summary.status.values == STATUS_DIVERGED
    return bad


def fit_labels(summary: xr.Dataset) -> np.ndarray:
    """The fit each run belongs to: the ``fit`` coordinate of a ``fits`` study. A diagnosis names
    its fits by their job keys instead (``baseline/linear/s0``: the fit, then the seed), so where
    ``fit`` is empty the key without its seed segment is the fit."""
    keys = summary.run_key.values.astype(str)
    fits = summary.fit.values.astype(str) if "fit" in summary.coords else np.full(keys.shape, "")
    return np.array([f or re.sub(r"/(s|seed=)\d+$", "", k) for f, k in zip(fits, keys, strict=True)])


def study_kinds(ds: xr.Dataset) -> dict[str, str]:
    """What each study of a store is, which decides its tables and figures: ``noise`` (Table 4),
    ``ranges`` (Tables 1-3), ``de_settings``, ``fits`` (studies of a measured dataset: identify,
    experimental, real data) or ``diagnose`` (the fits of a gap diagnosis)."""
    kinds = {}
    for study in dict.fromkeys(ds.study.values.astype(str)):
        at = ds.study.values == study
        if ds.attrs.get("sweep") in ("diagnose", "blind"):
            kinds[study] = "diagnose"
        elif "mse" in ds:
            kinds[study] = "fits"
        elif "de_setting" in ds.coords and (ds.de_setting.values[at] != "").all():
            kinds[study] = "de_settings"
        elif ds.stage.values[at].max() > 1 or study.startswith("ranges"):
            kinds[study] = "ranges"
        else:
            kinds[study] = "noise"
    return kinds


def groups(labels: np.ndarray, *, sort: bool = True) -> dict:
    """Positions of each distinct value of ``labels``, in one pass over them; values in order, or in
    order of first appearance when not ``sort``."""
    series = pd.Series(np.asarray(labels))
    return {k: np.asarray(v) for k, v in series.groupby(series, sort=sort, dropna=False).indices.items()}


def lowest_cost(summary: xr.Dataset, at: np.ndarray) -> int | None:
    """Position of the lowest-cost run among ``at`` that did not diverge, or None."""
    ok = at[~diverged(summary)[at]]
    return int(ok[np.argmin(summary.cost.values[ok])]) if ok.size else None


def on_edge(summary: xr.Dataset, run: int, names: Sequence[str]) -> str:
    """The parameters of ``run`` whose estimate lies on its search box (within :data:`EDGE_TOL` of
    the box width) or beyond it (DE's penalty lets a member leave the box), as ``"beta (upper)"`` or
    ``"beta (below lower)"``: the box, not the data, decided those values.

    A log-scaled parameter (``log_search``) is measured in ln|p|, where DE searched it: on a box
    [1, 1e7] an estimate of 1e3 is three decades inside, not within 0.1 % of the width of the lower
    bound."""
    row = summary.isel(run=run).sel(param=list(names))
    est, lo, hi = (np.asarray(row[v].values, dtype=float) for v in ("estimate", "lower", "upper"))
    logs = np.asarray(row["log_search"].values == 1) if "log_search" in row else np.zeros(est.shape, bool)
    with np.errstate(divide="ignore", invalid="ignore"):  # ln of a linear parameter's 0 is not used
        est, lo, hi = (np.where(logs, np.log(np.abs(x)), x) for x in (est, lo, hi))
    tol = EDGE_TOL * (hi - lo)
    flags = []
    for p, e, low, high, t in zip(names, est, lo, hi, tol, strict=True):
        if not np.isfinite(e) or high == low:  # not searched: a fixed parameter
            continue
        if e - low <= t:
            flags.append(f"{p} ({'lower' if e >= low else 'below lower'})")
        elif high - e <= t:
            flags.append(f"{p} ({'upper' if e <= high else 'above upper'})")
    return ", ".join(flags)


def _note(summary: xr.Dataset, at: np.ndarray, text: str) -> str:
    """``text`` and the run keys of the diverged runs among ``at``."""
    bad = at[diverged(summary)[at]]
    if bad.size:
        keys = ", ".join(str(k) for k in summary.run_key.values[bad][:20])
        more = f" and {bad.size - 20} more" if bad.size > 20 else ""
        text += f" Diverged runs ({bad.size}, left out of the best runs and spreads): {keys}{more}."
    return text


def _seeds_phrase(counts: pd.Series) -> str:
    """``"20 seeds"``, or when the rows differ, which column counts them."""
    distinct = sorted({int(c) for c in counts})
    return f"{distinct[0]} seeds" if len(distinct) == 1 else f"seeds (column {counts.name})"


def noise_tables(ds: xr.Dataset, study: str) -> dict[str, pd.DataFrame]:
    """Table 4 (and its equation-noise counterpart) for one study, per noise kind.

    Per NSR level: the lowest-cost run of the level's seeds, its parameters, its MSE against the
    noisy reference (the fitted cost) and against the clean signal, the output-noise floor
    ``100 r^2/(1+r^2)``, the parameter errors of that run in percent, the parameters it has on the
    search box, and the spread (std, ddof=1) of the estimates across the seeds that did not diverge.

    Parameters
    ----------
    ds : a results store or its :func:`summarize`.
    study : the study's name.
    """
    s = summarize(ds)
    names = [str(p) for p in s.param.values]
    bad = diverged(s)
    tables = {}
    in_study = s.study.values == study
    for kind in dict.fromkeys(s.noise_kind.values[in_study]):
        rows = []
        sel = np.flatnonzero(in_study & (s.noise_kind.values == kind))
        for nsr, at in groups(s.nsr.values[sel]).items():
            at = sel[at]
            ok = at[~bad[at]]
            run = lowest_cost(s, at)
            est = s.estimate.values[run] if run is not None else np.full(len(names), np.nan)
            true = s.true_params.values[at[0]]
            spread = s.estimate.values[ok].std(axis=0, ddof=1) if ok.size > 1 else np.full(len(names), np.nan)
            row = {"nsr": float(nsr), "runs": int(at.size), "diverged": int(at.size - ok.size)}
            row.update(dict(zip(names, est, strict=True)))
            row["mse_noisy"] = float(s.cost.values[run]) if run is not None else np.nan
            row["mse_clean"] = float(s.mse_clean.values[run]) if run is not None else np.nan
            if kind == "output":
                row["floor"] = mse_floor(float(nsr))
                row["mse_over_floor"] = row["mse_noisy"] / row["floor"] if row["floor"] > 0 else np.nan
            row["on_edge"] = on_edge(s, run, names) if run is not None else ""
            row.update(
                {f"err_{p}_%": 100 * (e - t) / abs(t) for p, e, t in zip(names, est, true, strict=True)}
            )
            row.update({f"std_{p}": v for p, v in zip(names, spread, strict=True)})
            if kind == "output" and float(nsr) in PAPER_TABLE4.index and names == list(PARAMS):
                paper = PAPER_TABLE4.loc[float(nsr)]
                row.update({f"{p}_paper": paper[p] for p in PARAMS})
                row["mse_paper"] = paper["mse"]
            rows.append(row)
        table = pd.DataFrame(rows).set_index("nsr")
        table.attrs["note"] = _note(
            s,
            sel,
            f"Parameter columns: the lowest-cost run of the {_seeds_phrase(table.runs)} at each NSR level"
            " (each run's final estimate); mse_noisy: its eq. 8 MSE against the noisy reference (what DE"
            " minimised), mse_clean: against the noise-free response"
            + ("; floor = 100 r^2/(1+r^2), r = NSR/100" if kind == "output" else "")
            + f"; err_*_%: its error against the reference; on_edge: its parameters within"
            f" {EDGE_TOL:.1%} of the box width of a search bound; std_*: spread (std, ddof=1) across"
            " the level's seeds."
            + (" Paper values (Table 4) in *_paper columns." if "mse_paper" in table else ""),
        )
        table.attrs["compact"] = [
            c
            for c in ("runs", "diverged", *names, "mse_noisy", "mse_clean", "floor", "on_edge")
            if c in table
        ]
        tables[f"{study}_{kind}"] = table
    return tables


def ranges_table(ds: xr.Dataset, study: str) -> pd.DataFrame:
    """Tables 1-3 in one frame: per stage and parameter the reference, the lowest-MSE vector, the
    mean and std over the stage's runs (ddof=1, runs that diverged left out), the stage's search box,
    the reduced range ``mean +- std`` it implies (eq. 13) and whether the reference lies inside it,
    whether the lowest-MSE estimate lies on the box, the stage's best MSE, and the paper's figures.

    Parameters
    ----------
    ds : a results store or its :func:`summarize`.
    study : the study's name.
    """
    s = summarize(ds)
    names = [str(p) for p in s.param.values]
    bad = diverged(s)
    sel = np.flatnonzero(s.study.values == study)
    rows = []
    for stage, at in groups(s.stage.values[sel]).items():
        at = sel[at]
        ok = at[~bad[at]]
        best = lowest_cost(s, at)
        est = s.estimate.values[ok]
        mean, std = est.mean(axis=0), est.std(axis=0, ddof=1) if ok.size > 1 else np.full(len(names), np.nan)
        edge = on_edge(s, best, names) if best is not None else ""
        paper = PAPER_RANGES.get(int(stage)) if names == list(PARAMS) else None
        for j, p in enumerate(names):
            ref = float(s.true_params.values[at[0], j])
            row = {
                "stage": int(stage),
                "param": p,
                "reference": ref,
                "lmse": s.estimate.values[best, j] if best is not None else np.nan,
                "lmse_on_edge": f"{p} (" in edge,
                "mean": mean[j],
                "std": std[j],
                "search_lower": float(s.lower.values[at[0], j]),
                "search_upper": float(s.upper.values[at[0], j]),
                "reduced_lower": mean[j] - std[j],
                "reduced_upper": mean[j] + std[j],
                "reference_inside": bool(mean[j] - std[j] <= ref <= mean[j] + std[j]),
                "best_mse": float(s.cost.values[best]) if best is not None else np.nan,
                "runs": int(at.size),
                "diverged": int(at.size - ok.size),
            }
            if paper is not None:
                row.update(
                    {
                        "lmse_paper": paper["lmse"][j],
                        "mean_paper": paper["mean"][j],
                        "std_paper": paper["std"][j],
                        "best_mse_paper": paper["best_mse"],
                    }
                )
            rows.append(row)
    table = pd.DataFrame(rows).set_index(["stage", "param"])
    table.attrs["note"] = _note(
        s,
        sel,
        f"Per stage, over its {_seeds_phrase(table.runs)}: lmse: the lowest-MSE run's estimate"
        " (lmse_on_edge: within"
        f" {EDGE_TOL:.1%} of the box width of a search bound); mean, std (ddof=1) of the estimates;"
        " reduced range = mean +- std (eq. 13), the next stage's box. DE settings of this study: see the"
        " store's config attrs (the ranges sweep uses de=paper, F 0.9 / CR 0.5, unless de was set on the"
        " command line)." + (" Paper values in *_paper columns." if "lmse_paper" in table else ""),
    )
    table.attrs["compact"] = [
        "reference",
        "lmse",
        "lmse_on_edge",
        "mean",
        "std",
        "reduced_lower",
        "reduced_upper",
        "reference_inside",
        "best_mse",
        "runs",
    ]
    return table


def build_tables(ds: xr.Dataset, *, summary: xr.Dataset | None = None) -> dict[str, pd.DataFrame]:
    """Every table the stored studies support, by name.

    Parameters
    ----------
    ds : a results store (:func:`pipeline.results.open_results`).
    summary : its :func:`summarize`, when already loaded (else loaded here, once).
    """
    s = summarize(ds) if summary is None else summary
    tables: dict[str, pd.DataFrame] = {}
    fits = {}
    variances = output_variances(ds) if "data_output" in ds else None
    for study, kind in study_kinds(s).items():
        if kind in ("fits", "diagnose"):
            fits[study] = tables[f"{study}_fits"] = fits_table(s, study, variances)
        elif kind == "de_settings":
            tables[f"{study}_table"] = de_settings_table(ds, study)
        elif kind == "ranges":
            tables[f"{study}_tables_1_3"] = ranges_table(s, study)
        else:
            tables.update(noise_tables(s, study))
            levels = [v for v in (1.0, 10.0, 100.0) if v in s.nsr.values]
            k = (s.study.values == study) & (s.noise_kind.values == "output")
            enough = all(int((k & (s.nsr.values == v)).sum()) >= 20 for v in levels)
            if levels and enough and str(s.model.values[0]) == "boucwen":
                from pipeline.uncertainty import crb_table

                crb = crb_table(ds, levels=levels, study=str(study))
                crb.attrs["note"] = (
                    "Spread (std, ddof=1) of the estimates across seeds against the Cramer-Rao bound"
                    " sqrt(sigma^2 [(S^T S)^-1]_jj) at the reference, sigma = NSR/100 std(clean);"
                    " robust_*: 1.4826 MAD; ratio = spread / bound."
                )
                crb.attrs["compact"] = [
                    "runs",
                    *[c for c in crb if c.endswith("_ratio") and "_robust" not in c],
                ]
                tables[f"{study}_crb"] = crb
    linear = fits.get("linear")
    if linear is not None and {"low", "high"} <= set(linear.index):
        tables["table5"] = table5(linear)
        if "boucwen" in fits:
            tables["two_step"] = two_step_summary(linear, fits["boucwen"])
    polish = polish_table(ds)
    if not polish.empty:
        polish.attrs["note"] = (
            "DE alone (*_de) against DE followed by the local refinement (de.polish=true, *_final: the"
            " run's final estimate) on the same runs; polished_share: share of runs whose refined vector"
            " lowered DE's best cost; medians over the group's runs, MSE in % (fitted cost)."
        )
        tables["polish"] = polish
    return tables


def markdown(table: pd.DataFrame, columns: Sequence[str] | None = None) -> str:
    """The table as Markdown (4 significant digits); a multi-level index becomes plain columns."""
    t = table if columns is None else table[list(columns)]
    if t.index.nlevels > 1:
        return t.reset_index().to_markdown(index=False, floatfmt=".4g")
    return t.to_markdown(floatfmt=".4g")


def terminal_view(table: pd.DataFrame, name: str) -> str:
    """A view that fits a terminal: the table's ``compact`` columns (else every column that is not a
    paper figure, spread or error; ``diverged`` only when a run diverged) as plain text with 4
    significant digits, and where the full table is."""
    compact = table.attrs.get("compact") or [
        c for c in table.columns if not (c.endswith("_paper") or c.startswith(("std_", "err_")))
    ]
    compact = [c for c in compact if c in table.columns and not (c == "diverged" and not table[c].any())]
    view = table[compact]
    if view.index.nlevels > 1:
        view = view.reset_index()
    text = (
        f"### {name}\n{view.to_string(float_format=lambda v: f'{v:.4g}', index=table.index.nlevels == 1)}\n"
    )
    hidden = len(table.columns) - len(compact)
    if hidden:
        text += f"({hidden} more column{'s' if hidden > 1 else ''} in tables/{name}.md and .csv)\n"
    return text


def write_table(table: pd.DataFrame, folder: Path, name: str, note: str = "") -> str:
    """Write ``name.csv`` and ``name.md`` (the full table, with ``note`` or the table's own note) into
    ``folder``; return the Markdown."""
    folder.mkdir(parents=True, exist_ok=True)
    table.to_csv(folder / f"{name}.csv")
    note = note or table.attrs.get("note", "")
    md = f"### {name}\n\n{note}\n\n" if note else f"### {name}\n\n"
    md += markdown(table) + "\n"
    (folder / f"{name}.md").write_text(md)
    return md


#: Table 5: the best linear systems of each level, their own and cross MSE (%)
PAPER_TABLE5 = pd.DataFrame(
    {
        "P1": [5.42, 11.87],
        "P2": [9687.0, 9021.0],
        "P3": [1.22, 1.15],
        "mse_own": [12.87, 16.10],
        "mse_cross": [45.07, 41.87],
    },
    index=pd.Index(["low", "high"], name="fit"),
)
#: section 8.3: the Bouc-Wen fit on the low level, and the two-step model, MSE (%) per level
PAPER_BOUCWEN = {"low": {"low": 11.17, "high": 41.10}, "two_step": {"low": 20.0, "high": 11.12}}


def output_variances(ds: xr.Dataset) -> dict[str, float]:
    """Variance of each stored experiment's measured output, over its own length (read once)."""
    data = ds[[v for v in ("data_output", "data_n_samples") if v in ds]].load()
    out = {}
    for e in data.experiment.values:
        y = data.data_output.sel(experiment=e).values
        n = int(data.data_n_samples.sel(experiment=e)) if "data_n_samples" in data else y.size
        out[str(e)] = float(np.var(y[:n]))
    return out


def box_label(ds: xr.Dataset) -> str:
    """Where the store's search box came from, from its ``search_box`` attribute
    (:func:`pipeline.databox.summary`): ``data``, ``user``, ``model`` or a mix naming the
    parameters; ``config`` for a store without the attribute (a simulated study, or made before data
    boxes: the box its configuration gave)."""
    from pipeline.databox import summary

    raw = ds.attrs.get("search_box")
    return summary(json.loads(raw)) if raw else "config"


def _scoring_note(ds: xr.Dataset) -> str:
    """What the store's per-experiment scores are, from its attributes: the experiments scored on
    the steady state (one period of a periodic record, simulated over several from rest) and the
    warm-up left out of every score."""
    import json

    note = ""
    periodic = json.loads(ds.attrs.get("periodic_experiments", "[]"))
    if periodic:
        note += (
            f" {', '.join(periodic)}: one period of a periodic steady state, simulated over"
            f" {ds.attrs.get('periods', '?')} periods from rest; their mse, fit% and rmse are"
            " steady-state figures (the last period)."
        )
    if int(ds.attrs.get("warmup", 0) or 0):
        note += f" The first {int(ds.attrs['warmup'])} samples of every record are a warm-up, not scored."
    return note


def fits_table(ds: xr.Dataset, study: str, variances: dict[str, float] | None = None) -> pd.DataFrame:
    """Per fit of a ``fits`` study, the lowest-cost run over its seeds: its parameters, those on the
    search box, its eq. 8 MSE and fit 100 (1 - NRMSE) on every experiment (own and cross), the RMS
    error in output units when the output variances are given (RMSE = sqrt(MSE / 100 var(y)), eq. 8
    inverted), and the spread (std, ddof=1) of the parameters and of the MSEs across seeds.

    Parameters
    ----------
    ds : a results store or its :func:`summarize`.
    study : the study's name.
    variances : per experiment the variance of its measured output (:func:`output_variances`).
    """
    s = summarize(ds)
    sel = np.flatnonzero(s.study.values == study)
    fits = fit_labels(s)
    labels = [str(e) for e in s["experiment"].values]
    bad = diverged(s)
    mse, fit_pct = s.mse.values, s.fit_percent.values
    box = box_label(s)
    rows = []
    for fit, at in groups(fits[sel], sort=False).items():
        at = sel[at]
        ok = at[~bad[at]]
        i = lowest_cost(s, at)
        j = at[0] if i is None else i
        est = s.estimate.values[j]
        names = [str(p) for p, v in zip(s.param.values, est, strict=True) if np.isfinite(v)]
        row = {
            "fit": fit,
            "fitted_on": str(s.fitted_on.values[j]),
            "model": str(s.model.values[j]),
            "box": box,
            "seeds": int(at.size),
            "diverged": int(at.size - ok.size),
            "best_cost": float(s.cost.values[i]) if i is not None else np.nan,
        }
        row.update({p: float(s.estimate.sel(param=p).values[j]) for p in names})
        row["on_edge"] = on_edge(s, i, names) if i is not None else ""
        row.update({f"mse_{e}": float(v) for e, v in zip(labels, mse[j], strict=True)})
        row.update({f"fit%_{e}": float(v) for e, v in zip(labels, fit_pct[j], strict=True)})
        if "rmse" in s:  # stored by the run over its scored samples (steady state, score window)
            row.update({f"rmse_{e}": float(v) for e, v in zip(labels, s.rmse.values[j], strict=True)})
        elif variances:
            row.update(
                {
                    f"rmse_{e}": float(np.sqrt(v / 100 * variances[e]))
                    for e, v in zip(labels, mse[j], strict=True)
                }
            )
        if ok.size > 1:
            row.update({f"std_{p}": float(s.estimate.sel(param=p).values[ok].std(ddof=1)) for p in names})
            row.update({f"std_mse_{e}": v for e, v in zip(labels, _finite_std(mse[ok]), strict=True)})
        rows.append(row)
    table = pd.DataFrame(rows).set_index("fit")
    table.attrs["note"] = _note(
        s,
        sel,
        f"Per fit, the lowest-cost run of its {_seeds_phrase(table.seeds)} (each run's final estimate):"
        " parameter columns, box (where the search box came from: data = derived from the record,"
        " pipeline/databox.py; user = set on the command line or in the sweep file; model ="
        " conf/model/NAME.yaml), on_edge (parameters within"
        f" {EDGE_TOL:.1%} of the box width of a search bound), best_cost (the fitted cost: eq. 8 MSE"
        " summed over the fitted experiments, + penalty); per experiment E: mse_E (eq. 8, %), fit%_E"
        " = 100 (1 - NRMSE), rmse_E in output units; std_*: spread (ddof=1) across seeds."
        + _scoring_note(ds),
    )
    table.attrs["compact"] = [
        c
        for c in table.columns
        if c in ("fitted_on", "model", "box", "seeds", "diverged", "best_cost", "on_edge")
        or c.startswith(("mse_", "fit%_"))
    ]
    return table


def _finite_std(x: np.ndarray) -> np.ndarray:
    """Std (ddof=1) along the runs of the finite entries (a seed whose prediction of an experiment
    diverged has an infinite MSE there), NaN where fewer than two are finite."""
    x = np.where(np.isfinite(x), x, np.nan)
    n = np.sum(np.isfinite(x), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 1, np.nanstd(x, axis=0) * np.sqrt(n / np.maximum(n - 1, 1)), np.nan)


def table5(fits: pd.DataFrame) -> pd.DataFrame:
    """Table 5 from the linear fits of the low and high levels: parameters, own and cross MSE, and
    the paper's figures."""
    rows = []
    for fit, other in (("low", "high"), ("high", "low")):
        r = fits.loc[fit]
        rows.append(
            {
                "fit": fit,
                "P1": r["P1"],
                "P2": r["P2"],
                "P3": r["P3"],
                "mse_own": r[f"mse_{fit}"],
                "mse_cross": r[f"mse_{other}"],
                "cross_over_own": r[f"mse_{other}"] / r[f"mse_{fit}"],
                **{f"{k}_paper": v for k, v in PAPER_TABLE5.loc[fit].items()},
            }
        )
    table = pd.DataFrame(rows).set_index("fit")
    table.attrs["note"] = (
        "The lowest-cost linear fit (of its seeds) on each level: P1-P3, its MSE (%) on its own level and"
        " on the other (cross); paper values (Table 5) in *_paper columns."
    )
    return table


def two_step_summary(linear: pd.DataFrame, boucwen: pd.DataFrame) -> pd.DataFrame:
    """The worse cross MSE of the linear models against each Bouc-Wen model's, and the cut in percent
    (the issue's criterion: the two-step model cuts the worse linear cross MSE by >= 30 %)."""
    worse_linear = max(linear.loc["low", "mse_high"], linear.loc["high", "mse_low"])
    rows = [
        {
            "model": "linear (worse cross MSE)",
            "mse_low": linear.loc["high", "mse_low"],
            "mse_high": linear.loc["low", "mse_high"],
            "worse_mse": worse_linear,
            "cut_%": 0.0,
        }
    ]
    for fit in boucwen.index:
        worse = max(boucwen.loc[fit, "mse_low"], boucwen.loc[fit, "mse_high"])
        paper = PAPER_BOUCWEN.get(fit, {})
        rows.append(
            {
                "model": f"boucwen {fit}",
                "mse_low": boucwen.loc[fit, "mse_low"],
                "mse_high": boucwen.loc[fit, "mse_high"],
                "worse_mse": worse,
                "cut_%": 100 * (worse_linear - worse) / worse_linear,
                "mse_low_paper": paper.get("low", np.nan),
                "mse_high_paper": paper.get("high", np.nan),
            }
        )
    table = pd.DataFrame(rows).set_index("model")
    table.attrs["note"] = (
        "MSE (%) per level of the lowest-cost fit of each model; worse_mse: the larger of the two;"
        " cut_%: how much a Bouc-Wen model cuts the linear models' worse cross MSE (section 8.3)."
    )
    return table


#: the MSE (%) a run must reach to count as a success in the DE-settings study (issue 8)
SUCCESS_MSE = 1e-6


def de_settings_table(ds: xr.Dataset, study: str, target: float = SUCCESS_MSE) -> pd.DataFrame:
    """Per DE setting: the success rate (share of seeds whose best cost falls below ``target``; a
    diverged run fails), the evaluations to reach it (median and max over the successful seeds:
    population size times the first generation below target, the initial population counted as
    generation 0), and the median final MSE (of the final estimates). Reads the per-generation
    ``best_cost`` history of the study's runs, so ``ds`` is the store itself, not a summary."""
    s = summarize(ds)
    sel = np.flatnonzero(s.study.values == study)
    hist = np.asarray(ds.best_cost.isel(run=sel).values)
    bad = diverged(s)
    rows = []
    for setting, at in groups(s.de_setting.values[sel], sort=False).items():
        h, runs = hist[at], sel[at]
        below = h < target
        reached = below.any(axis=1)
        first = np.argmax(below, axis=1)
        pop = int(s.de_pop_size.values[runs[0]])
        evals = (first[reached] + 1) * pop
        rows.append(
            {
                "setting": str(setting),
                "strategy": str(s.de_strategy.values[runs[0]]),
                "F": float(s.de_F.values[runs[0]]),
                "CR": float(s.de_CR.values[runs[0]]),
                "pop_size": pop,
                "seeds": int(at.size),
                "diverged": int(bad[runs].sum()),
                "success_rate": float(reached.mean()),
                "evals_to_target_median": float(np.median(evals)) if evals.size else np.nan,
                "evals_to_target_max": float(evals.max()) if evals.size else np.nan,
                "final_mse_median": float(np.median(s.cost.values[runs])),
            }
        )
    table = pd.DataFrame(rows).set_index("setting")
    generations = hist.shape[1] - 1
    table.attrs["note"] = _note(
        s,
        sel,
        f"Success: best MSE below {target:g} % within {generations} generations; evaluations to"
        " target = population size x (first generation below target + 1), over the successful seeds;"
        " final_mse_median: median over the seeds of the final estimate's MSE (%).",
    )
    return table


def polish_table(ds: xr.Dataset) -> pd.DataFrame:
    """DE alone against DE followed by the local refinement (``de.polish=true``), on the same runs.

    Each refined run holds both stages: DE's best (its cost, ``n_evals`` members, its wall time
    ``wall_time - polish_wall_time``) and the final estimate after refinement
    (:func:`pipeline.results.final_estimate`: ``n_evals + polish_n_evals`` members, ``wall_time``).
    Per group of runs (study, noise kind, NSR, stage, the simulated experiment, and the fit of a
    study of a measured dataset, :func:`fit_labels`, where the store has them): the number of runs,
    the share whose final estimate is the refined one, and for each stage the median evaluations and
    wall time, and the median and best fitted MSE (eq. 8 summed over the fitted experiments,
    percent). Runs that were not refined are left out; empty when none was.
    """
    # a store of fits has an `experiment` dimension (the dataset's), not a per-run coordinate
    cols = [
        c
        for c in ("study", "noise_kind", "nsr", "stage", "experiment")
        if c in ds.coords and ds[c].dims == ("run",)
    ]
    done = np.isfinite(np.asarray(ds["polish_status"].values, dtype=float)) if "polish_status" in ds else []
    if not np.any(done):
        return pd.DataFrame()
    sub = ds.isel(run=np.flatnonzero(done))
    fin = final_estimate(sub)
    frame = pd.DataFrame({c: sub[c].values for c in cols})
    fitted = [study for study, kind in study_kinds(sub).items() if kind in ("fits", "diagnose")]
    if fitted:
        measured = np.isin(sub.study.values.astype(str), fitted)
        frame["fit"] = np.where(measured, fit_labels(sub), "")
        cols.append("fit")
    frame["polished"] = fin.polished.values
    frame["evals_de"] = sub.n_evals.values.astype(float)
    frame["evals_total"] = frame["evals_de"] + sub.polish_n_evals.values
    frame["wall_de_s"] = sub.wall_time.values - sub.polish_wall_time.values
    frame["wall_total_s"] = sub.wall_time.values
    frame["mse_de"] = fin.de_cost.values
    frame["mse_final"] = fin.final_cost.values
    groups = frame.groupby(cols, sort=False) if cols else frame.groupby(np.zeros(len(frame)))
    table = groups.agg(
        runs=("polished", "size"),
        polished_share=("polished", "mean"),
        evals_de=("evals_de", "median"),
        evals_total=("evals_total", "median"),
        wall_de_s=("wall_de_s", "median"),
        wall_total_s=("wall_total_s", "median"),
        mse_de_median=("mse_de", "median"),
        mse_final_median=("mse_final", "median"),
        mse_de_best=("mse_de", "min"),
        mse_final_best=("mse_final", "min"),
    )
    # a column that is the same for every group says nothing here; one group keeps its last level
    # (the fit of a study of a measured dataset) as its name
    flat = [n for n in table.index.names if n is not None and table.index.get_level_values(n).nunique() == 1]
    if table.index.nlevels > 1 and len(flat) == table.index.nlevels:
        flat = flat[:-1]
    if 0 < len(flat) < table.index.nlevels:
        table = table.droplevel(flat)
    return table
