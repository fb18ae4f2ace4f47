"""The part of a residual the input can explain: a noise floor that holds under coloured noise.

A residual ``e = y - y_hat`` holds measurement noise (independent of the input, white or not) and model
error (a function of the input's history). Model error is caught by regressing ``e`` on a generic
basis :math:`\\Phi` built from the input ``u`` and the prediction ``y_hat`` (both functions of the
input alone):

- lags :math:`0 \\ldots L-1` of ``u`` and of ``y_hat`` (linear dynamics the model lacks: a second
  mode, a delay, a wrong stiffness or mass);
- at lags 0, 1, 2, odd and even memoryless nonlinearities of ``u``, ``y_hat`` and its rate
  :math:`\\dot{\\hat y}`: :math:`s^2`, :math:`s^3`, :math:`s|s|` and :math:`\\tanh(3 s / \\sigma_s)`
  (stiffness and damping polynomials, friction-like saturations).

Every column is standardised. Two figures come from the regression:

Input correlation test
    Ordinary least squares is invalid under coloured noise (its F statistic assumes white
    errors), so the test is generalised least squares (Cochrane-Orcutt): an AR(:math:`p`) model
    of the OLS residual, by Yule-Walker, whitens both ``e`` and :math:`\\Phi`; the F test of all
    columns against the intercept is run on the whitened data,

    .. math:: F = \\frac{(RSS_0 - RSS_1) / P}{RSS_1 / (N - p - P - 1)} .

Unexplained variance
    Two-fold cross-validation over the record's contiguous halves (fit on one, predict the other):
    :math:`\\sigma^2_u = \\mathrm{mean}((e - \\Phi \\hat\\beta_{\\text{other half}})^2)`, the variance
    the basis cannot predict out of sample. Noise of any colour that is independent of the input
    stays in it; model error the basis captures leaves it.

A residual that fails the test (``p >= alpha``) is noise as far as the data can tell: its whole
variance is the floor. One that passes holds model error; its floor is the smaller of the spectral
estimate (:func:`pipeline.diagnose.gap.noise_variance`) and :math:`\\sigma^2_u`.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg, stats

#: input and prediction lags of the linear part of the basis
LAGS = 10
#: lags of the memoryless nonlinear columns
NONLINEAR_LAGS = 3
#: order of the autoregressive noise model that whitens the regression
AR_ORDER = 10
#: significance level of the input correlation test: strict, since each experiment of a diagnosis is
#: tested and one false alarm on a correct model turns its `none` into a gap (an effect whose
#: residual the input explains gives p < 1e-6 on records of a few hundred samples)
ALPHA = 1e-3


def _lagged(x: np.ndarray, lags: int) -> np.ndarray:
    """``(N, lags)``: ``x`` delayed by 0 .. lags-1 samples (zeros before the record starts)."""
    out = np.zeros((x.size, lags))
    for j in range(lags):
        out[j:, j] = x[: x.size - j]
    return out


def _standardised(x: np.ndarray) -> np.ndarray | None:
    s = float(np.std(x))
    return None if not s > 0 else (x - np.mean(x)) / s


def basis(u: np.ndarray, y_hat: np.ndarray, fs: float) -> np.ndarray:
    """The regressors ``(N, P)`` of the residual: lags of ``u`` and ``y_hat``, and memoryless
    nonlinearities of ``u``, ``y_hat`` and ``d y_hat / dt`` at a few lags (module docstring).
    Constant signals contribute no column."""
    cols = []
    rate = np.gradient(y_hat) * fs
    for s in (u, y_hat):
        z = _standardised(np.asarray(s, float))
        if z is not None:
            cols.append(_lagged(z, LAGS))
    for s in (u, y_hat, rate):
        z = _standardised(np.asarray(s, float))
        if z is None:
            continue
        for f in (z**2, z**3, z * np.abs(z), np.tanh(3.0 * z)):
            g = _standardised(f)
            if g is not None:
                cols.append(_lagged(g, NONLINEAR_LAGS))
    if not cols:
        return np.zeros((np.size(u), 0))
    return np.hstack(cols)


def min_samples_for_test() -> int:
    """The shortest record :func:`input_correlation` tests: four samples per estimated coefficient
    (the full basis, the AR model and the intercept)."""
    n_cols = 2 * LAGS + 3 * 4 * NONLINEAR_LAGS
    return 4 * (n_cols + AR_ORDER + 2)


def _ols(X: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Least-squares coefficients of ``e`` on ``[1, X]`` (rank-deficient columns handled by lstsq)."""
    A = np.column_stack([np.ones(e.size), X])
    return linalg.lstsq(A, e, lapack_driver="gelsy")[0]


def _predict(X: np.ndarray, beta: np.ndarray) -> np.ndarray:
    return beta[0] + X @ beta[1:]


def _ar_whitener(r: np.ndarray, order: int) -> np.ndarray:
    """The AR(``order``) prediction-error filter ``[1, -a_1, ..., -a_p]`` of ``r`` (Yule-Walker)."""
    r = r - np.mean(r)
    n = r.size
    acf = np.array([np.dot(r[: n - k], r[k:]) / n for k in range(order + 1)])
    if not acf[0] > 0:
        return np.array([1.0])
    a = linalg.solve_toeplitz(acf[:order], acf[1 : order + 1])
    return np.concatenate([[1.0], -a])


def input_correlation(u: np.ndarray, y_hat: np.ndarray, residual: np.ndarray, fs: float) -> dict[str, float]:
    """Is ``residual`` a function of the input's history, under noise of unknown colour?

    Parameters
    ----------
    u : (N,) the input.
    y_hat : (N,) the model's prediction (a function of the input).
    residual : (N,) measured minus predicted.
    fs : sampling rate in Hz.

    Returns
    -------
    ``{"p_value", "F", "explained_share", "unexplained_variance", "n_regressors", "ar_order"}``:
    the GLS F test (module docstring), the share of ``var(residual)`` the basis predicts out of
    sample (two-fold, clipped at 0) and the variance it leaves (:math:`\\sigma^2_u`).
    """
    e = np.asarray(residual, float)
    n = e.size
    X = basis(np.asarray(u, float), np.asarray(y_hat, float), fs)
    P = X.shape[1]
    order = AR_ORDER
    if n < min_samples_for_test():
        raise ValueError(
            f"an experiment of {n} samples is too short to test its residual against the input "
            f"(needs at least {min_samples_for_test()})"
        )
    if not np.var(e) > 0:
        raise ValueError("the residual is constant: there is nothing to test")
    # GLS by one Cochrane-Orcutt step: whiten with the AR model of the OLS residual
    ols_res = e - _predict(X, _ols(X, e))
    w = _ar_whitener(ols_res, order)
    ew = np.convolve(e, w)[order:n]
    Xw = np.column_stack([np.convolve(X[:, j], w)[order:n] for j in range(P)]) if P else X[order:]
    ones = np.convolve(np.ones(n), w)[order:n]
    A1 = np.column_stack([ones, Xw])
    rss1 = float(np.sum((ew - A1 @ linalg.lstsq(A1, ew, lapack_driver="gelsy")[0]) ** 2))
    rss0 = float(np.sum((ew - ones * (ones @ ew) / (ones @ ones)) ** 2))
    dof = ew.size - P - 1
    F = ((rss0 - rss1) / max(P, 1)) / (rss1 / dof) if rss1 > 0 else np.inf
    p_value = float(stats.f.sf(F, max(P, 1), dof)) if P else 1.0
    # out-of-sample unexplained variance over two contiguous halves
    half = n // 2
    parts = (slice(0, half), slice(half, n))
    cv_res = np.empty(n)
    for fit, test in ((parts[0], parts[1]), (parts[1], parts[0])):
        cv_res[test] = e[test] - _predict(X[test], _ols(X[fit], e[fit]))
    var_e = float(np.mean((e - np.mean(e)) ** 2))
    unexplained = min(float(np.mean(cv_res**2)), var_e)
    return {
        "p_value": p_value,
        "F": float(F),
        "explained_share": float(max(0.0, 1.0 - unexplained / var_e)),
        "unexplained_variance": unexplained,
        "n_regressors": int(P),
        "ar_order": int(order),
    }
