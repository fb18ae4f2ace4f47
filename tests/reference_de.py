"""The DE engine as it was written in numpy, before its generation loop was compiled: the slow,
independent reference the compiled engine must match bit for bit (tests/test_de_compiled.py)."""

from collections.abc import Callable, Sequence

import numpy as np

from pipeline.de import JDE_F_L, JDE_F_U, JDE_TAU1, JDE_TAU2, DEHistory, DEResult, check_settings
from pipeline.search import SearchBox


def _distinct_others(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    """(n, k) indices: row i holds k distinct members, none equal to i, in uniformly random order."""
    keys = rng.random((n, n))
    np.fill_diagonal(keys, 2.0)
    return np.argsort(keys, axis=1)[:, :k]


def _jde_controls(rng: np.random.Generator, f: np.ndarray, cr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """jDE's per-member regeneration of F and CR (Brest et al. 2006), from four uniform draws each."""
    r = rng.random((f.size, 4))
    f_new = np.where(r[:, 1] < JDE_TAU1, JDE_F_L + r[:, 0] * JDE_F_U, f)
    cr_new = np.where(r[:, 3] < JDE_TAU2, r[:, 2], cr)
    return f_new, cr_new


def reference_differential_evolution(
    cost: Callable[[np.ndarray], np.ndarray],
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    pop_size: int = 30,
    generations: int = 200,
    F: float = 0.5,
    CR: float = 0.9,
    rng: np.random.Generator | int | np.random.SeedSequence,
    init: np.ndarray | None = None,
    penalty: bool = True,
    strategy: str = "rand1bin",
    scale: Sequence[str] | None = None,
    callback: Callable[[int, float], None] | None = None,
) -> DEResult:
    """Minimise ``cost`` over the box ``[lower, upper]`` by differential evolution.

    Parameters
    ----------
    cost : ``cost(pop (S, D)) -> (S,)``; NaN is read as ``+inf``.
    lower, upper : (D,) search box; the initial population is uniform in it.
    pop_size, generations : population size S and number of generations G.
    F, CR : mutation scale factor and crossover probability (``jde``: every member's initial values).
    rng : the only source of randomness (a Generator, or a seed for one).
    init : optional (S, D) starting population (the two-step method starts from a previous final
        population); ``pop_size`` must match it.
    penalty : add the eq. 10 penalty to members outside the box.
    strategy : ``"rand1bin"`` (the paper's), ``"best1bin"`` or ``"jde"`` (self-adaptive F and CR).
    scale : per parameter ``"linear"`` or ``"log"`` (:mod:`pipeline.search`): a log parameter is
        searched as ln|p|, uniform in it at the start, mutated and crossed over in it, and penalised
        in it; ``None``: every parameter linear. ``cost``, ``init`` and the result are in natural units.
    callback : called as ``callback(generation, best_cost)`` after every generation.

    Returns
    -------
    DEResult
    """
    box = SearchBox.from_scales(lower, upper, scale)
    check_settings(pop_size, generations, F, CR, strategy)
    rng = np.random.default_rng(rng)
    lower, upper = box.q_lower, box.q_upper  # from here on, search coordinates
    n_dim = lower.size

    def evaluate(pop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The members in natural units and their costs, penalised in search coordinates."""
        natural = box.to_natural(pop)
        c = np.asarray(cost(natural), dtype=float).reshape(-1)
        if c.shape != (pop.shape[0],):
            raise ValueError(f"cost returned shape {c.shape} for a population of {pop.shape[0]}")
        c = np.where(np.isnan(c), np.inf, c)
        return natural, (c + box.penalty(pop) if penalty else c)

    if init is None:
        pop = lower + rng.random((pop_size, n_dim)) * (upper - lower)
    else:
        pop = np.array(init, dtype=float)
        if pop.shape != (pop_size, n_dim):
            raise ValueError(f"init must have shape (pop_size, D) = ({pop_size}, {n_dim}); got {pop.shape}")
        if not np.all(np.isfinite(pop)):
            raise ValueError("init contains NaN or inf")
        pop = box.to_search(pop, "init")
    natural, costs = evaluate(pop)

    hist_pop = np.empty((generations + 1, pop_size, n_dim))
    hist_costs = np.empty((generations + 1, pop_size))
    hist_pop[0], hist_costs[0] = natural, costs
    adaptive = strategy == "jde"
    if adaptive:
        member_f, member_cr = np.full(pop_size, float(F)), np.full(pop_size, float(CR))
        hist_f, hist_cr = np.empty((generations + 1, pop_size)), np.empty((generations + 1, pop_size))
        hist_f[0], hist_cr[0] = member_f, member_cr
    rows = np.arange(pop_size)
    for g in range(1, generations + 1):
        # the draw order of rand1bin and best1bin must not change: stored runs replay it
        if strategy == "rand1bin":
            r = _distinct_others(rng, pop_size, 3)
            mutant = pop[r[:, 0]] + F * (pop[r[:, 1]] - pop[r[:, 2]])
            cr = CR
        elif strategy == "best1bin":
            r = _distinct_others(rng, pop_size, 2)
            mutant = pop[np.argmin(costs)] + F * (pop[r[:, 0]] - pop[r[:, 1]])
            cr = CR
        else:
            trial_f, trial_cr = _jde_controls(rng, member_f, member_cr)
            r = _distinct_others(rng, pop_size, 3)
            mutant = pop[r[:, 0]] + trial_f[:, None] * (pop[r[:, 1]] - pop[r[:, 2]])
            cr = trial_cr[:, None]
        cross = rng.random((pop_size, n_dim)) < cr
        cross[rows, rng.integers(0, n_dim, pop_size)] = True
        trial = np.where(cross, mutant, pop)
        trial_natural, trial_costs = evaluate(trial)
        # "not worse" keeps DE drifting along plateaus, but an infinite trial never replaces an
        # infinite target: diverged members would otherwise random-walk to absurd values
        better = (trial_costs < costs) | ((trial_costs == costs) & np.isfinite(costs))
        pop = np.where(better[:, None], trial, pop)
        natural = np.where(better[:, None], trial_natural, natural)
        costs = np.where(better, trial_costs, costs)
        hist_pop[g], hist_costs[g] = natural, costs
        if adaptive:
            # a member's new F and CR live on only if they produced the trial that replaced it
            member_f = np.where(better, trial_f, member_f)
            member_cr = np.where(better, trial_cr, member_cr)
            hist_f[g], hist_cr[g] = member_f, member_cr
        if callback is not None:
            callback(g, float(costs.min()))

    best_idx = np.argmin(hist_costs, axis=1)
    history = DEHistory(
        best_cost=hist_costs[np.arange(generations + 1), best_idx],
        best_params=hist_pop[np.arange(generations + 1), best_idx],
        population=hist_pop,
        costs=hist_costs,
        F=hist_f if adaptive else None,
        CR=hist_cr if adaptive else None,
    )
    i = int(np.argmin(costs))
    return DEResult(natural[i].copy(), float(costs[i]), natural, costs, history, pop_size * (generations + 1))
