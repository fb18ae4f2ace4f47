"""The coordinates DE and the refinement search in: per parameter linear, or logarithmic.

A parameter on the ``log`` scale is searched as :math:`q = \\ln|p|`, its sign kept,
:math:`p = \\mathrm{sign}\\,e^{q}`; a ``linear`` one as :math:`q = p`. A log parameter's box must lie
on one side of zero (lower and upper of one sign, neither zero); in search coordinates it is
:math:`[\\ln\\min(|p_{lo}|, |p_{hi}|), \\ln\\max(|p_{lo}|, |p_{hi}|)]`. DE's initial population is
uniform in search coordinates (so uniform in the decades of a log parameter), mutation and crossover
act on them, and the eq. 10 penalty is taken in them too
(:func:`pipeline.objective.penalty` with ``by_width``: the excursion of a log coordinate is scaled by
the width of its range, since :math:`\\ln|p_{lo}|` has no scale of its own - it is zero for a bound
of 1 and changes with the unit of :math:`p`; the width makes the penalty independent of the unit and
of the base of the logarithm). Everything stored stays in natural units.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.objective import check_bounds, penalty

SCALES = ("linear", "log")


@dataclass(frozen=True)
class SearchBox:
    """A box ``[lower, upper]`` in natural units and the search coordinates over it.

    Build with :meth:`from_scales`. ``q_lower``, ``q_upper`` bound the search coordinates.
    """

    lower: np.ndarray
    upper: np.ndarray
    log: np.ndarray
    sign: np.ndarray
    q_lower: np.ndarray
    q_upper: np.ndarray

    @classmethod
    def from_scales(
        cls,
        lower: np.ndarray,
        upper: np.ndarray,
        scale: Sequence[str] | None = None,
        names: Sequence[str] | None = None,
    ) -> "SearchBox":
        """Check the box and the scales (``None`` or ``()``: every parameter linear).

        A ``ValueError`` names the offending parameter (``names``, else ``p0, p1, ...``).
        """
        lower, upper = check_bounds(lower, upper, names)
        names = list(names) if names is not None else [f"p{i}" for i in range(lower.size)]
        scale = tuple(scale) if scale else ("linear",) * lower.size
        if len(scale) != lower.size:
            raise ValueError(f"need one scale per parameter ({lower.size}); got {len(scale)}: {scale}")
        for name, s, lo, hi in zip(names, scale, lower, upper, strict=True):
            if s not in SCALES:
                raise ValueError(f"scale of {name!r} must be one of {', '.join(SCALES)}; got {s!r}")
            if s == "log" and not (lo * hi > 0):
                raise ValueError(
                    f"{name!r} is searched on the log scale, so its lower and upper bounds must have one "
                    f"sign and neither be zero; got [{lo}, {hi}]"
                )
        log = np.array([s == "log" for s in scale])
        sign = np.where(log, np.sign(lower), 1.0)
        mag = np.sort(np.abs(np.vstack([lower, upper])), axis=0)
        with np.errstate(divide="ignore"):
            q_lower = np.where(log, np.log(mag[0]), lower)
            q_upper = np.where(log, np.log(mag[1]), upper)
        return cls(lower, upper, log, sign, q_lower, q_upper)

    @property
    def linear(self) -> bool:
        """True when every coordinate is the parameter itself."""
        return not self.log.any()

    def to_search(self, params: np.ndarray, what: str = "params") -> np.ndarray:
        """Search coordinates of ``params (..., D)``; a log parameter of the wrong sign or zero is
        refused, naming ``what``."""
        p = np.asarray(params, dtype=float)
        if self.linear:
            return p
        bad = self.log & ~(p * self.sign > 0)
        if bad.any():
            where = np.argwhere(bad)[0]
            raise ValueError(
                f"{what} has {p[tuple(where)]} for log-scaled parameter {int(where[-1])}, whose sign must be "
                f"{'+' if self.sign[where[-1]] > 0 else '-'} and which cannot be zero"
            )
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.log, np.log(np.abs(p)), p)

    def to_natural(self, q: np.ndarray) -> np.ndarray:
        """Parameters of search coordinates ``q (..., D)``."""
        q = np.asarray(q, dtype=float)
        if self.linear:
            return q
        with np.errstate(over="ignore"):
            return np.where(self.log, self.sign * np.exp(q), q)

    def penalty(self, q: np.ndarray) -> np.ndarray:
        """The eq. 10 penalty in search coordinates (module docstring)."""
        return penalty(q, self.q_lower, self.q_upper, by_width=None if self.linear else self.log)
