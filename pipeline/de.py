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

The random draws of every strategy are fixed: stored results are reproduced from their generator,
and ``tests/test_jde.py`` guards the histories bit for bit.

Implementation. The cost kernel is the run's work; everything else is overhead to keep small. No DE
draw depends on the population, so all of a run's random numbers are drawn in one compiled call
(:func:`_draw`, in the order the original numpy loop drew them, so runs replay bit for bit and the
caller's generator ends in the same state); then each generation is one call of the (Python) cost
and one compiled call (:func:`_advance`) that scores the trials (NaN to +inf, the eq. 10 penalty
summed as numpy sums it), selects, records the history and builds the next trials. The numpy loop
this replaced is kept as the test reference (``tests/reference_de.py``).
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.models._kernels import njit  # numba's target machine is settled there first
from pipeline.objective import PENALTY_WEIGHT, penalty_scales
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


#: strategy codes of the compiled generation step
_CODES = {"rand1bin": 0, "best1bin": 1, "jde": 2}
#: column of the forced crossover gene in the integer draws (after the three distinct others)
_FORCED = 3


@njit(cache=True)
def _draw(rng, generations, n, d, adaptive):
    """Every random number of a run, drawn in the order the numpy engine drew them generation by
    generation, so a run replays the same stream and leaves ``rng`` in the same state: jDE's four
    control draws per member, the n x n keys of the distinct others, the crossover uniforms, the
    forced genes. Handing a Generator to numba costs ~10 us a call, so this is one call per run.

    Returns ``picks (G, n, 4)``: each member's three distinct others, ordered as ``argsort`` of its
    row of keys with its own key set above them all orders them (ascending key), then its forced
    gene; and ``uniforms (G, n, d + 4)``: the crossover uniforms, then jDE's control draws."""
    picks = np.full((generations, n, 4), -1, dtype=np.int64)
    uniforms = np.zeros((generations, n, d + 4))
    # the three smallest keys of a row are almost always below `cut`: gather those candidates
    # without branching, and scan every key only when fewer than three (or n - 1) fall below it
    cut = min(1.0, 8.0 / (n - 1))
    need = min(3, n - 1)
    candidates = np.empty(n, dtype=np.int64)
    for g in range(generations):
        if adaptive:
            uniforms[g, :, d:] = rng.random((n, 4))
        keys = rng.random((n, n))
        for i in range(n):
            m = 0
            for j in range(n):
                candidates[m] = j
                m += 1 if (keys[i, j] < cut) & (j != i) else 0
            if m < need:
                m = 0
                for j in range(n):
                    if j != i:
                        candidates[m] = j
                        m += 1
            # the three smallest candidates in one pass; ties keep the lower index first
            k0 = k1 = k2 = np.inf
            j0 = j1 = j2 = -1
            for c in range(m):
                j = candidates[c]
                v = keys[i, j]
                if not v < k2:
                    continue
                if v < k1:
                    k2, j2 = k1, j1
                    if v < k0:
                        k1, j1, k0, j0 = k0, j0, v, j
                    else:
                        k1, j1 = v, j
                else:
                    k2, j2 = v, j
            picks[g, i, 0], picks[g, i, 1], picks[g, i, 2] = j0, j1, j2
        uniforms[g, :, :d] = rng.random((n, d))
        picks[g, :, _FORCED] = rng.integers(0, d, n)
    return picks, uniforms


@njit(cache=True)
def _pairwise_sum(a, n):
    """numpy's summation of ``a[:n]`` (its pairwise sum with eight accumulators; ``np.sum`` of a
    row adds this to 0), so that penalties match :func:`pipeline.objective.penalty` bit for bit."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    if n <= 128:
        r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
        i = 8
        while i < n - n % 8:
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[i]
            i += 1
        return res
    half = n // 2
    half -= half % 8
    return _pairwise_sum(a[:half], half) + _pairwise_sum(a[half:], n - half)


@njit(cache=True)
def _score(c, pop, bounds, with_penalty, weight):
    """In place: NaN costs to +inf, then the eq. 10 penalty of ``pop``'s members outside the box,
    term by term as :func:`pipeline.objective.penalty` computes it. ``bounds`` rows: lower, upper,
    and the scales of the excursions below and above (:func:`pipeline.objective.penalty_scales`)."""
    n, d = pop.shape
    terms = np.empty(d)
    for i in range(n):
        if np.isnan(c[i]):
            c[i] = np.inf
        if with_penalty:
            for j in range(d):
                p = pop[i, j]
                below = ((bounds[0, j] - p) / bounds[2, j]) ** 2 if p < bounds[0, j] else 0.0
                above = ((bounds[1, j] - p) / bounds[3, j]) ** 2 if p > bounds[1, j] else 0.0
                terms[j] = below + above
            c[i] = c[i] + weight * (0.0 + _pairwise_sum(terms, d))


@njit(cache=True)
def _trial(g, code, F, CR, picks, uniforms, pop, costs, controls, trial):
    """In place: generation ``g``'s trials by mutation and binomial crossover. ``controls`` rows:
    every member's F and CR, and (jDE, written here) the F and CR its trial is built with."""
    n, d = pop.shape
    best = np.argmin(costs) if code == 1 else 0
    for i in range(n):
        f, cr = F, CR
        if code == 2:
            r = uniforms[g, i, d:]
            controls[2, i] = JDE_F_L + r[0] * JDE_F_U if r[1] < JDE_TAU1 else controls[0, i]
            controls[3, i] = r[2] if r[3] < JDE_TAU2 else controls[1, i]
            f, cr = controls[2, i], controls[3, i]
        o = picks[g, i]
        for j in range(d):
            if uniforms[g, i, j] < cr or j == o[_FORCED]:
                if code == 1:
                    trial[i, j] = pop[best, j] + f * (pop[o[0], j] - pop[o[1], j])
                else:
                    trial[i, j] = pop[o[0], j] + f * (pop[o[1], j] - pop[o[2], j])
            else:
                trial[i, j] = pop[i, j]


@njit(cache=True)
def _advance(
    g, code, F, CR, picks, uniforms, bounds, with_penalty, weight, pop, natural, costs, controls,
    trial, trial_natural, trial_costs, hist_pop, hist_costs, hist_controls, next_trial,
):  # fmt: skip
    """In place, generation ``g`` after its trials' cost call: score the trials, select, record the
    history, and build generation ``g + 1``'s trials into ``next_trial``. Greedy selection: "not
    worse" keeps DE drifting along plateaus, but an infinite trial never replaces an infinite target
    (diverged members would otherwise random-walk to absurd values). A member's new F and CR (jDE)
    live on only if they produced its replacement."""
    n, d = pop.shape
    _score(trial_costs, trial, bounds, with_penalty, weight)
    for i in range(n):
        t, c = trial_costs[i], costs[i]
        if t < c or (t == c and np.isfinite(c)):
            costs[i] = t
            for j in range(d):
                pop[i, j] = trial[i, j]
                natural[i, j] = trial_natural[i, j]
            controls[0, i], controls[1, i] = controls[2, i], controls[3, i]
    hist_pop[g] = natural
    hist_costs[g] = costs
    if code == 2:
        hist_controls[g] = controls[:2]
    if g < picks.shape[0]:
        _trial(g, code, F, CR, picks, uniforms, pop, costs, controls, next_trial)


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

    bounds = np.vstack([lower, upper, *penalty_scales(lower, upper, box.by_width)])
    adaptive = strategy == "jde"

    def raw_costs(natural: np.ndarray) -> np.ndarray:
        """The cost of members in natural units, as a fresh float array; NaN and the penalty are
        the compiled step's (:func:`_score`)."""
        c = np.array(cost(natural), dtype=float).reshape(-1)
        if c.shape != (pop_size,):
            raise ValueError(f"cost returned shape {c.shape} for a population of {pop_size}")
        return c

    if init is None:
        pop = lower + rng.random((pop_size, n_dim)) * (upper - lower)
    else:
        pop = np.array(init, dtype=float)
        if pop.shape != (pop_size, n_dim):
            raise ValueError(f"init must have shape (pop_size, D) = ({pop_size}, {n_dim}); got {pop.shape}")
        if not np.all(np.isfinite(pop)):
            raise ValueError("init contains NaN or inf")
        pop = box.to_search(pop, "init")
    pop = np.ascontiguousarray(pop)
    picks, uniforms = _draw(rng, generations, pop_size, n_dim, adaptive)  # after the initial draws
    natural = np.array(box.to_natural(pop))  # selection writes into it: never an alias of pop
    costs = raw_costs(natural)
    _score(costs, pop, bounds, bool(penalty), PENALTY_WEIGHT)

    hist_pop = np.empty((generations + 1, pop_size, n_dim))
    hist_costs = np.empty((generations + 1, pop_size))
    hist_pop[0], hist_costs[0] = natural, costs
    # rows: every member's F and CR, and those of its trial (jDE adapts them; the others keep them)
    controls = np.repeat([[float(F)], [float(CR)]] * 2, pop_size, axis=1)
    hist_controls = np.empty((generations + 1 if adaptive else 0, 2, pop_size))
    if adaptive:
        hist_controls[0] = controls[:2]
    code, F, CR = _CODES[strategy], float(F), float(CR)
    trial = np.empty_like(pop)
    if generations:
        _trial(0, code, F, CR, picks, uniforms, pop, costs, controls, trial)
    for g in range(1, generations + 1):
        trial_natural = box.to_natural(trial)
        trial_costs = raw_costs(trial_natural)
        # a fresh buffer for the next trials: the cost may keep the array it was handed
        next_trial = np.empty_like(pop) if g < generations else trial
        _advance(
            g, code, F, CR, picks, uniforms, bounds, bool(penalty), PENALTY_WEIGHT, pop, natural, costs,
            controls, trial, trial_natural, trial_costs, hist_pop, hist_costs, hist_controls, next_trial,
        )  # fmt: skip
        trial = next_trial
        if callback is not None:
            callback(g, float(costs.min()))

    best_idx = np.argmin(hist_costs, axis=1)
    history = DEHistory(
        best_cost=hist_costs[np.arange(generations + 1), best_idx],
        best_params=hist_pop[np.arange(generations + 1), best_idx],
        population=hist_pop,
        costs=hist_costs,
        F=np.ascontiguousarray(hist_controls[:, 0]) if adaptive else None,
        CR=np.ascontiguousarray(hist_controls[:, 1]) if adaptive else None,
    )
    i = int(np.argmin(costs))
    return DEResult(natural[i].copy(), float(costs[i]), natural, costs, history, pop_size * (generations + 1))
