"""Differential evolution (Storn & Price 1997) as the paper uses it.

DE/rand/1/bin: for every target :math:`P_t` three distinct members :math:`P_{r1}, P_{r2}, P_{r3}`,
all different from the target, give the mutant

.. math:: P_m = P_{r1} + F (P_{r2} - P_{r3}),

(``best1bin``: :math:`P_m = P_{best} + F (P_{r1} - P_{r2})`). Binomial crossover takes each gene from
the mutant with probability ``CR`` and one randomly chosen gene from it always. The whole trial
generation is evaluated in one vectorised cost call, then greedy selection keeps the trial wherever
its cost is not worse than the target's. Members may leave the search box; with ``penalty=True``
the eq. 10 penalty (:func:`pipeline.objective.penalty`) is added to their cost instead of clipping.

``jde`` is the self-adaptive DE of Brest, Greiner, Bošković, Mernik & Žumer (2006), "Self-adapting
control parameters in differential evolution", IEEE Trans. Evol. Comput. 10(6): rand/1/bin with a
scale factor :math:`F_i` and a crossover rate :math:`CR_i` per member. Before each generation,

.. math::

    F_i \\leftarrow \\begin{cases} F_l + r_1 F_u & r_2 < \\tau_1 \\\\ F_i & \\text{otherwise} \\end{cases}
    \\qquad
    CR_i \\leftarrow \\begin{cases} r_3 & r_4 < \\tau_2 \\\\ CR_i & \\text{otherwise} \\end{cases}

with :math:`r_k \\sim U(0, 1)`, :math:`\\tau_1 = \\tau_2 = 0.1`, :math:`F_l = 0.1`, :math:`F_u = 0.9`
(so :math:`F \\in [0.1, 1.0]`, :math:`CR \\in [0, 1]`); member :math:`i`'s trial is built with the new
values, which survive only if the trial is selected, so settings that produce good trials spread
with them. The ``F`` and ``CR`` arguments are every member's starting values (Brest et al. start
from 0.5 and 0.9, the default DE's values).

The random draws of ``rand1bin`` and ``best1bin`` are fixed: stored results are reproduced from
their generator, and ``tests/test_jde.py`` guards the histories bit for bit.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.search import SearchBox

STRATEGIES = ("rand1bin", "best1bin", "jde")
#: fewest members each strategy needs: the target plus the distinct members of its mutant
MIN_POP = {"rand1bin": 4, "best1bin": 3, "jde": 4}
#: jDE (Brest et al. 2006): regeneration probabilities of F and CR, and F = F_l + U(0, 1) F_u
JDE_TAU1 = 0.1
JDE_TAU2 = 0.1
JDE_F_L = 0.1
JDE_F_U = 0.9


@dataclass
class DEHistory:
    """Every generation, generation 0 being the initial population.

    Attributes
    ----------
    best_cost : (G+1,) lowest cost per generation.
    best_params : (G+1, D) the member holding it.
    population : (G+1, S, D) every member.
    costs : (G+1, S) their costs.
    F, CR : (G+1, S) every member's control parameters (``jde`` only; ``None`` otherwise, where
        they are the constant arguments).
    """

    best_cost: np.ndarray
    best_params: np.ndarray
    population: np.ndarray
    costs: np.ndarray
    F: np.ndarray | None = None
    CR: np.ndarray | None = None


@dataclass
class DEResult:
    """Outcome of :func:`differential_evolution`.

    Attributes
    ----------
    best, best_cost : the lowest-cost member of the final population and its cost.
    population, costs : the final population (S, D) and its costs (S,).
    history : :class:`DEHistory`.
    n_evals : number of cost evaluations (members), initial population included.
    """

    best: np.ndarray
    best_cost: float
    population: np.ndarray
    costs: np.ndarray
    history: DEHistory
    n_evals: int


def check_settings(pop_size: int, generations: int, F: float, CR: float, strategy: str) -> None:
    """Refuse settings DE cannot run with, naming the key and the value."""
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown DE strategy {strategy!r}; known: {', '.join(STRATEGIES)}")
    if int(pop_size) != pop_size or pop_size < MIN_POP[strategy]:
        raise ValueError(
            f"de.pop_size={pop_size} is too small for {strategy}: it needs at least "
            f"{MIN_POP[strategy]} members"
        )
    if int(generations) != generations or generations < 0:
        raise ValueError(f"de.generations must be a non-negative integer; got {generations}")
    if not 0 < F <= 2:
        raise ValueError(f"de.F must lie in (0, 2]; got {F}")
    if not 0 <= CR <= 1:
        raise ValueError(f"de.CR must lie in [0, 1]; got {CR}")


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


def differential_evolution(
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
