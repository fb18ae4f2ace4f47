"""Which unmodelled effect explains the gap: score (Lagrange multiplier) tests, then refits.

Score test
----------
At the fitted model :math:`\\hat\\theta` (the nominal, or the nominal plus effects already accepted)
the weighted residual :math:`r` (each experiment's rows scaled by :math:`1/\\sqrt{N_e \\mathrm{var}(y_e)}`,
so that :math:`\\|r\\|^2` is the summed eq. 8 cost over 100) is regressed on the output sensitivity
:math:`g = \\partial y / \\partial \\eta` to the candidate's switch parameter at zero, jointly with
the sensitivities :math:`J` of the model's own free parameters. With :math:`M = I - J (J^T J)^{-1} J^T`
(what re-tuning the model cannot explain), :math:`\\tilde r = M r`, :math:`\\tilde g = M g`:

.. math::

    \\Delta S = \\frac{(\\tilde g^T \\tilde r)^2}{\\tilde g^T \\tilde g}, \\qquad
    \\text{score} = \\frac{\\Delta S}{\\tilde r^T \\tilde r}, \\qquad
    F = \\frac{\\Delta S}{(\\tilde r^T \\tilde r - \\Delta S) / (N_{eff} - P - 1)} .

The score is the share of the residual a small amount of the effect explains beyond re-tuning,
invariant to the scale of the effect parameter, and is what the candidates are ranked by. The
p-value refers :math:`F` to :math:`F(1, N_{eff} - P - 1)`; residuals of a misfit are autocorrelated,
so the sample count is deflated to :math:`N_{eff} = N (1 - \\rho_1) / (1 + \\rho_1)` (the AR(1)
variance inflation, :math:`\\rho_1` the lag-one autocorrelation of :math:`\\tilde r`), which still
overstates significance for strongly coloured residuals: read the p-value as a screen. Effects
with shape parameters (``second_mode``, ``hysteresis``, ``contact``) are tested at each point of
:func:`pipeline.diagnose.priors.score_grid`; the best point is kept and its p-value multiplied by
the number of points (Bonferroni). Candidates are ranked by that corrected p-value (ties, such as
p-values below floating-point precision, by the score): every candidate is referred to the same
residual and the same :math:`N_{eff}`, so this is the ranking by score with a charge for the
grid's extra chances, which a best-of-ten score would otherwise win against a one-parameter
effect that explains about as much (a one-sided contact against a quadratic spring).
Sensitivities are central differences by :func:`pipeline.uncertainty.sensitivity_matrix` (via
:func:`pipeline.diagnose.gap.sensitivity_matrix`): the model's own parameters at its relative
step, the switch at ``1e-3`` of its bound (a linear regime for every effect here).

The regression also gives the one-step (Gauss-Newton) estimate of the effect and of the change of
the model's parameters, which seeds the refit population.

Refits
------
The best ``top_k`` candidates are refitted by DE on the training experiments, warm-started from
the current fit's final population of each seed (:func:`refit_init`); :mod:`pipeline.diagnose.core`
chooses and judges them on a training-only criterion.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy import stats

from pipeline.diagnose import gap as gapmod
from pipeline.diagnose import priors
from pipeline.models import effects, get_model

#: finite-difference step of an effect's switch, as a fraction of its upper bound
SWITCH_STEP = 1e-3


def simulate_any(
    name: str, params: np.ndarray, u: np.ndarray, dt: float, *, substeps: int = 1, hold: str = "zoh", **record
) -> np.ndarray:
    """Simulate a nominal family (through the superset kernel) or an augmented model by name;
    ``record``: a motion-driven family's record keywords (``input_kind``)."""
    if "+" in name:
        return get_model(name).simulate(params, u, dt, substeps=substeps, hold=hold, **record)
    return effects.superset_simulate(name, params, u, dt, substeps=substeps, hold=hold, **record)


def augmented_vector(
    base_name: str,
    base_params: np.ndarray,
    effect: str,
    values: Mapping[str, float],
) -> tuple[str, tuple[str, ...], np.ndarray]:
    """The model ``base_name + effect``, its parameter names and a vector: the base model's values,
    the effect's ``values`` where given and its off values otherwise."""
    nominal, base_effects = effects.parse_name(base_name)
    name = effects.canonical_name(nominal, (*base_effects, effect))
    names = effects.param_names(nominal, (*base_effects, effect))
    base_names = effects.param_names(nominal, base_effects)
    known = dict(zip(base_names, np.asarray(base_params, float), strict=True))
    spec = effects.EFFECT_SPECS[effect]
    for p, off in zip(spec.params, spec.off, strict=True):
        known[p] = float(values.get(p, off))
    return name, names, np.array([known[p] for p in names])


def _weighted(blocks: Sequence[np.ndarray], weights: Sequence[float]) -> np.ndarray:
    return np.concatenate([b * w for b, w in zip(blocks, weights, strict=True)], axis=-1)


def score_tests(
    base_name: str,
    base_params: np.ndarray,
    base_free: np.ndarray,
    candidates: Sequence[str],
    records: Sequence[tuple[str, np.ndarray, np.ndarray]],
    dt: float,
    scales: priors.Scales,
    *,
    substeps: int = 1,
    hold: str = "zoh",
    **record,
) -> list[dict[str, object]]:
    """Score test of each candidate effect at the current fit, best first.

    Parameters
    ----------
    base_name : the fitted model (``"linear"`` or ``"linear+cubic_stiffness"``).
    base_params : its fitted full parameter vector.
    base_free : mask of its free parameters (their sensitivities are projected out).
    candidates : effects to test (applicable to the family, not already in the model).
    records : training experiments ``[(label, u, y), ...]``.
    dt : sample interval.
    scales : data scales for the effect bounds and grids.
    substeps, hold : RK4 steps per sample and input hold.
    record : a motion-driven family's record keywords (``input_kind``).

    Returns
    -------
    ``[{"effect", "score", "p_value", "F", "n_eff", "grid_point", "beta", "delta_theta"}, ...]``
    sorted by increasing corrected p-value, then decreasing score; ``beta`` is the one-step
    estimate of the switch and ``delta_theta`` the accompanying change of the base parameters
    (full vector, zeros where fixed).
    """
    base_params = np.asarray(base_params, float)
    free_idx = np.flatnonzero(np.asarray(base_free, bool))
    weights = [1.0 / np.sqrt(y.size * np.var(y)) for _, _, y in records]

    # residual and the base model's sensitivities (the package's one finite-difference routine)
    def sim(name):
        return lambda p, u, dt, *, substeps=1: simulate_any(
            name, p, u, dt, substeps=substeps, hold=hold, **record
        )

    res_blocks = [y - sim(base_name)(base_params, u, dt, substeps=substeps) for _, u, y in records]
    r = _weighted(res_blocks, weights)
    J = gapmod.sensitivity_matrix(
        sim(base_name), base_params, base_free, records, dt, relative=False, substeps=substeps
    )  # (N, P), weighted
    q, _ = np.linalg.qr(J)
    r_t = r - q @ (q.T @ r)
    rr = float(r_t @ r_t)
    n = r.size
    # AR(1) deflation of the sample count (per experiment, pooled by lag-one products)
    num = den = 0.0
    offset = 0
    for blk in res_blocks:
        e = r_t[offset : offset + blk.size]
        num += float(e[1:] @ e[:-1])
        den += float(e @ e)
        offset += blk.size
    rho1 = float(np.clip(num / den if den > 0 else 0.0, -0.99, 0.99))
    n_eff = max(n * (1.0 - rho1) / (1.0 + rho1), free_idx.size + 3.0)
    dof = n_eff - free_idx.size - 1.0

    out_rows = []
    for effect in candidates:
        spec = effects.EFFECT_SPECS[effect]
        bounds = priors.effect_bounds(effect, scales)
        delta = SWITCH_STEP * max(abs(bounds[spec.switch][1]), abs(bounds[spec.switch][0]))
        grid = priors.score_grid(effect, scales)
        G = []
        for point in grid:
            name, names, vec = augmented_vector(base_name, base_params, effect, point)
            try:
                g = gapmod.sensitivity_matrix(
                    sim(name),
                    vec,
                    [p == spec.switch for p in names],
                    records,
                    dt,
                    relative=False,
                    substeps=substeps,
                    steps=[delta],
                )[:, 0]
            except ValueError:  # a grid point whose neighbourhood diverges: skipped
                g = np.full(r.size, np.nan)
            G.append(g)
        best = None
        for k, point in enumerate(grid):
            g = G[k]
            if not np.all(np.isfinite(g)):
                continue
            g_t = g - q @ (q.T @ g)
            gg = float(g_t @ g_t)
            if not gg > 1e-300 or not rr > 0:
                share, d_s, beta = 0.0, 0.0, 0.0
            else:
                gr = float(g_t @ r_t)
                d_s = gr * gr / gg
                share = d_s / rr
                beta = gr / gg
            f_stat = d_s / max(rr - d_s, 1e-300) * dof
            if best is None or share > best["score"]:
                # one-step estimate of the base parameters along with beta: J dtheta = r - beta g
                coef, *_ = np.linalg.lstsq(J, r - beta * g, rcond=None)
                dtheta = np.zeros_like(base_params)
                dtheta[free_idx] = coef  # J is per unit parameter, so coef is the step
                best = {
                    "effect": effect,
                    "score": float(share),
                    "F": float(f_stat),
                    "p_value_raw": float(stats.f.sf(f_stat, 1, dof)),
                    "grid_point": {p: float(v) for p, v in point.items()},
                    "beta": float(beta),
                    "delta_theta": dtheta,
                    "n_eff": float(n_eff),
                }
        if best is None:
            best = {
                "effect": effect,
                "score": 0.0,
                "F": 0.0,
                "p_value_raw": 1.0,
                "grid_point": {},
                "beta": 0.0,
                "delta_theta": np.zeros_like(base_params),
                "n_eff": float(n_eff),
            }
        best["p_value"] = float(min(1.0, best.pop("p_value_raw") * len(grid)))
        out_rows.append(best)
    out_rows.sort(key=lambda row: (row["p_value"], -row["score"]))
    return out_rows


def refit_init(
    population: np.ndarray,
    base_names: Sequence[str],
    base_free: np.ndarray,
    names: Sequence[str],
    vec: np.ndarray,
    free: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    effect: str,
    row: Mapping[str, object],
    rng: np.random.Generator,
) -> np.ndarray:
    """Initial refit population over the free parameters of ``base + effect``.

    Member ``i`` starts from the base fit's final population member ``i`` moved along the one-step
    (Gauss-Newton) direction by ``t_i ~ U(0, 1.5)``: base parameters by ``t_i delta_theta``, the
    switch at ``t_i beta`` (so zero, the one-step estimate and beyond are all covered), plus a
    spread of 5 % of the switch's half-range and 2 % relative on the base parameters (a converged
    population has collapsed and could not move them otherwise). Shape parameters start at the
    best grid point times ``exp(0.3 N(0, 1))``. Member 0 is ``vec`` (the base fit's best with the
    effect off), so the refit cannot end worse than the base on the training data. Everything is
    clipped to the box.

    Parameters
    ----------
    population : (S, P_base) the base fit's final population (full vectors).
    base_names : the base model's parameter names (columns of ``population``).
    base_free : base parameters that were free.
    names, vec, free, lower, upper : the augmented model's names, a full vector (base best, effect
        off, fixed constants set), its free mask and box.
    effect : the candidate.
    row : its score-test row (``beta``, ``delta_theta``, ``grid_point``).
    rng : randomness.

    Returns
    -------
    (S, n_free) population.
    """
    spec = effects.EFFECT_SPECS[effect]
    names = list(names)
    s = population.shape[0]
    # columns of the base parameters inside the augmented vector (matched by name, not position)
    cols = np.array([names.index(p) for p in base_names])
    t = rng.uniform(0.0, 1.5, s)
    full = np.tile(np.asarray(vec, float), (s, 1))
    base = population + t[:, None] * np.asarray(row["delta_theta"], float)[None, :]
    jitter = 1.0 + 0.02 * rng.standard_normal(base.shape)
    full[:, cols] = np.where(np.asarray(base_free, bool)[None, :], base * jitter, population)
    j = names.index(spec.switch)
    half = 0.5 * (upper[j] - lower[j])
    full[:, j] = t * float(row["beta"]) + 0.05 * half * rng.standard_normal(s)
    for p, v in dict(row.get("grid_point", {})).items():
        if p in spec.shape:
            full[:, names.index(p)] = v * np.exp(0.3 * rng.standard_normal(s))
    full[0] = vec
    full = np.clip(full, lower, upper)
    return full[:, np.asarray(free, bool)]
