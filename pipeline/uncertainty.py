"""How well the data determine the parameters: sensitivities, Cramér-Rao bounds, identifiability.

Output-error model
------------------
The noise study fits :math:`\\hat y(\\theta)` (the simulated displacement for the measured force) to
:math:`y = \\hat y(\\theta_0) + e` with white Gaussian output noise :math:`e \\sim N(0, \\sigma^2 I)`.
Minimising eq. 8 is least squares (its normalisation is a constant), which is the maximum-likelihood
estimator for this noise, so the local Fisher information and the Cramér-Rao bound are

.. math::

    S_{ij} = \\frac{\\partial \\hat y_i}{\\partial \\theta_j}\\Big|_{\\theta_0}, \\qquad
    I(\\theta_0) = \\frac{S^T S}{\\sigma^2}, \\qquad
    \\operatorname{cov}(\\hat\\theta) \\succeq I^{-1} = \\sigma^2 (S^T S)^{-1},

with :math:`\\sigma = \\mathrm{NSR}/100 \\cdot \\operatorname{std}(\\hat y(\\theta_0))` (eq. 17). The
bound is local (first order in the noise): it describes an estimator that found the global
minimum, and it stops being informative when the noise is large enough for the cost surface to be
non-quadratic over the spread, or when estimates sit on the search box.

Identifiability is read from the relative sensitivity matrix :math:`S_r = S \\operatorname{diag}(\\theta)`
(:math:`\\partial \\hat y / \\partial \\ln \\theta_j`, each column the output change per 100 % change of
one parameter): its condition number, its singular values and the right singular vectors of the
smallest ones, which are the parameter combinations (in relative terms, :math:`\\sum_j v_j\\,
\\delta\\theta_j/\\theta_j`) the record hardly constrains.

Why beta is the worst-determined parameter (measured, paper system, 2500 samples, the noise study's
excitation: ``data.seed = 0``, RMS 9.92 N, 250 Hz)
-----------------------------------------------------------------------------------------------
The Cramér-Rao standard deviations at NSR 100 %, relative to each parameter, are m 2.7 %, c 3.2 %,
alpha 11.9 %, beta 84 %, A 2.8 % (all scale linearly with the NSR). Their ratios to c's, 0.84 : 1 :
3.7 : 26 : 0.87, follow the paper's Table 3 relative spreads, 1.0 : 1 : 4.0 : 37 : 0.78: the
noise-free runs of Tables 1-3 stop at some small cost J, and the set :math:`J(\\theta) \\le J` is, to
second order, the ellipsoid :math:`\\delta\\theta^T S^T S\\, \\delta\\theta \\le N \\sigma^2_y J/100`, whose
extent along each parameter is set by the same matrix :math:`(S^T S)^{-1}` as the bound.

- Beta is weakly sensitive, not mainly confounded. The RMS of the relative sensitivity columns (output
  change per 100 % change of the parameter) divided by std(x) is m 2.77, c 0.64, alpha 0.19, beta 0.047, A
  2.84. Along the profile (others at the truth) a 10 % error costs an eq. 8 MSE of 7.5 % for m, 8.8 % for A,
  0.49 % for c, 0.036 % for alpha and 0.0024 % for beta, about the best MSE of Table 2 (0.0025 %) and a
  tenth of Table 1's (0.021 %). The relative-sensitivity matrix has condition number 165 (singular values
  0.206, 0.033, 0.029, 0.0092, 0.0012) and its weakest right singular vector is nearly beta alone (beta
  0.999, alpha 0.045, A -0.012, c 0.004, m 0.002); the next is nearly alpha alone (0.995). The columns are
  far from parallel (collinearity, the condition number with unit-norm columns, 8.9); the strongest CRB
  correlation is m-A (0.86, the natural frequency :math:`\\sqrt{A/m}` is what the record fixes best), beta's
  largest are with A (0.37) and alpha (-0.31). Correlation inflates beta's bound by a factor 2.0 over the
  value with the others known (m 3.7, A 3.9, c 1.03, alpha 1.1).
- The hysteresis is far from saturation. With n = 2 the Bouc-Wen force saturates at :math:`z_u =
  (A/(\\alpha+\\beta))^{1/2}`, which is infinite for alpha + beta = 0: on loading (:math:`vz > 0`)
  :math:`\\dot z = A v` exactly, on unloading :math:`\\dot z = v (A + (\\alpha-\\beta) z^2)`, where the
  nonlinear term equals the linear one at :math:`z = \\sqrt{A/(\\alpha-\\beta)} = 47.2`. This excitation
  drives z to an RMS of 7.0 (99th percentile 20.1, maximum 30.5), so :math:`|\\beta| z^2/A` has RMS 2.1 %
  (at most 21 %): the nonlinearity is a small correction to the linear spring :math:`z \\approx A x`.
- To first order in that correction the two terms act differently. The beta term :math:`-\\beta v z^2
  \\approx -\\beta A^2 x^2 \\dot x = \\frac{d}{dt}(-\\beta A^2 x^3/3)` is nearly a total derivative: a
  conservative cubic-stiffness correction (60 % of the variance of :math:`\\int v z^2 dt` is the function
  :math:`z^3/(3A)` of the current state, against 0.2 % for alpha's :math:`\\int |v| z |z| dt`) of about
  :math:`|\\beta| A \\overline{x^2}/3 \\approx` 0.4 % of the stiffness on average, which only detunes the
  resonance slightly, and partly the way a change of A or m would (raw sensitivity correlation of beta with
  A -0.83). The alpha term :math:`-\\alpha |v| z |z|` has the same instantaneous size (both RMS 15.1 N/s
  against 570 N/s for :math:`A v`) but is dissipative: it is hysteretic damping added to a lightly damped
  system (viscous damping ratio :math:`c/(2\\sqrt{Am}) = 0.12`), whose response near resonance is sensitive
  to damping, hence alpha's four times larger sensitivity.

So beta is the worst-determined parameter because, at this excitation level, the record carries
little information about it; its relative sensitivity grows about as the square of the amplitude
of z. Scaling the same force record by 0.5, 1, 2 and 3 gives beta's relative sensitivity / std(x)
0.0125, 0.047, 0.24, 0.31, its Cramér-Rao relative std at NSR 100 % 288 %, 84 %, 31 %, 20 %
(alpha 38 %, 12 %, 8.4 %, 9.2 %; m, c, A stay at 2.7-4.2 %) and the condition number 538, 165, 93,
55.

These numbers come from :func:`sensitivity_matrix`, :func:`identifiability`, :func:`cost_profile`
and :func:`boucwen_states` applied to the store's ``input`` record at the reference parameters.

Extended Table 4 measured on a 160-run noise store (``+sweep=noise``, default DE, 20 seeds)
--------------------------------------------------------------------------------------------
Computed by :func:`crb_table` at the reference parameters, sigma = NSR/100 * std(clean). ``ratio``
is spread (std, ddof=1, 20 seeds) over the bound; ``robust`` uses 1.4826 MAD instead of the std.

=====  =========  ===========  ===========  ===========  ===========  ===========
NSR    quantity   m            c            alpha        beta         A
=====  =========  ===========  ===========  ===========  ===========  ===========
1 %    crb_std    2.70e-4      6.42e-3      1.79e-3      1.26e-2      1.86
1 %    spread     1.14e-3      7.07e-2      3.29e-2      0.599        31.5
1 %    ratio      4.2          11.0         18.4         47.5         16.9
1 %    robust     1.27         0.85         0.76         1.27         0.96
10 %   crb_std    2.70e-3      6.42e-2      1.79e-2      0.126        18.6
10 %   spread     3.68e-3      6.20e-2      6.65e-2      0.224        18.1
10 %   ratio      1.36         0.97         3.71         1.77         0.97
10 %   robust     0.72         0.49         1.34         1.03         0.82
100 %  crb_std    2.70e-2      0.642        0.179        1.26         186
100 %  spread     3.25e-2      0.719        0.181        1.38         200
100 %  ratio      1.20         1.12         1.01         1.10         1.08
100 %  robust     1.55         1.10         1.11         1.62         1.19
=====  =========  ===========  ===========  ===========  ===========  ===========

The robust ratios near 1 at 1 % and 10 % say that the runs that converged scatter as the bound
predicts (least squares is efficient here); the plain ratios of 4-48 at 1 % come from three of the
20 default-DE runs that stopped short of the minimum after 200 generations (best MSE 0.187 %,
0.0125 % and 0.0115 % against 0.0096-0.0103 % for the others; beta -4.18, -1.78 and -1.70).
At 100 % the ratio near 1 is partly luck of the box: the bound for beta (84 % relative) spans the
whole search range and 7 of the 20 estimates sit on its upper edge (-0.15), so the linearised
bound no longer describes beta there.
"""

from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd
import xarray as xr
from scipy import stats

from pipeline.models import get_model
from pipeline.models.base import Model
from pipeline.results import final_estimate

#: the relative finite-difference step (see :func:`sensitivity_matrix`)
REL_STEP = 1e-6


def _as_model(model: Model | str) -> Model:
    return get_model(model) if isinstance(model, str) else model


def _free_indices(free: np.ndarray | Sequence | None, n_params: int) -> np.ndarray:
    """Column indices from ``None`` (all), a boolean mask or integer indices."""
    if free is None:
        return np.arange(n_params)
    arr = np.asarray(free)
    if arr.dtype == bool:
        if arr.shape != (n_params,):
            raise ValueError(f"a boolean free mask needs {n_params} entries; got shape {arr.shape}")
        return np.flatnonzero(arr)
    idx = arr.astype(int).reshape(-1)
    if np.any((idx < 0) | (idx >= n_params)) or np.unique(idx).size != idx.size:
        raise ValueError(f"free indices must be distinct and in [0, {n_params}); got {idx.tolist()}")
    return idx


def sensitivity_matrix(
    model: Model | str | Callable[..., np.ndarray],
    params: np.ndarray,
    u: np.ndarray,
    dt: float,
    *,
    substeps: int = 1,
    rel_step: float = REL_STEP,
    free: np.ndarray | Sequence | None = None,
    steps: np.ndarray | Sequence[float] | None = None,
    hold: str | None = None,
) -> np.ndarray:
    """Output sensitivities :math:`S_{ij} = \\partial \\hat y_i / \\partial \\theta_j` by central differences.

    .. math:: S_{:,j} \\approx \\frac{\\hat y(\\theta + h_j e_j) - \\hat y(\\theta - h_j e_j)}{2 h_j},
              \\qquad h_j = \\epsilon_{rel} |\\theta_j| \\; (\\epsilon_{rel} \\text{ if } \\theta_j = 0).

    The step is relative because the parameters span four decades (``m`` = 1, ``A`` = 6680): one
    absolute step would be pure round-off for ``A`` or pure truncation for ``m``. The central
    difference error is about :math:`h^2 |\\hat y'''|/6 + \\epsilon_{mach} |\\hat y| / h`, minimal near
    :math:`h \\sim \\epsilon_{mach}^{1/3} \\approx 6 \\cdot 10^{-6}` in relative terms; ``1e-6`` keeps
    the truncation part near 1e-12 and the round-off part near 1e-10 of the output scale, and
    ``tests/test_uncertainty.py`` checks that steps of 1e-6 and 1e-4 and a Richardson extrapolation
    agree. Finite differences are sound here because the simulators are fixed-step RK4: the output
    is a smooth function of the parameters (an adaptive solver's step control would make it jump).
    The Bouc-Wen ``|v|`` and ``|z|`` make it only piecewise smooth, but a kink falls inside a
    :math:`2h` interval with negligible probability and changes the derivative negligibly when it does.
    Measured at the paper's system (2500 samples): relative steps 1e-7 to 3e-5 agree to 2e-7
    (column norms), whereas from 5e-5 the m and A columns are off by 2e-4 (7e-4 at 1e-4, 2 % at
    1e-3): there the interval reaches the kinks, which smoothing ``|v|`` removes. Larger steps,
    and Richardson extrapolation, are therefore only sound for smooth models.

    All :math:`2P` perturbed vectors are simulated in one population call. This is the one
    finite-difference sensitivity of the package: the diagnosis's identifiability check and its
    score tests (:mod:`pipeline.diagnose.gap`, :mod:`pipeline.diagnose.which`) call it too.

    Parameters
    ----------
    model : a :class:`~pipeline.models.base.Model`, its registry name, or a population simulator
        ``simulate(params, u, dt, *, substeps)`` (``hold`` passed on when given).
    params : (P,) point of the derivative, in ``model.param_names`` order.
    u : (N,) input record.
    dt, substeps : sampling interval and RK4 steps per sample, as the fit used.
    rel_step : relative step :math:`\\epsilon_{rel}`.
    free : which parameters to differentiate (boolean mask or indices); all when ``None``.
    steps : absolute steps :math:`h_j`, one per differentiated parameter, instead of the relative
        rule (for a derivative at zero of a parameter whose scale the caller knows, such as an
        effect's switch).
    hold : input hold (``"zoh"`` or ``"linear"``) passed to the simulator; its default when None.

    Returns
    -------
    (N, P_free) sensitivity matrix, columns in the order of ``free``.
    """
    theta = np.asarray(params, dtype=float).reshape(-1)
    if isinstance(model, Model | str):
        model = _as_model(model)
        if theta.size != model.n_params:
            raise ValueError(
                f"params must have {model.n_params} entries {model.param_names}; got {theta.size}"
            )
        simulate = model.simulate
    else:
        simulate = model
    if not rel_step > 0:
        raise ValueError(f"rel_step must be positive; got {rel_step}")
    cols = _free_indices(free, theta.size)
    if steps is None:
        h = rel_step * np.where(theta[cols] != 0, np.abs(theta[cols]), 1.0)
    else:
        h = np.asarray(steps, dtype=float).reshape(-1)
        if h.shape != cols.shape or not np.all(h > 0):
            raise ValueError(f"steps must be {cols.size} positive values; got {h.tolist()}")
    pop = np.repeat(theta[None], 2 * cols.size, axis=0)
    rows = np.arange(cols.size)
    pop[2 * rows, cols] += h
    pop[2 * rows + 1, cols] -= h
    # divide by the step actually taken: theta +- h is rounded to the float grid
    h_taken = (pop[2 * rows, cols] - pop[2 * rows + 1, cols]) / 2.0
    kw = {} if hold is None else {"hold": hold}
    y = simulate(pop, u, dt, substeps=substeps, **kw)
    if not np.all(np.isfinite(y)):
        raise ValueError("the simulation diverges next to params; no sensitivity there")
    return ((y[0::2] - y[1::2]) / (2.0 * h_taken[:, None])).T


def fisher_information(S: np.ndarray, sigma: float) -> np.ndarray:
    """Fisher information :math:`S^T S / \\sigma^2` of white Gaussian output noise of std ``sigma``."""
    S = np.asarray(S, dtype=float)
    return S.T @ S / sigma**2


def crb_from_sensitivity(S: np.ndarray, sigma: float) -> np.ndarray:
    """Cramér-Rao covariance bound :math:`\\sigma^2 (S^T S)^{-1}` from a sensitivity matrix.

    Computed from the SVD of the column-normalised matrix :math:`S D^{-1} = U \\Sigma V^T`
    (:math:`D` the column norms) as :math:`\\sigma^2 D^{-1} V \\Sigma^{-2} V^T D^{-1}`: forming and
    inverting :math:`S^T S` directly would square a condition number that is already large for
    parameters of such different scales.

    Parameters
    ----------
    S : (N, P) sensitivities.
    sigma : output noise standard deviation.

    Returns
    -------
    (P, P) covariance bound; entries blow up when ``S`` is (nearly) rank deficient, see
    :func:`identifiability`.
    """
    S = np.asarray(S, dtype=float)
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be positive and finite; got {sigma}")
    norms = np.linalg.norm(S, axis=0)
    if np.any(norms == 0):
        raise ValueError(f"parameters {np.flatnonzero(norms == 0).tolist()} do not affect the output")
    _, s, vt = np.linalg.svd(S / norms, full_matrices=False)
    with np.errstate(divide="ignore", over="ignore"):
        inner = (vt.T / s**2) @ vt
    return sigma**2 * inner / np.outer(norms, norms)


def cramer_rao(
    model: Model | str,
    params: np.ndarray,
    u: np.ndarray,
    dt: float,
    sigma: float,
    *,
    substeps: int = 1,
    free: np.ndarray | Sequence | None = None,
    rel_step: float = REL_STEP,
) -> np.ndarray:
    """Cramér-Rao covariance bound of output-error estimation at ``params``.

    .. math:: \\operatorname{cov}(\\hat\\theta) \\succeq \\sigma^2 (S^T S)^{-1},
              \\qquad S = \\partial \\hat y / \\partial \\theta ,

    for the measured output :math:`y = \\hat y(\\theta) + e`, :math:`e` white Gaussian of std
    ``sigma``, the input known exactly and zero initial conditions (the paper's set-up).

    Parameters
    ----------
    model, params, u, dt, substeps, free, rel_step : as in :func:`sensitivity_matrix`.
    sigma : output noise standard deviation (``NSR/100 * std(clean output)``).

    Returns
    -------
    (P_free, P_free) covariance bound. :func:`crb_std` gives the standard deviations.
    """
    S = sensitivity_matrix(model, params, u, dt, substeps=substeps, rel_step=rel_step, free=free)
    return crb_from_sensitivity(S, sigma)


def crb_std(cov: np.ndarray) -> np.ndarray:
    """Standard deviations :math:`\\sqrt{\\operatorname{diag}(C)}` of a covariance bound."""
    return np.sqrt(np.diag(np.asarray(cov, dtype=float)))


def cramer_rao_std(
    model: Model | str,
    params: np.ndarray,
    u: np.ndarray,
    dt: float,
    sigma: float,
    *,
    substeps: int = 1,
    free: np.ndarray | Sequence | None = None,
) -> np.ndarray:
    """Cramér-Rao standard deviations, ``crb_std(cramer_rao(...))``."""
    return crb_std(cramer_rao(model, params, u, dt, sigma, substeps=substeps, free=free))


def identifiability(
    S: np.ndarray,
    *,
    params: np.ndarray | None = None,
    names: Sequence[str] | None = None,
    n_weak: int = 2,
) -> dict:
    """Identifiability diagnostics of a sensitivity matrix.

    With ``params`` the columns are scaled to relative sensitivities :math:`S_r = S
    \\operatorname{diag}(\\theta)` (output change per 100 % parameter change, unit-free in the
    parameters); without, each column is scaled to unit norm. With :math:`S_r = U \\Sigma V^T`:

    - ``condition_number`` :math:`\\sigma_{max}/\\sigma_{min}` of the scaled matrix; around
      :math:`1/\\sqrt{\\epsilon_{mach}} \\approx 10^8` and beyond the parameters are not identifiable
      from this record (finite-difference noise alone reaches that level);
    - ``collinearity``: the condition number after normalising every column to unit length, which
      measures only how nearly parallel the columns are (it ignores how strongly each parameter
      acts) and is invariant to any per-parameter scaling;
    - ``singular_values`` (descending) and ``weak``: for the ``n_weak`` smallest, the right
      singular vector as ``{name: component}``; a change of the parameters along it changes the
      output least (:math:`\\|S_r v\\| = \\sigma`), so it names the poorly determined combination;
    - ``correlation``: the correlation matrix of the Cramér-Rao covariance
      :math:`(S^T S)^{-1}` (independent of the noise level and the scaling);
    - ``column_rms``: RMS over time of each scaled column (with ``params``: the output change per
      100 % change of that parameter, in output units).

    Parameters
    ----------
    S : (N, P) sensitivity matrix.
    params : (P,) the point ``S`` was computed at, for the relative scaling.
    names : parameter names (default ``p0, p1, ...``).
    n_weak : how many of the weakest directions to report.

    Returns
    -------
    dict with keys ``condition_number``, ``collinearity``, ``singular_values``, ``weak``,
    ``correlation`` (a DataFrame), ``column_rms`` (a Series), ``names``.
    """
    S = np.asarray(S, dtype=float)
    if S.ndim != 2:
        raise ValueError(f"S must be 2-D (N, P); got shape {S.shape}")
    n_params = S.shape[1]
    names = list(names) if names is not None else [f"p{j}" for j in range(n_params)]
    if len(names) != n_params:
        raise ValueError(f"{len(names)} names for {n_params} columns")
    norms = np.linalg.norm(S, axis=0)
    if params is not None:
        theta = np.asarray(params, dtype=float).reshape(-1)
        if theta.size != n_params:
            raise ValueError(f"params has {theta.size} entries for {n_params} columns")
        scaled = S * theta
    else:
        scaled = S / np.where(norms > 0, norms, 1.0)
    _, s, vt = np.linalg.svd(scaled, full_matrices=False)
    s_unit = np.linalg.svd(S / np.where(norms > 0, norms, 1.0), compute_uv=False)
    with np.errstate(divide="ignore"):
        cond = float(s[0] / s[-1]) if s[-1] > 0 else np.inf
        collinearity = float(s_unit[0] / s_unit[-1]) if s_unit[-1] > 0 else np.inf
    weak = []
    for k in range(1, min(n_weak, n_params) + 1):
        v = vt[-k]
        # fix the SVD's sign freedom: the largest part positive, the first of parts equal to rounding
        big = np.flatnonzero(np.abs(v) >= np.max(np.abs(v)) * (1.0 - 1e-9))[0]
        v = v * np.sign(v[big])
        weak.append({"singular_value": float(s[-k]), "vector": dict(zip(names, v.tolist(), strict=True))})
    cov = crb_from_sensitivity(S, 1.0) if np.all(norms > 0) else np.full((n_params, n_params), np.nan)
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    return {
        "condition_number": cond,
        "collinearity": collinearity,
        "singular_values": s,
        "weak": weak,
        "correlation": pd.DataFrame(corr, index=names, columns=names),
        "column_rms": pd.Series(np.sqrt(np.mean(scaled**2, axis=0)), index=names),
        "names": names,
    }


def cost_profile(
    model: Model | str,
    params: np.ndarray,
    u: np.ndarray,
    ref: np.ndarray,
    dt: float,
    index: int | str,
    values: np.ndarray,
    *,
    substeps: int = 1,
) -> np.ndarray:
    """Eq. 8 MSE (percent) along one parameter with the others held at ``params``.

    .. math:: J_k = \\mathrm{MSE}(\\theta_1, \\dots, \\theta_{j-1}, w_k, \\theta_{j+1}, \\dots)

    for every value :math:`w_k`, all in one population call (no penalty: the profile shows the
    data's information, not the search box).

    Parameters
    ----------
    model : a model or its registry name.
    params : (P,) the point the other parameters are fixed at.
    u, ref : (N,) input and the reference the MSE is computed against.
    dt, substeps : sampling interval and RK4 steps per sample.
    index : the profiled parameter, by position or by name.
    values : (K,) values it takes.

    Returns
    -------
    (K,) MSE in percent (``+inf`` where the simulation diverges).
    """
    model = _as_model(model)
    theta = np.asarray(params, dtype=float).reshape(-1)
    j = model.param_names.index(index) if isinstance(index, str) else int(index)
    values = np.asarray(values, dtype=float).reshape(-1)
    pop = np.repeat(theta[None], values.size, axis=0)
    pop[:, j] = values
    return model.cost(pop, u, ref, dt, substeps=substeps)


def boucwen_states(params: np.ndarray, u: np.ndarray, dt: float, *, substeps: int = 1) -> np.ndarray:
    """States ``(x, v, z)`` of eq. 11 along a record, by the same RK4 / zero-order-hold scheme.

    A slow NumPy loop for diagnosis only (the kernels return the displacement alone); it exposes
    the hysteretic force ``z`` whose size, compared with :math:`\\sqrt{A/(\\alpha \\pm \\beta)}`,
    tells how nonlinear the record is.

    Parameters
    ----------
    params : (5,) ``[m, c, alpha, beta, A]``.
    u : (N,) force.
    dt, substeps : as in :func:`pipeline.models.boucwen.simulate`.

    Returns
    -------
    (3, N) array of ``x``, ``v`` and ``z``, zero at the first sample.
    """
    m, c, alpha, beta, a = (float(p) for p in np.asarray(params, dtype=float).reshape(5))
    u = np.asarray(u, dtype=float)
    h = dt / substeps

    def rhs(y: np.ndarray, f: float) -> np.ndarray:
        v, z = y[1], y[2]
        return np.array([v, (f - c * v - z) / m, -alpha * abs(v) * z * abs(z) - beta * v * z * z + a * v])

    out = np.zeros((3, u.size))
    y = np.zeros(3)
    for i in range(u.size - 1):
        for _ in range(substeps):
            k1 = rhs(y, u[i])
            k2 = rhs(y + 0.5 * h * k1, u[i])
            k3 = rhs(y + 0.5 * h * k2, u[i])
            k4 = rhs(y + h * k3, u[i])
            y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[:, i + 1] = y
    return out


def _store_free(ds: xr.Dataset, names: list[str]) -> np.ndarray:
    """The free mask from the store's resolved config (all free when it does not say)."""
    import json

    try:
        params = json.loads(ds.attrs["config"])["model"]["params"]
        return np.array([bool(params.get(n, {}).get("free", True)) for n in names])
    except (KeyError, TypeError, ValueError):
        return np.ones(len(names), dtype=bool)


def crb_table(
    ds: xr.Dataset,
    *,
    levels: Sequence[float] = (1.0, 10.0, 100.0),
    study: str | None = None,
    noise_kind: str = "output",
    min_seeds: int = 20,
) -> pd.DataFrame:
    """Extended Table 4: the seed-to-seed spread of the estimates against the Cramér-Rao bound.

    Per NSR level and free parameter :math:`j`:

    - ``{p}_crb_std`` :math:`= \\sqrt{[\\sigma^2 (S^T S)^{-1}]_{jj}}` at the reference parameters,
      with :math:`\\sigma = \\mathrm{NSR}/100 \\cdot \\operatorname{std}(\\text{clean})` (eq. 17)
      and :math:`S` from the stored input record (runs with different excitations: the mean of their
      bounds, the covariance of the pooled estimates);
    - ``{p}_spread``: std (ddof=1) of the final best parameters over the level's seeds;
    - ``{p}_ratio`` = spread / crb_std: near 1 when every run reaches the global minimum (least
      squares is efficient to first order), above 1 when some runs stop early or in another minimum,
      or when the noise is too large for the linearised bound (estimates on the search box);
    - ``{p}_robust_spread`` and ``{p}_robust_ratio``: the same with :math:`1.4826\\,\\mathrm{MAD}`,
      which ignores the odd unconverged run and so separates the estimator's scatter from DE failures.

    Parameters
    ----------
    ds : a results store (:func:`pipeline.results.open_results`) holding a noise study, with its
        ``input`` and ``clean`` records.
    levels : NSR levels in percent.
    study : the study name; the only study with runs of ``noise_kind`` when ``None``.
    noise_kind : runs to use (``"output"``: the bound assumes output noise).
    min_seeds : fewest runs a level must have for its spread to mean something.

    Returns
    -------
    DataFrame indexed by ``nsr``: ``runs``, then per free parameter ``{p}_crb_std``,
    ``{p}_spread``, ``{p}_ratio``, ``{p}_robust_spread``, ``{p}_robust_ratio``.
    """
    for var in ("input", "clean"):
        if var not in ds:
            raise ValueError(f"the store has no {var!r} records; pass the store itself, not a summary")
    # each run's final estimate (refined where de.polish lowered DE's cost), as every table uses
    summary = final_estimate(ds).assign(true_params=ds.true_params).load()
    keep = (summary.noise_kind == noise_kind).values
    if study is not None:
        keep &= (summary.study == study).values
    elif "study" in summary.coords and np.unique(summary.study.values[keep]).size > 1:
        raise ValueError(f"several studies hold {noise_kind!r} runs; pass study=")
    # read the records of the requested levels only: one Zarr chunk per run makes reading the cost
    nsr_all = summary.nsr.values.astype(float)
    keep &= np.any(np.isclose(nsr_all[:, None], np.asarray(levels, dtype=float)[None]), axis=1)
    sub = summary.isel(run=keep)
    if sub.sizes["run"] == 0:
        raise ValueError(f"no {noise_kind!r} runs at NSR {list(levels)} % in the store")
    names = [str(p) for p in sub.param.values]
    free = _store_free(ds, names)
    free_names = [n for n, f in zip(names, free, strict=True) if f]
    model = get_model(str(ds.attrs.get("model", "boucwen")))
    dt = float(ds.attrs["dt"]) if "dt" in ds.attrs else float(np.diff(ds.time.values[:2])[0])
    substeps = int(ds.attrs.get("substeps", 1))
    records = ds[["input", "clean"]].isel(run=keep).load()  # final_estimate keeps the run order

    # sigma = 1 bound per distinct (excitation, truth); the sweep's excitation is usually shared
    unit_cov: dict[bytes, np.ndarray] = {}
    run_key: list[bytes] = []
    for r in range(sub.sizes["run"]):
        u = records["input"].values[r]
        truth = sub.true_params.values[r]
        key = u.tobytes() + np.asarray(truth, dtype=float).tobytes()
        if key not in unit_cov:
            unit_cov[key] = cramer_rao(model, truth, u, dt, 1.0, substeps=substeps, free=free)
        run_key.append(key)
    clean_std = records["clean"].values.std(axis=1)

    rows = []
    for nsr in levels:
        at = np.flatnonzero(np.isclose(sub.nsr.values, nsr))
        if at.size < min_seeds:
            raise ValueError(f"NSR {nsr} % has {at.size} {noise_kind!r} runs; need at least {min_seeds}")
        sigma = nsr / 100.0 * clean_std[at]
        cov = np.mean([s**2 * unit_cov[run_key[r]] for s, r in zip(sigma, at, strict=True)], axis=0)
        crb = crb_std(cov)
        est = sub.final_params.values[at][:, free]
        spread = est.std(axis=0, ddof=1)
        robust = stats.median_abs_deviation(est, axis=0, scale="normal")  # normal-consistent MAD
        row = {"nsr": float(nsr), "runs": int(at.size)}
        for j, p in enumerate(free_names):
            row[f"{p}_crb_std"] = crb[j]
            row[f"{p}_spread"] = spread[j]
            row[f"{p}_ratio"] = spread[j] / crb[j]
            row[f"{p}_robust_spread"] = robust[j]
            row[f"{p}_robust_ratio"] = robust[j] / crb[j]
        rows.append(row)
    return pd.DataFrame(rows).set_index("nsr")
