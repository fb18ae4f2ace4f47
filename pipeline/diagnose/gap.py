"""Preconditions of a diagnosis and the gap arithmetic: noise floor, integrator step, identifiability.

Noise floor
-----------
With white measurement noise of variance :math:`\\sigma^2` on the output, no model can do better than
the eq. 8 floor :math:`100\\, \\sigma^2 / \\mathrm{var}(y)` percent (``var(y)`` of the noisy record; at
a noise-to-signal ratio ``r`` this is :math:`100 r^2 / (1 + r^2)`, DESIGN.md). The noise variance is
estimated from the high-frequency end of the spectrum, where the response of an oscillator has
rolled off: the one-sided Welch density of white noise is :math:`2 \\sigma^2 / f_s`, so

.. math:: \\hat\\sigma^2 = \\frac{f_s}{2}\\, \\mathrm{mean}_{f \\in B}\\, \\hat S(f), \\qquad
          B = [0.6, 0.95]\\, f_s / 2 ,

taken as the smaller of the estimates from the output and from the baseline residual. Both are
upper bounds: whatever signal (output) or model error (residual) reaches the band adds to them; the
residual removes the modelled response, the output avoids model errors that leak to high frequency
(a friction jump seen in acceleration), and the smaller of two upper bounds is the tighter one.
That alone assumes white noise: coloured noise makes it wrong (1/f noise has little power at the
top of the spectrum, so the floor reads too low). Given the input, the floor is instead read from
the part of the residual the input's history cannot explain (:mod:`pipeline.diagnose.explained`).

Integrator step
---------------
The baseline is re-simulated at twice the substeps; the eq. 8 difference between the two (percent)
says how much of the gap could be integration error rather than physics.

Identifiability
---------------
The sensitivity matrix of the output to the free parameters, by central differences, rows stacked
over the experiments and weighted ``1 / sqrt(N_e var(y_e))`` so that its Gram matrix is half the
Gauss-Newton Hessian of the summed eq. 8 cost (over 100), columns scaled by the parameter value
(sensitivity to a relative change). Its condition number and the weakest direction show parameters
the data cannot separate; ``(J^T J)^{-1}`` scaled by the residual variance approximates their
relative standard errors.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy import signal

from pipeline import uncertainty
from pipeline.diagnose.explained import ALPHA, input_correlation, min_samples_for_test

#: the band (fractions of the Nyquist frequency) the noise level is read from
NOISE_BAND = (0.6, 0.95)


def welch(x: np.ndarray, fs: float, *, nperseg: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch density (Hann window, 50 % overlap); ``nperseg`` defaults to N / 8, 64 to 512."""
    n = x.size
    if nperseg is None:
        nperseg = int(np.clip(2 ** np.floor(np.log2(max(n // 8, 16))), 64, 512))
    nperseg = min(nperseg, n)
    return signal.welch(x, fs=fs, nperseg=nperseg, detrend="constant")


def noise_variance(x: np.ndarray, fs: float, *, band: tuple[float, float] = NOISE_BAND) -> float:
    """White-noise variance read from the mean density of ``x`` in ``band`` (fractions of Nyquist)."""
    f, p = welch(np.asarray(x, float), fs)
    nyq = fs / 2.0
    sel = (f >= band[0] * nyq) & (f <= band[1] * nyq)
    if not sel.any():
        raise ValueError(f"no spectral line in the noise band {band} of Nyquist; the record is too short")
    return float(np.mean(p[sel]) * fs / 2.0)


def noise_floor(
    output: np.ndarray,
    residual: np.ndarray | None,
    fs: float,
    *,
    band: tuple[float, float] = NOISE_BAND,
    input: np.ndarray | None = None,
) -> dict[str, float]:
    """Noise floor of one experiment in eq. 8 units.

    Parameters
    ----------
    output : (N,) measured output.
    residual : (N,) measured minus predicted by a fitted model, or None.
    fs : sampling rate in Hz.
    band : the high-frequency band, fractions of the Nyquist frequency.
    input : (N,) the experiment's input. With it (and a residual), the floor holds under coloured
        noise (:mod:`pipeline.diagnose.explained`): a residual the input's history does not explain
        (GLS F test, ``p >= ALPHA``) is all noise, ``floor = 100 var(residual) / var(output)``;
        one it explains has the smaller of the spectral estimate and the variance the input leaves
        unexplained out of sample. Without it, or on a record shorter than
        :func:`~pipeline.diagnose.explained.min_samples_for_test`, the spectral estimate alone
        (white noise assumed).

    Returns
    -------
    ``{"sigma2", "floor", "from_output", "from_residual"}``: the noise variance estimate, the
    floor ``100 sigma2 / var(output)`` percent, and each spectral estimate as a floor; with
    ``input``, also ``"input_correlated"``, ``"p_value"``, ``"explained_share"`` and
    ``"from_unexplained"`` (the cross-validated unexplained variance as a floor).
    """
    y = np.asarray(output, float)
    var = float(np.var(y))
    s_out = noise_variance(y, fs, band=band)
    s_res = noise_variance(residual, fs, band=band) if residual is not None else np.inf
    sigma2 = min(s_out, s_res)
    out: dict[str, float] = {
        "from_output": 100.0 * s_out / var,
        "from_residual": 100.0 * s_res / var if np.isfinite(s_res) else None,
    }
    if (
        input is not None
        and residual is not None
        and np.size(y) >= min_samples_for_test()
        and np.all(np.isfinite(residual))
    ):
        e = np.asarray(residual, float)
        test = input_correlation(input, y - e, e, fs)
        correlated = test["p_value"] < ALPHA
        sigma2 = min(sigma2, test["unexplained_variance"]) if correlated else float(np.mean(e**2))
        out |= {
            "input_correlated": bool(correlated),
            "p_value": test["p_value"],
            "explained_share": test["explained_share"],
            "from_unexplained": 100.0 * test["unexplained_variance"] / var,
        }
    return {"sigma2": sigma2, "floor": 100.0 * sigma2 / var, **out}


def combined_floor(estimates: Sequence[Mapping]) -> float:
    """One experiment's floor from the :func:`noise_floor` of several models' residuals on it.

    Each is an upper bound of the noise, but of two kinds. A residual the input does not explain
    (``input_correlated`` False) is measured noise, of any colour. One it explains leaves the
    spectral estimate in play, which bounds the noise only if the noise is white: under AR(1) or
    1/f noise it reads 3-13 times too low (measured on tuning seeds of the blind study), and a floor
    that low keeps a model that is right from ever reaching it. So the floor is the smallest of the
    measured-noise estimates where there is one, else the smallest of all.
    """
    if not estimates:
        raise ValueError("no noise floor estimate to combine")
    measured = [e["floor"] for e in estimates if e.get("input_correlated") is False]
    return min(measured) if measured else min(e["floor"] for e in estimates)


def integrator_check(
    simulate, params: np.ndarray, records: Sequence[tuple[str, np.ndarray, np.ndarray]], dt: float
) -> dict[str, object]:
    """How much the baseline changes at twice the substeps.

    Parameters
    ----------
    simulate : ``simulate(params, u, dt, *, substeps)`` of the model.
    params : the fitted vector.
    records : ``[(label, u, y), ...]``.
    dt : sample interval.

    Returns
    -------
    ``{"substeps": [1, 2], "change": {label: eq. 8 percent between the two predictions},
    "mse_change": {label: change of the MSE against the data}, "max_change"}``.
    """
    change, mse_change = {}, {}
    for lab, u, y in records:
        p1 = simulate(params, u, dt, substeps=1)
        p2 = simulate(params, u, dt, substeps=2)
        change[lab] = float(100.0 * np.mean((p1 - p2) ** 2) / np.var(p2))
        var = np.var(y)
        mse_change[lab] = float(100.0 * (np.mean((y - p2) ** 2) - np.mean((y - p1) ** 2)) / var)
    return {
        "substeps": [1, 2],
        "change": change,
        "mse_change": mse_change,
        "max_change": max(change.values()),
    }


def sensitivity_matrix(
    simulate,
    params: np.ndarray,
    free: np.ndarray,
    records: Sequence[tuple[str, np.ndarray, np.ndarray]],
    dt: float,
    *,
    relative: bool = True,
    substeps: int = 1,
    hold: str | None = None,
    steps: Sequence[float] | None = None,
) -> np.ndarray:
    """Weighted output sensitivities ``(sum N_e, n_free)`` of the free parameters, stacked over
    the experiments.

    Row block ``e`` is :func:`pipeline.uncertainty.sensitivity_matrix` (the package's one
    finite-difference sensitivity) on experiment ``e`` times ``1 / sqrt(N_e var(y_e))``, so that
    the Gram matrix is half the Gauss-Newton Hessian of the summed eq. 8 cost over 100; with
    ``relative`` each column is scaled by its parameter's value (``d y / d ln p``; 1 for a
    parameter at zero). ``steps``: absolute finite-difference steps instead of the relative rule.
    """
    params = np.asarray(params, float)
    idx = np.flatnonzero(np.asarray(free, bool))
    scale = np.where(params[idx] != 0, np.abs(params[idx]), 1.0) if relative else np.ones(idx.size)
    blocks = []
    for _, u, y in records:
        s = uncertainty.sensitivity_matrix(
            simulate, params, u, dt, substeps=substeps, free=idx, hold=hold, steps=steps
        )
        blocks.append(s * scale[None, :] / np.sqrt(y.size * np.var(y)))
    return np.vstack(blocks)


def identifiability(
    simulate,
    params: np.ndarray,
    names: Sequence[str],
    free: np.ndarray,
    records: Sequence[tuple[str, np.ndarray, np.ndarray]],
    dt: float,
    *,
    residual_mse: float | None = None,
) -> dict[str, object]:
    """Condition number and weakest direction of the sensitivity matrix of the free parameters.

    Parameters
    ----------
    simulate, params, free, records, dt : as :func:`sensitivity_matrix`.
    names : all parameter names (the free ones are reported).
    residual_mse : summed eq. 8 cost of the fit (percent); when given, approximate relative standard
        errors ``sqrt(diag((J^T J)^-1) s^2)`` with ``s^2 = cost / 100 / (N - P)`` are reported.

    Returns
    -------
    ``{"condition_number", "singular_values", "weakest_direction": {name: weight},
    "relative_std": {name: value} (when residual_mse is given), "identifiable": cond < 1e6}``.
    """
    J = sensitivity_matrix(simulate, params, free, records, dt)
    free_names = [n for n, f in zip(names, np.asarray(free, bool), strict=True) if f]
    _, s, vt = np.linalg.svd(J, full_matrices=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    out: dict[str, object] = {
        "condition_number": cond,
        "singular_values": [float(v) for v in s],
        "weakest_direction": {n: float(w) for n, w in zip(free_names, vt[-1], strict=True)},
        "identifiable": bool(cond < 1e6),
    }
    if residual_mse is not None and s[-1] > 0:
        n_rows = J.shape[0]
        # J rows carry 1/sqrt(N var): the residual variance in the same units is cost/100/(N - P)
        s2 = residual_mse / 100.0 / max(n_rows - J.shape[1], 1)
        cov = (vt.T / s**2) @ vt * s2
        out["relative_std"] = {n: float(np.sqrt(c)) for n, c in zip(free_names, np.diag(cov), strict=True)}
    return out


def shrink(before: float, after: float, floor: float) -> float | None:
    """``(before - after) / (before - floor)``: the share of the gap above the noise floor closed.

    ``None`` when there is no gap above the floor to close (``before <= floor``).
    """
    gap = before - floor
    if not (np.isfinite(gap) and gap > 0) or not np.isfinite(after):
        return None
    return float((before - after) / gap)
