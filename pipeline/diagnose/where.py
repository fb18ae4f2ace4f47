"""Where the nominal model misses: by experiment, frequency, amplitude, state, and residual tests.

Every map is in eq. 8 units (percent of the output variance), so the pieces of one experiment add
up to its MSE where they partition the samples (amplitude and state bins) and the frequency
shares compare like with like.

Correlation tests (Ljung & Box 1978; Box, Jenkins & Reinsel, ch. 8): a model that captures the
dynamics leaves residuals that are white and uncorrelated with the input. For ``L`` lags:

- Ljung-Box portmanteau :math:`Q = N (N + 2) \\sum_{k=1}^{L} \\hat\\rho_k^2 / (N - k)`, referred
  to :math:`\\chi^2_L`;
- each lag against the per-lag bound :math:`z_{1 - a/2} / \\sqrt{N}`, with the Sidak level
  :math:`a = 1 - (1 - \\alpha)^{1/L}` so that the family of ``L`` lags keeps the false-alarm rate
  :math:`\\alpha` (for independent lags, which white residuals give asymptotically);
- the input-residual cross-correlation at lags ``-L..L`` against the same bound with ``2L + 1``
  lags. That bound is exact when either series is white (the input here); for a coloured input and
  a coloured residual it is too narrow, and the input should be prewhitened first.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence

import numpy as np
from scipy import signal, stats

from pipeline.diagnose.gap import welch

#: lags of the residual tests
LAGS = 20
#: false-alarm rate of each test family
ALPHA = 0.05


# --------------------------------------------------------------------------------------------------
# experiment by experiment


def mse_matrix(rows: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, float]]:
    """The train-on-row, test-on-column eq. 8 matrix from ``{train: {test: mse}}`` (copied, floats)."""
    return {str(r): {str(c): float(v) for c, v in cols.items()} for r, cols in rows.items()}


# --------------------------------------------------------------------------------------------------
# frequency


def band_edges(fs: float, n: int, n_bands: int = 8) -> np.ndarray:
    """Log-spaced band edges from the lowest resolved Welch frequency to Nyquist, in Hz."""
    f, _ = welch(np.zeros(n), fs)
    lo = f[1] if f.size > 1 else fs / n
    return np.geomspace(lo, fs / 2.0, n_bands + 1)


def frequency_map(
    u: np.ndarray, y: np.ndarray, r: np.ndarray, fs: float, *, n_bands: int = 8, alpha: float = ALPHA
) -> dict[str, object]:
    """Residual against frequency for one experiment.

    Parameters
    ----------
    u, y, r : input, measured output and residual (measured minus predicted), (N,).
    fs : sampling rate in Hz.
    n_bands : number of log-spaced bands.
    alpha : level of the coherence threshold.

    Returns
    -------
    ``{"bands_hz": [[lo, hi], ...], "residual_to_output": [...], "residual_share": [...],
    "coherence": [...], "coherence_threshold", "worst_band_hz"}``: per band, the residual power over
    the output power in that band (percent), the band's share of the total residual power
    (percent, eq. 8 units: they sum to the MSE over the bands covered), and the mean magnitude-squared
    coherence of input and residual (:func:`scipy.signal.coherence`). The threshold is the
    coherence that independent white signals exceed with probability ``alpha``,
    :math:`1 - \\alpha^{1/(K-1)}` for ``K`` averaged segments (for Welch's 50 % overlap, the
    effective ``K`` is taken as the segment count times 0.7; a per-line threshold, the band mean
    is smoother so the test is conservative).
    """
    f, py = welch(y, fs)
    _, pr = welch(r, fs)
    nperseg = 2 * (f.size - 1)
    _, coh = signal.coherence(u, r, fs=fs, nperseg=nperseg)
    edges = band_edges(fs, y.size, n_bands)
    total_y = np.trapezoid(py, f)
    ratio, share, cbar, bands = [], [], [], []
    for lo, hi in itertools.pairwise(edges):
        sel = (f >= lo) & (f < hi) if hi < edges[-1] else (f >= lo) & (f <= hi)
        bands.append([float(lo), float(hi)])
        if not sel.any():
            ratio.append(None)
            share.append(0.0)
            cbar.append(None)
            continue
        ratio.append(float(100.0 * pr[sel].sum() / py[sel].sum()) if py[sel].sum() > 0 else None)
        share.append(float(100.0 * np.sum(pr[sel]) * (f[1] - f[0]) / total_y))
        cbar.append(float(np.mean(coh[sel])))
    n_seg = max(int((y.size - nperseg) // (nperseg // 2) + 1), 2)
    k_eff = max(0.7 * n_seg, 2.0)
    threshold = float(1.0 - alpha ** (1.0 / (k_eff - 1.0)))
    worst = int(np.argmax(share))
    return {
        "bands_hz": bands,
        "residual_to_output": ratio,
        "residual_share": share,
        "coherence": cbar,
        "coherence_threshold": threshold,
        "worst_band_hz": bands[worst],
    }


# --------------------------------------------------------------------------------------------------
# amplitude and state


def _binned(r: np.ndarray, key: np.ndarray, edges: np.ndarray, var: float) -> dict[str, list]:
    idx = np.clip(np.searchsorted(edges, key, side="right") - 1, 0, edges.size - 2)
    mse, share, bias, count = [], [], [], []
    for b in range(edges.size - 1):
        sel = idx == b
        n = int(sel.sum())
        count.append(n)
        if n == 0:
            mse.append(None)
            share.append(0.0)
            bias.append(None)
            continue
        mse.append(float(100.0 * np.mean(r[sel] ** 2) / var))
        share.append(float(100.0 * np.sum(r[sel] ** 2) / (r.size * var)))
        bias.append(float(np.mean(r[sel]) / np.sqrt(var)))
    return {"edges": [float(e) for e in edges], "mse": mse, "share": share, "bias": bias, "count": count}


def amplitude_map(y: np.ndarray, pred: np.ndarray, r: np.ndarray, *, n_bins: int = 5) -> dict[str, object]:
    """Residual against the predicted response amplitude ``|pred|``, in quantile bins.

    Returns ``{"edges", "mse", "share", "bias", "count"}`` per bin: the MSE within the bin (percent of
    ``var(y)``), its share of the experiment's MSE (the shares sum to the MSE), and the mean residual
    in output standard deviations. A gap that grows with amplitude points at a nonlinearity.
    """
    a = np.abs(pred)
    edges = np.quantile(a, np.linspace(0.0, 1.0, n_bins + 1))
    edges[-1] = np.inf
    out = _binned(r, a, edges, float(np.var(y)))
    out["edges"][-1] = float(np.max(a))
    return out


def state_map(
    y: np.ndarray, r: np.ndarray, x: np.ndarray, v: np.ndarray, *, n_bins: int = 6, reversal: float = 0.1
) -> dict[str, object]:
    """Residual against the model's state: velocity sign, velocity reversals, displacement bins.

    Parameters
    ----------
    y, r : measured output and residual.
    x, v : the fitted model's displacement and velocity (simulated, noise-free).
    n_bins : quantile bins of the signed displacement.
    reversal : ``|v| < reversal * rms(v)`` counts as near a velocity reversal.

    Returns
    -------
    ``{"velocity_sign": {"positive", "negative"}, "reversal": {"near", "away"},
    "displacement": binned}``, each an MSE in percent of ``var(y)`` within the samples it covers.
    Friction concentrates the gap near reversals; an asymmetric spring shows a displacement-bin
    bias; a hysteretic element splits by velocity sign.
    """
    var = float(np.var(y))

    def part(sel: np.ndarray) -> float | None:
        return float(100.0 * np.mean(r[sel] ** 2) / var) if sel.any() else None

    vr = float(np.sqrt(np.mean(v**2)))
    near = np.abs(v) < reversal * vr
    edges = np.quantile(x, np.linspace(0.0, 1.0, n_bins + 1))
    edges[-1] = np.inf
    disp = _binned(r, x, edges, var)
    disp["edges"][-1] = float(np.max(x))
    return {
        "velocity_sign": {"positive": part(v > 0), "negative": part(v <= 0)},
        "reversal": {"near": part(near), "away": part(~near), "fraction_near": float(np.mean(near))},
        "displacement": disp,
    }


# --------------------------------------------------------------------------------------------------
# correlation tests


def sidak_level(alpha: float, n_tests: int) -> float:
    """Per-test level that keeps the family-wise false-alarm rate ``alpha`` over ``n_tests``."""
    return 1.0 - (1.0 - alpha) ** (1.0 / n_tests)


def acf(r: np.ndarray, lags: int) -> np.ndarray:
    """Sample autocorrelation at lags 1..lags (biased estimator, mean removed)."""
    e = r - r.mean()
    den = float(e @ e)
    return np.array([float(e[k:] @ e[:-k]) / den for k in range(1, lags + 1)])


def ccf(u: np.ndarray, r: np.ndarray, lags: int) -> np.ndarray:
    """Cross-correlation ``corr(u[t], r[t + k])`` for ``k = -lags..lags`` (input leading for k > 0)."""
    a = (u - u.mean()) / u.std()
    b = (r - r.mean()) / r.std()
    n = a.size
    out = []
    for k in range(-lags, lags + 1):
        out.append(float(a[: n - k] @ b[k:]) / n if k >= 0 else float(a[-k:] @ b[: n + k]) / n)
    return np.array(out)


def ljung_box(r: np.ndarray, lags: int = LAGS) -> tuple[float, float]:
    """Ljung-Box ``Q`` over lags 1..lags and its chi-square p-value."""
    n = r.size
    rho = acf(r, lags)
    q = float(n * (n + 2) * np.sum(rho**2 / (n - np.arange(1, lags + 1))))
    return q, float(stats.chi2.sf(q, lags))


def correlation_tests(
    u: np.ndarray, r: np.ndarray, *, lags: int = LAGS, alpha: float = ALPHA
) -> dict[str, object]:
    """Residual whiteness and input-residual independence for one experiment.

    Returns
    -------
    ``{"ljung_box": {"Q", "p_value", "lags"}, "acf_bound", "acf_flagged_lags", "ccf_bound",
    "ccf_flagged_lags", "white", "input_uncorrelated"}``; ``white`` when neither the Ljung-Box test
    nor the Sidak-corrected lag bounds reject at ``alpha`` (each family alone has the rate
    ``alpha``; the conjunction rejects somewhat more often), ``input_uncorrelated`` when no
    cross-correlation lag exceeds its Sidak bound.
    """
    n = r.size
    q, p = ljung_box(r, lags)
    rho = acf(r, lags)
    z_acf = stats.norm.isf(sidak_level(alpha, lags) / 2.0) / np.sqrt(n)
    c = ccf(u, r, lags)
    z_ccf = stats.norm.isf(sidak_level(alpha, 2 * lags + 1) / 2.0) / np.sqrt(n)
    acf_flag = [int(k) for k in np.flatnonzero(np.abs(rho) > z_acf) + 1]
    ccf_flag = [int(k) for k in np.flatnonzero(np.abs(c) > z_ccf) - lags]
    return {
        "ljung_box": {"Q": q, "p_value": p, "lags": lags},
        "acf_bound": float(z_acf),
        "acf_flagged_lags": acf_flag,
        "ccf_bound": float(z_ccf),
        "ccf_flagged_lags": ccf_flag,
        "white": bool(p >= alpha and not acf_flag),
        "input_uncorrelated": not ccf_flag,
    }


# --------------------------------------------------------------------------------------------------
# one call for every experiment


def where_maps(
    records: Sequence[tuple[str, np.ndarray, np.ndarray]],
    predictions: Mapping[str, np.ndarray],
    model_states: Mapping[str, Mapping[str, np.ndarray]],
    fs: float,
    *,
    matrix: Mapping[str, Mapping[str, float]] | None = None,
    lags: int = LAGS,
    alpha: float = ALPHA,
) -> dict[str, object]:
    """Every residual map of every experiment, and a summary naming the worst of each.

    Parameters
    ----------
    records : ``[(label, u, y), ...]``.
    predictions : ``{label: (N,)}`` the fitted model's output.
    model_states : ``{label: {"x": (N,), "v": (N,)}}`` its displacement and velocity.
    fs : sampling rate in Hz.
    matrix : optional train/test eq. 8 matrix (:func:`mse_matrix`).
    lags, alpha : of the correlation tests.

    Returns
    -------
    ``{"mse_matrix", "frequency", "amplitude", "state", "correlation", "summary"}``, the per-experiment
    maps keyed by label.
    """
    freq, amp, state, corr, mse = {}, {}, {}, {}, {}
    for lab, u, y in records:
        pred = predictions[lab]
        r = y - pred
        mse[lab] = float(100.0 * np.mean(r**2) / np.var(y))
        freq[lab] = frequency_map(u, y, r, fs, alpha=alpha)
        amp[lab] = amplitude_map(y, pred, r)
        st = model_states[lab]
        state[lab] = state_map(y, r, st["x"], st["v"])
        corr[lab] = correlation_tests(u, r, lags=lags, alpha=alpha)
    worst = max(mse, key=mse.get)
    a = amp[worst]
    s = state[worst]
    summary = {
        "worst_experiment": worst,
        "worst_band_hz": freq[worst]["worst_band_hz"],
        "worst_amplitude_bin": int(np.argmax(a["share"])),
        "gap_grows_with_amplitude": bool(
            a["mse"][-1] is not None and a["mse"][0] is not None and a["mse"][-1] > 2.0 * a["mse"][0]
        ),
        "near_reversal_ratio": (
            s["reversal"]["near"] / s["reversal"]["away"]
            if s["reversal"]["near"] is not None and s["reversal"]["away"]
            else None
        ),
        "not_white": [lab for lab in corr if not corr[lab]["white"]],
        "input_correlated": [lab for lab in corr if not corr[lab]["input_uncorrelated"]],
    }
    return {
        "mse_matrix": mse_matrix(matrix) if matrix is not None else None,
        "mse": mse,
        "frequency": freq,
        "amplitude": amp,
        "state": state,
        "correlation": corr,
        "summary": summary,
    }
