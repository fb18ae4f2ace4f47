"""``report.md`` and its figures for one diagnosis.

:func:`write_report` reads the ``diagnosis.json`` dict and the dataset it was computed from; it
re-simulates the baseline and the refitted model (cheap) for the held-out overlay and recomputes
nothing else. Figures (PNG, in ``figures/``):

- ``residual_spectra.png``: residual power over output power per frequency band, per experiment,
  and the input-residual coherence against its null threshold;
- ``residual_amplitude_state.png``: residual MSE per amplitude bin, per displacement bin (with
  the mean residual), and by velocity sign and near/away from velocity reversals;
- ``mse_matrix.png``: train-on-row, test-on-column eq. 8 MSE;
- ``heldout_overlay.png``: the held-out experiment, measured against the baseline and the
  refitted model, and the two residuals.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from pipeline.data import records as data_records
from pipeline.data import scored_span
from pipeline.models import effects_motion, get_model

#: seconds of the held-out record shown in the overlay
WINDOW_S = 2.0


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def _held(gap: Mapping, which: str) -> str:
    """A held-out MSE of the gap table: ``diverged`` where that prediction diverges."""
    return "diverged" if which in gap.get("diverged", []) else _fmt(gap[which])


def figure_spectra(where: Mapping, path: Path) -> Path:
    """Residual-to-output ratio and input-residual coherence per band, one line per experiment."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
    for lab, fr in where["frequency"].items():
        bands = np.array(fr["bands_hz"])
        centres = np.sqrt(bands[:, 0] * bands[:, 1])
        ratio = np.array([np.nan if v is None else v for v in fr["residual_to_output"]], float)
        coh = np.array([np.nan if v is None else v for v in fr["coherence"]], float)
        axes[0].loglog(centres, ratio, "o-", label=lab)
        line = axes[1].semilogx(centres, coh, "o-", label=lab)[0]
        axes[1].axhline(fr["coherence_threshold"], color=line.get_color(), ls=":", lw=0.8)
    axes[0].set(
        xlabel="frequency (Hz)", ylabel="residual / output power (%)", title="residual spectrum ratio"
    )
    axes[1].set(xlabel="frequency (Hz)", ylabel="coherence", title="input-residual coherence (dotted: null)")
    axes[0].legend(fontsize=8)
    return _save(fig, path)


def figure_amplitude_state(where: Mapping, path: Path) -> Path:
    """Residual MSE against amplitude, displacement and velocity state, one series per experiment."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), layout="constrained")
    labels = list(where["amplitude"])
    for lab in labels:
        a = where["amplitude"][lab]
        e = np.array(a["edges"])
        axes[0].semilogy(
            0.5 * (e[:-1] + e[1:]), [np.nan if v is None else v for v in a["mse"]], "o-", label=lab
        )
        dsp = where["state"][lab]["displacement"]
        e = np.array(dsp["edges"])
        axes[1].plot(
            0.5 * (e[:-1] + e[1:]), [np.nan if v is None else v for v in dsp["mse"]], "o-", label=lab
        )
    axes[0].set(xlabel="|predicted output|", ylabel="residual MSE in bin (%)", title="against amplitude")
    axes[1].set(xlabel="model displacement", ylabel="residual MSE in bin (%)", title="against displacement")
    width = 0.8 / max(len(labels), 1)
    cats = ["v > 0", "v < 0", "near reversal", "away"]
    for j, lab in enumerate(labels):
        st = where["state"][lab]
        vals = [
            st["velocity_sign"]["positive"],
            st["velocity_sign"]["negative"],
            st["reversal"]["near"],
            st["reversal"]["away"],
        ]
        axes[2].bar(np.arange(4) + j * width, [np.nan if v is None else v for v in vals], width, label=lab)
    axes[2].set_xticks(np.arange(4) + 0.4 - width / 2, cats, fontsize=8)
    axes[2].set(ylabel="residual MSE (%)", title="against velocity state")
    axes[0].legend(fontsize=8)
    return _save(fig, path)


def figure_matrix(matrix: Mapping[str, Mapping[str, float]], path: Path) -> Path:
    """Heat map of the train/test eq. 8 matrix (log colour scale), values written in."""
    rows = list(matrix)
    cols = list(next(iter(matrix.values())))
    vals = np.array([[np.nan if matrix[r][c] is None else matrix[r][c] for c in cols] for r in rows], float)
    fig, ax = plt.subplots(figsize=(1.2 * len(cols) + 2, 0.6 * len(rows) + 1.5))
    with np.errstate(divide="ignore", invalid="ignore"):
        im = ax.imshow(np.log10(vals), cmap="viridis")
    for i in range(len(rows)):
        for j in range(len(cols)):
            ax.text(j, i, _fmt(vals[i, j], 3), ha="center", va="center", color="w", fontsize=8)
    ax.set_xticks(range(len(cols)), cols)
    ax.set_yticks(range(len(rows)), rows)
    ax.set(xlabel="tested on", ylabel="trained on", title="eq. 8 MSE (%)")
    fig.colorbar(im, ax=ax, label="log10 MSE (%)")
    return _save(fig, path)


def figure_overlay(diagnosis: Mapping, dataset: xr.Dataset, path: Path) -> Path:
    """The held-out experiment: measured, baseline and refitted predictions, and their residuals."""
    heldout = diagnosis["heldout"]
    fs = float(dataset.attrs["fs"])
    dt = 1.0 / fs
    (rec,) = data_records(dataset, heldout)
    u, y = rec.input, rec.output
    hold = diagnosis.get("settings", {}).get("hold", "zoh")
    record = effects_motion.kind_kwargs(diagnosis["nominal_model"], dataset.attrs.get("input_kind"))
    base = get_model(diagnosis["nominal_model"])
    p0 = np.array([diagnosis["baseline"]["params"][n] for n in base.param_names])
    # each model at the step it was judged at (the diagnosis raises substeps where needed)
    pred0 = base.simulate(
        p0, u, dt, hold=hold, substeps=int(diagnosis["baseline"].get("substeps", 1)), **record
    )
    pred1 = None
    if diagnosis.get("refit"):
        m1 = get_model(diagnosis["refit"]["model"])
        p1 = np.array([diagnosis["refit"]["params"][n] for n in m1.param_names])
        pred1 = m1.simulate(
            p1, u, dt, hold=hold, substeps=int(diagnosis["refit"].get("substeps", 1)), **record
        )
    # the window opens at the first scored sample (a score window after a simulated stretch)
    a, b = scored_span(rec, u.size)
    w = slice(a, min(b, a + int(WINDOW_S * fs)))
    t = np.arange(u.size)[w] * dt
    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    axes[0].plot(t, y[w], "k", lw=1.0, label="measured")
    axes[0].plot(t, pred0[w], lw=0.9, label=f"baseline ({diagnosis['nominal_model']})")
    axes[1].plot(t, (y - pred0)[w], lw=0.8, label="baseline residual")
    if pred1 is not None:
        axes[0].plot(t, pred1[w], "--", lw=0.9, label=f"refit ({diagnosis['refit']['model']})")
        axes[1].plot(t, (y - pred1)[w], lw=0.8, label="refit residual")
    unit = f" ({dataset.attrs['output_units']})" if dataset.attrs.get("output_units") else ""
    axes[0].set(ylabel=f"{dataset.attrs['output_kind']}{unit}", title=f"held-out experiment {heldout!r}")
    axes[1].set(xlabel="time (s)", ylabel=f"residual{unit}")
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    return _save(fig, path)


def write_report(
    diagnosis: Mapping, folder: str | Path, dataset: xr.Dataset, *, title: str | None = None
) -> Path:
    """Write ``report.md`` and ``figures/*.png`` for a diagnosis into ``folder``.

    Parameters
    ----------
    diagnosis : the dict :func:`pipeline.diagnose.diagnose` returned (or read back from JSON).
    folder : output folder (created if missing).
    dataset : the dataset the diagnosis was computed from.
    title : heading of the report.

    Returns
    -------
    Path of ``report.md``.
    """
    folder = Path(folder)
    figs = folder / "figures"
    where = diagnosis["where"]
    written = {
        "spectra": figure_spectra(where, figs / "residual_spectra.png"),
        "state": figure_amplitude_state(where, figs / "residual_amplitude_state.png"),
        "overlay": figure_overlay(diagnosis, dataset, figs / "heldout_overlay.png"),
    }
    if where.get("mse_matrix"):
        written["matrix"] = figure_matrix(where["mse_matrix"], figs / "mse_matrix.png")
    g = diagnosis["gap"]
    pre = diagnosis.get("preconditions", {})
    chosen = diagnosis.get("chosen_by", {})
    strength = diagnosis.get("strength", {})
    lines = [
        f"# {title or 'Sim-to-real gap diagnosis'}",
        "",
        f"Nominal model `{diagnosis['nominal_model']}`, held-out experiment `{diagnosis['heldout']}`.",
        "",
        f"**Verdict: `{diagnosis['effect']}`**"
        + (
            f" (accepted in order: {', '.join(diagnosis['effects'])})"
            if len(diagnosis.get("effects", [])) > 1
            else ""
        )
        + (
            f", strength {_fmt(strength.get('share_of_training_gap'), 3)} of the training gap "
            f"(spread over seeds {_fmt(strength.get('spread_over_seeds'), 2)})"
            if strength.get("share_of_training_gap") is not None
            else ""
        )
        + (
            f"; the best candidate, `{strength['best_candidate']}`, closes "
            f"{_fmt(strength.get('best_candidate_share'), 3)} of the training gap"
            if diagnosis["effect"] == "unknown" and strength.get("best_candidate")
            else ""
        ),
        "",
        f"What it means and what to try next: {diagnosis.get('verdict_help', '')}",
        "",
    ]
    if chosen:
        vals = chosen.get("values", {})
        lines += [
            f"How the effect was chosen ({chosen.get('on')}, experiments "
            f"{', '.join(chosen['training_experiments'])}): {chosen['criterion']}. Floor of the criterion "
            f"{_fmt(chosen.get('floor'), 3)} %, reference (`{chosen['reference']['model']}` continued with "
            f"the same budget) {_fmt(chosen['reference']['value'])} %, gap significant: "
            f"{chosen.get('significant')}, margin to beat {_fmt(chosen.get('margin'), 3)} %.",
            "",
            "| candidate | criterion (%) |",
            "|---|---|",
            *[f"| {e} | {_fmt(v) if v is not None else 'diverged'} |" for e, v in vals.items()],
            "",
        ]
    lines += [
        "The held-out experiment was used once, after every choice, to report the gap:",
        "",
        "| held-out MSE (%) | before | after | noise floor | shrink | shrink over seeds |",
        "|---|---|---|---|---|---|",
        f"| {diagnosis['heldout']} | {_held(g, 'before')} | {_held(g, 'after')} | {_fmt(g['floor'])} "
        f"| {_fmt(g['shrink'], 3)} | "
        + (", ".join(_fmt(v, 3) for v in g.get("shrink_per_seed", [])) or "-")
        + " |",
        "",
        "shrink = (before - after) / (before - floor). The floor is the white-noise level read from the "
        "high-frequency end of the spectrum (pipeline.diagnose.gap).",
        "",
        "## Which effect: score tests and refits",
        "",
        "| effect | score | p-value | criterion (%) | held-out MSE after refit (%) | status |",
        "|---|---|---|---|---|---|",
    ]
    for row in diagnosis["ranking"]:
        status = row.get("status", "refitted")
        held = (
            "diverged"
            if status == "diverged"
            else (_fmt(row["heldout_mse"]) if status == "refitted" else "-")
        )
        crit = row.get("criterion")
        crit_text = "-" if status == "not refitted" else ("diverged" if crit is None else _fmt(crit))
        lines.append(
            f"| {row['effect']} | {_fmt(row['score'], 3)} | {_fmt(row['p_value'], 3)} "
            f"| {crit_text} | {held} | {status} |"
        )
    lines += [
        "",
        "Score: share of the baseline residual a small amount of the effect explains beyond re-tuning the "
        "nominal parameters (Lagrange-multiplier test). Criterion: the training-only figure the choice was "
        "made on; `diverged`: the refit (or one of its cross-validation refits) does not integrate.",
        "",
    ]
    for i, rnd in enumerate(diagnosis.get("rounds", []), start=1):
        j = rnd["judge"]
        abl = rnd.get("ablation")
        lines.append(
            f"Round {i}: reference {_fmt(j['reference'])} %, "
            f"robust seed spread {_fmt(j['reference_spread'], 3)} %, "
            f"best `{j['best']}` at gain {_fmt(j['gain'], 3)} % against a margin of {_fmt(j['margin'], 3)} %"
            + (
                f"; ablation (same start, effect off) {_fmt(abl['criterion_best_seed'])} %, "
                f"{'refuted' if abl['refuted'] else 'reaches the gain: not credited'}"
                if abl
                else ""
            )
            + f"; accepted: `{rnd['accepted']}`."
        )
    fits = diagnosis.get("fits", {})
    if fits:
        lines += [
            "",
            "| fit | model | converged (seeds agreeing) | extensions | substeps | status |",
            "|---|---|---|---|---|---|",
        ]
        for name, f in fits.items():
            lines.append(
                f"| {name} | {f['model']} | {f['converged']} ({len(f['agreeing_seeds'])}) "
                f"| {f['extensions']} | {f['substeps']} | {f['status']} |"
            )
    if diagnosis.get("refit"):
        params = ", ".join(f"{k} = {_fmt(v)}" for k, v in diagnosis["refit"]["params"].items())
        lines += ["", f"Refitted `{diagnosis['refit']['model']}`: {params}."]
    lines += ["", "## Where the nominal model misses", ""]
    if where.get("mse_matrix"):
        cols = list(next(iter(where["mse_matrix"].values())))
        lines += ["| trained on \\ tested on | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
        for r, vals in where["mse_matrix"].items():
            lines.append(f"| {r} | " + " | ".join(_fmt(vals[c]) for c in cols) + " |")
        lines.append("")
    s = where.get("summary", {})
    lines += [
        f"- worst experiment: `{s.get('worst_experiment')}`; band with the largest residual share "
        + ("-".join(f"{f:.3g}" for f in s["worst_band_hz"]) if s.get("worst_band_hz") else "n/a")
        + " Hz",
        f"- gap grows with amplitude: {s.get('gap_grows_with_amplitude')}; near-reversal / away MSE ratio: "
        f"{_fmt(s.get('near_reversal_ratio'), 3)}",
        f"- residual not white (Ljung-Box or Sidak lag bounds, 5 %): {s.get('not_white')}; "
        f"input-correlated: {s.get('input_correlated')}",
        "",
        f"![spectra](figures/{written['spectra'].name})",
        "",
        f"![amplitude and state](figures/{written['state'].name})",
        "",
    ]
    if "matrix" in written:
        lines += [f"![MSE matrix](figures/{written['matrix'].name})", ""]
    lines += [f"![held-out overlay](figures/{written['overlay'].name})", "", "## Preconditions", ""]
    if pre:
        floors = ", ".join(f"{k}: {_fmt(v, 3)} %" for k, v in pre["noise_floor"].items())
        integ = pre["integrator"]
        ident = pre["identifiability"]
        lines += [
            f"- noise floor per experiment: {floors}",
            "- integrator: 2 substeps against 1 change the prediction by at most "
            f"{_fmt(integ['max_change'], 3)} % (eq. 8)",
            f"- identifiability: condition number of the relative sensitivity matrix "
            f"{_fmt(ident['condition_number'], 3)}; weakest direction "
            + ", ".join(f"{k} {v:+.2f}" for k, v in ident["weakest_direction"].items()),
        ]
    box = diagnosis.get("settings", {}).get("search_box")
    if box:  # pipeline.databox: from the training experiments, or the user's
        lines.append(
            "- search box of the nominal: "
            + ", ".join(
                f"{p} [{_fmt(lo, 3)}, {_fmt(hi, 3)}] ({box['source'][p]})"
                for p, (lo, hi) in box["bounds"].items()
            )
            + " (data: derived from the training experiments, pipeline/databox.py; user: set by you)"
        )
    t = diagnosis.get("timing", {})
    if t:
        lines += ["", f"Timing: {_fmt(t.get('total'), 3)} s in total, {t.get('fits')} DE fits."]
    path = folder / "report.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path
