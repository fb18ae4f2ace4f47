"""Statistics tables built from the results store alone (never recomputing a run).

Each table is a ``pandas.DataFrame`` with the paper's published figures in ``*_paper`` columns
beside ours, written as Markdown and CSV by :func:`write_table`.
"""

from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from pipeline.noise import mse_floor
from pipeline.results import final_summary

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


def noise_tables(ds: xr.Dataset, study: str) -> dict[str, pd.DataFrame]:
    """Table 4 (and its equation-noise counterpart) for one study, per noise kind.

    Per NSR level: the lowest-cost run's parameters, its MSE against the noisy reference (the
    fitted cost) and against the clean signal, the output-noise floor ``100 r^2/(1+r^2)``, the
    parameter errors of that run in percent, and the spread (std, ddof=1) of the estimates across
    seeds.
    """
    sub = ds.isel(run=(ds.study == study).values)
    names = [str(p) for p in sub.param.values]
    tables = {}
    for kind in np.unique(sub.noise_kind.values):
        k = sub.isel(run=(sub.noise_kind == kind).values)
        fin = k
        rows = []
        for nsr in np.unique(k.nsr.values):
            at = (k.nsr == nsr).values
            best_i = int(np.argmin(fin.best_cost.values[at]))
            run = np.flatnonzero(at)[best_i]
            est = fin.best_params.values[run]
            true = k.true_params.values[run]
            spread = (
                fin.best_params.values[at].std(axis=0, ddof=1)
                if at.sum() > 1
                else np.full(len(names), np.nan)
            )
            row = {"nsr": float(nsr), "runs": int(at.sum())}
            row.update({p: v for p, v in zip(names, est, strict=True)})
            row["mse_noisy"] = float(fin.best_cost.values[run])
            row["mse_clean"] = float(k.mse_clean.values[run])
            if kind == "output":
                row["floor"] = mse_floor(float(nsr))
                row["mse_over_floor"] = row["mse_noisy"] / row["floor"] if row["floor"] > 0 else np.nan
            row.update(
                {f"err_{p}_%": 100 * (e - t) / abs(t) for p, e, t in zip(names, est, true, strict=True)}
            )
            row.update({f"std_{p}": s for p, s in zip(names, spread, strict=True)})
            if kind == "output" and float(nsr) in PAPER_TABLE4.index and names == list(PARAMS):
                paper = PAPER_TABLE4.loc[float(nsr)]
                row.update({f"{p}_paper": paper[p] for p in PARAMS})
                row["mse_paper"] = paper["mse"]
            rows.append(row)
        tables[f"{study}_{kind}"] = pd.DataFrame(rows).set_index("nsr")
    return tables


def ranges_table(ds: xr.Dataset, study: str) -> pd.DataFrame:
    """Tables 1-3 in one frame: per stage and parameter the reference, the lowest-MSE vector, the
    mean and std over the stage's runs (ddof=1), the stage's search box, the reduced range
    ``mean +- std`` it implies (eq. 13) and whether the reference lies inside it, the stage's best
    MSE, and the paper's figures."""
    sub = ds.isel(run=(ds.study == study).values)
    names = [str(p) for p in sub.param.values]
    rows = []
    for stage in np.unique(sub.stage.values):
        s = sub.isel(run=(sub.stage == stage).values)
        fin = s
        best_i = int(np.argmin(fin.best_cost.values))
        est = fin.best_params.values
        mean, std = est.mean(axis=0), est.std(axis=0, ddof=1)
        paper = PAPER_RANGES.get(int(stage)) if names == list(PARAMS) else None
        for j, p in enumerate(names):
            ref = float(s.true_params.values[0, j])
            row = {
                "stage": int(stage),
                "param": p,
                "reference": ref,
                "lmse": est[best_i, j],
                "mean": mean[j],
                "std": std[j],
                "search_lower": float(s.lower.values[0, j]),
                "search_upper": float(s.upper.values[0, j]),
                "reduced_lower": mean[j] - std[j],
                "reduced_upper": mean[j] + std[j],
                "reference_inside": bool(mean[j] - std[j] <= ref <= mean[j] + std[j]),
                "best_mse": float(fin.best_cost.values[best_i]),
                "runs": int(s.sizes["run"]),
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
    return pd.DataFrame(rows).set_index(["stage", "param"])


def build_tables(ds: xr.Dataset) -> dict[str, pd.DataFrame]:
    """Every table the stored studies support, by name."""
    full, ds = ds, final_summary(ds)
    tables: dict[str, pd.DataFrame] = {}
    fits = {}
    for study in np.unique(ds.study.values):
        sub_stage = ds.stage.values[(ds.study == study).values]
        if "mse" in ds:  # a measured dataset: fits studies
            fits[study] = tables[f"{study}_fits"] = fits_table(ds, study, output_variances(full))
            continue
        if study == "identify":
            continue
        if "de_setting" in ds and (ds.de_setting.values[(ds.study == study).values] != "").all():
            tables[f"{study}_table"] = de_settings_table(full, study)
            continue
        if sub_stage.max() > 1 or study.startswith("ranges"):
            tables[f"{study}_tables_1_3"] = ranges_table(ds, study)
        else:
            tables.update(noise_tables(ds, study))
            levels = [v for v in (1.0, 10.0, 100.0) if v in ds.nsr.values]
            k = (ds.study == study) & (ds.noise_kind == "output")
            enough = all(int((k & (ds.nsr == v)).sum()) >= 20 for v in levels)
            if levels and enough and str(ds.model.values[0]) == "boucwen":
                from pipeline.uncertainty import crb_table

                tables[f"{study}_crb"] = crb_table(full, levels=levels, study=str(study))
    linear = fits.get("linear")
    if linear is not None and {"low", "high"} <= set(linear.index):
        tables["table5"] = table5(linear)
        if "boucwen" in fits:
            tables["two_step"] = two_step_summary(linear, fits["boucwen"])
    return tables


def write_table(table: pd.DataFrame, folder: Path, name: str, note: str = "") -> str:
    """Write ``name.csv`` and ``name.md`` into ``folder``; return the Markdown."""
    folder.mkdir(parents=True, exist_ok=True)
    table.to_csv(folder / f"{name}.csv")
    md = f"### {name}\n\n{note}\n\n" if note else f"### {name}\n\n"
    md += table.to_markdown(floatfmt=".4g") + "\n"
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


def fit_names(ds: xr.Dataset) -> np.ndarray:
    """The fit each run belongs to: the store's ``fit`` coordinate (never parsed from the run key,
    since fit and experiment names may hold ``/``)."""
    return np.asarray(ds["fit"].values).astype(str)


def output_variances(ds: xr.Dataset) -> dict[str, float]:
    """Variance of each stored experiment's measured output, over its own length."""
    out = {}
    for e in ds.experiment.values:
        y = ds.data_output.sel(experiment=e).values
        n = int(ds.data_n_samples.sel(experiment=e)) if "data_n_samples" in ds else y.size
        out[str(e)] = float(np.var(y[:n]))
    return out


def fits_table(ds: xr.Dataset, study: str, variances: dict[str, float] | None = None) -> pd.DataFrame:
    """Per fit of a ``fits`` study, the lowest-cost run over seeds: its parameters, its eq. 8 MSE and
    fit 100 (1 - NRMSE) on every experiment (own and cross), the RMS error in output units when the
    output variances are given (RMSE = sqrt(MSE / 100 var(y)), eq. 8 inverted), and the spread of the
    parameters and of the MSEs across seeds."""
    sub = ds.isel(run=(ds.study == study).values)
    fits = fit_names(sub)
    labels = [str(e) for e in ds["experiment"].values]
    rows = []
    for fit in dict.fromkeys(fits):
        at = np.flatnonzero(fits == fit)
        cost = sub.best_cost.values[at]
        i = at[int(np.argmin(cost))]
        names = [
            str(p) for p, v in zip(sub.param.values, sub.best_params.values[i], strict=True) if np.isfinite(v)
        ]
        row = {
            "fit": fit,
            "fitted_on": str(sub.fitted_on.values[i]),
            "model": str(sub.model.values[i]),
            "seeds": len(at),
            "best_cost": float(sub.best_cost.values[i]),
        }
        row.update({p: float(sub.best_params.sel(param=p).values[i]) for p in names})
        row.update({f"mse_{e}": float(v) for e, v in zip(labels, sub.mse.values[i], strict=True)})
        row.update({f"fit%_{e}": float(v) for e, v in zip(labels, sub.fit_percent.values[i], strict=True)})
        if "rmse" in sub:  # stored by the run over the scored samples (steady state, score window)
            row.update({f"rmse_{e}": float(v) for e, v in zip(labels, sub.rmse.values[i], strict=True)})
        elif variances:
            row.update(
                {
                    f"rmse_{e}": float(np.sqrt(v / 100 * variances[e]))
                    for e, v in zip(labels, sub.mse.values[i], strict=True)
                }
            )
        if len(at) > 1:
            row.update(
                {f"std_{p}": float(sub.best_params.sel(param=p).values[at].std(ddof=1)) for p in names}
            )
            row.update(
                {
                    f"std_mse_{e}": float(v)
                    for e, v in zip(labels, sub.mse.values[at].std(axis=0, ddof=1), strict=True)
                }
            )
        rows.append(row)
    return pd.DataFrame(rows).set_index("fit")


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
    return pd.DataFrame(rows).set_index("fit")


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
    return pd.DataFrame(rows).set_index("model")


#: the MSE (%) a run must reach to count as a success in the DE-settings study (issue 8)
SUCCESS_MSE = 1e-6


def de_settings_table(ds: xr.Dataset, study: str, target: float = SUCCESS_MSE) -> pd.DataFrame:
    """Per DE setting: the success rate (share of seeds whose best cost falls below ``target``), the
    evaluations to reach it (median and max over the successful seeds: population size times the
    first generation below target, the initial population counted as generation 0), and the median
    final MSE. Needs the per-generation ``best_cost`` history, so ``ds`` is the full store."""
    sub = ds.isel(run=(ds.study == study).values)
    hist = sub.best_cost.load().values
    rows = []
    for setting in dict.fromkeys(sub.de_setting.values):
        at = np.flatnonzero(sub.de_setting.values == setting)
        h = hist[at]
        below = h < target
        reached = below.any(axis=1)
        first = np.argmax(below, axis=1)
        pop = int(sub.de_pop_size.values[at[0]])
        evals = (first[reached] + 1) * pop
        rows.append(
            {
                "setting": str(setting),
                "strategy": str(sub.de_strategy.values[at[0]]),
                "F": float(sub.de_F.values[at[0]]),
                "CR": float(sub.de_CR.values[at[0]]),
                "pop_size": pop,
                "seeds": len(at),
                "success_rate": float(reached.mean()),
                "evals_to_target_median": float(np.median(evals)) if evals.size else np.nan,
                "evals_to_target_max": float(evals.max()) if evals.size else np.nan,
                "final_mse_median": float(np.median(h[:, -1])),
            }
        )
    return pd.DataFrame(rows).set_index("setting")


def polish_table(ds: xr.Dataset) -> pd.DataFrame:
    """DE alone against DE followed by the local refinement (``de.polish=true``), on the same runs.

    Each refined run holds both stages: DE's best (its cost, ``n_evals`` members, its wall time
    ``wall_time - polish_wall_time``) and the final estimate after refinement
    (:func:`pipeline.results.final_estimate`: ``n_evals + polish_n_evals`` members, ``wall_time``).
    Per group of runs (study, noise kind, NSR, stage and fit, where the store has them): the number
    of runs, the share whose final estimate is the refined one, and for each stage the median
    evaluations and wall time, and the median and best fitted MSE (eq. 8 summed over the fitted
    experiments, percent). Runs that were not refined are left out; empty when none was.
    """
    from pipeline.results import final_estimate

    cols = [c for c in ("study", "noise_kind", "nsr", "stage", "fitted_on", "experiment") if c in ds.coords]
    done = np.isfinite(np.asarray(ds["polish_status"].values, dtype=float)) if "polish_status" in ds else []
    if not np.any(done):
        return pd.DataFrame()
    sub = ds.isel(run=np.flatnonzero(done))
    fin = final_estimate(sub)
    frame = pd.DataFrame({c: sub[c].values for c in cols})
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
    # a column that is the same for every group says nothing here
    flat = [n for n in table.index.names if n is not None and table.index.get_level_values(n).nunique() == 1]
    if 0 < len(flat) < table.index.nlevels:
        table = table.droplevel(flat)
    return table
