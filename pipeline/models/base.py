"""The model interface every family shares, the validation its wrappers share, and the prepared
record that makes repeated cost evaluations cheap.

A model maps a parameter population ``(..., P)`` and one input record ``u (N,)`` sampled at ``dt`` to
the predicted output ``(..., N)``, and to the normalised mean-square error against a reference
(paper eq. 8), with optional per-sample weights ``w_i >= 0`` (a weight of 0 leaves a sample out),

.. math::

    \\mathrm{MSE}(P) = 100 \\frac{\\sum_i w_i (ref_i - \\hat y_i(P))^2}
                             {\\sum_i w_i (ref_i - \\overline{ref}_w)^2},
    \\qquad \\overline{ref}_w = \\frac{\\sum_i w_i ref_i}{\\sum_i w_i},

in percent (with every ``w_i = 1`` this is ``100 / (N var(ref)) sum (ref - pred)^2``, computed exactly as
before weights existed); ``+inf`` where the simulation diverges, never NaN.

A family is declared by its module with :func:`family`: its parameters, states, the input kinds it
takes, the output kinds it reads out, the input channels its kernel reads and its right-hand side;
:class:`Family` integrates it with the one population kernel of :mod:`pipeline.models.integrate`.
"""

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.models import _kernels
from pipeline.models.inputs import DERIVABLE, HOLDS, channel_inputs, check_hold
from pipeline.models.integrate import MODE_SIMULATE, MODE_SSE, MODE_WEIGHTED_SSE, build_kernel

__all__ = [
    "HOLDS",
    "Family",
    "Model",
    "Prepared",
    "check_params",
    "check_signal",
    "check_step",
    "family",
    "mse",
    "mse_from_sse",
]


def check_params(params: np.ndarray, n_params: int) -> tuple[np.ndarray, tuple[int, ...]]:
    """Return ``params`` as a C-contiguous (S, P) float array and the leading shape to restore."""
    arr = np.asarray(params, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != n_params:
        raise ValueError(f"params must have shape (..., {n_params}); got {arr.shape}")
    return np.ascontiguousarray(arr.reshape(-1, n_params)), arr.shape[:-1]


def check_signal(name: str, x: np.ndarray, n: int | None = None) -> np.ndarray:
    """A finite 1-D float array of at least two samples (and length ``n`` when given)."""
    arr = np.ascontiguousarray(np.asarray(x, dtype=float))
    if arr.ndim != 1 or arr.shape[0] < 2:
        raise ValueError(f"{name} must be 1-D with at least 2 samples; got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} samples but the input has {n}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"{name} contains NaN or inf (first at sample {bad}: {arr[bad]})")
    return arr


def check_step(dt: float, substeps: int) -> tuple[float, int]:
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive and finite; got {dt}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer; got {substeps}")
    return float(dt), int(substeps)


def mse_from_sse(sse: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Eq. 8 from a sum of squared errors; a constant reference cannot normalise."""
    var = float(np.var(ref))
    if not var > 0:
        raise ValueError("the reference signal is constant: its variance cannot normalise the MSE")
    out = 100.0 * np.asarray(sse, dtype=float) / (ref.shape[0] * var)
    out[~np.isfinite(out)] = np.inf
    return out


def weighted_norm(ref: np.ndarray, weight: np.ndarray | None) -> float:
    """The denominator of eq. 8 over 100: ``N var(ref)``, or ``sum w (ref - mean_w)^2`` with weights."""
    if weight is None:
        norm = ref.shape[0] * float(np.var(ref))
    else:
        wsum = float(np.sum(weight))
        mean = float(np.sum(weight * ref)) / wsum if wsum > 0 else 0.0
        norm = float(np.sum(weight * (ref - mean) ** 2))
    if not norm > 0:
        raise ValueError(
            "the reference signal is constant over its scored samples: its variance cannot normalise the MSE"
        )
    return norm


def scaled_residuals(ref: np.ndarray, pred: np.ndarray, weight: np.ndarray | None, norm: float) -> np.ndarray:
    """``sqrt(100 w_i / norm) (ref_i - pred_i)`` over the scored samples (``w > 0``; every sample
    with weight 1 when ``weight`` is None), ``(..., n_scored)``: the vector whose sum of squares is
    eq. 8 (``norm`` from :func:`weighted_norm`), the one a least-squares refinement works on."""
    if weight is None:
        return (ref - pred) * np.sqrt(100.0 / norm)
    keep = weight > 0
    return (ref[keep] - pred[..., keep]) * np.sqrt(100.0 * weight[keep] / norm)


def mse(ref: np.ndarray, pred: np.ndarray, weight: np.ndarray | None = None) -> np.ndarray:
    """Eq. 8 for predictions ``pred (..., N)`` against ``ref (N,)`` (weighted when ``weight (N,)``
    is given); ``+inf`` for non-finite rows."""
    ref = np.asarray(ref, dtype=float)
    pred = np.asarray(pred, dtype=float)
    if weight is None:
        with np.errstate(over="ignore", invalid="ignore"):
            sse = np.sum((pred - ref) ** 2, axis=-1)
        return mse_from_sse(np.atleast_1d(sse), ref).reshape(sse.shape)
    w = np.asarray(weight, dtype=float)
    keep = w > 0  # a left-out sample may hold anything, even a diverged prediction
    with np.errstate(over="ignore", invalid="ignore"):
        sse = np.sum(w[keep] * (pred[..., keep] - ref[keep]) ** 2, axis=-1)
    out = np.atleast_1d(100.0 * sse / weighted_norm(ref, w))
    out[~np.isfinite(out)] = np.inf
    return out.reshape(np.shape(sse))


@dataclass(frozen=True)
class Model:
    """A simulator with named parameters.

    Attributes
    ----------
    name : registry name (``model=NAME`` on the command line).
    param_names : parameter order of the last axis of ``params``.
    input_kind, output_kind : the default input kind and readout (the first of ``input_kinds``,
        ``output_kinds``).
    simulate : ``simulate(params, u, dt, *, substeps=1, hold="zoh", **record) -> (..., N)``.
    cost : ``cost(params, u, ref, dt, *, substeps=1, hold="zoh", **record) -> (...)``, eq. 8 in percent.
    input_kinds : the input kinds the model takes (a record's ``input_kind``).
    output_kinds : the output kinds it can read out (a record's ``output_kind`` chooses).
    channels : the input channels its kernel reads at every stage, in order (kinds such as
        ``"force"``, ``"displacement"``, ``"velocity"``, or extra channels such as ``"voltage"``).
    optional : ``((channel, value), ...)``: channels a record may lack, and the constant used then.
    states : names of the integrated states.
    prepare : ``prepare(u, dt, *, ref=None, weight=None, substeps=1, hold="zoh", input_kind=None,
        output_kind=None, channels=None, periodic=False, periods=1, warmup=0) -> Prepared``, or
        None for a model without the prepared path (then :func:`pipeline.objective.summed_cost`
        calls ``cost``).
    min_samples : the shortest record it can be fitted on.
    rate_independent : its output depends on the path of the input, not on its timing (it needs
        no time base: a quasi-static record may carry sample numbers as time).

    The ``**record`` keywords of ``simulate`` and ``cost`` are those of ``prepare`` (``cost`` takes
    ``weight`` and the rest; ``ref`` is positional).
    """

    name: str
    param_names: tuple[str, ...]
    input_kind: str
    output_kind: str
    simulate: Callable[..., np.ndarray]
    cost: Callable[..., np.ndarray]
    input_kinds: tuple[str, ...] = ()
    output_kinds: tuple[str, ...] = ()
    channels: tuple[str, ...] = ()
    optional: tuple[tuple[str, float], ...] = ()
    states: tuple[str, ...] = ()
    prepare: Callable[..., "Prepared"] | None = None
    min_samples: int = 2
    rate_independent: bool = False

    def __post_init__(self) -> None:
        if not self.input_kinds:
            object.__setattr__(self, "input_kinds", (self.input_kind,))
        if not self.output_kinds:
            object.__setattr__(self, "output_kinds", (self.output_kind,))
        if not self.channels:
            object.__setattr__(self, "channels", (self.input_kind,))

    @property
    def n_params(self) -> int:
        return len(self.param_names)

    def check_data(
        self,
        input_kind: str,
        output_kind: str,
        channels: Sequence[str] = (),
        lengths: Mapping[str, int] | None = None,
    ) -> None:
        """Refuse a record this model cannot be fitted on, naming what differs.

        Parameters
        ----------
        input_kind, output_kind : the record's kinds.
        channels : the extra input channels it carries.
        lengths : ``{experiment: samples}`` (each at least :attr:`min_samples`).
        """
        for key, kind, kinds in (
            ("input_kind", input_kind, self.input_kinds),
            ("output_kind", output_kind, self.output_kinds),
        ):
            if kind not in kinds:
                raise ValueError(
                    f"model {self.name!r} takes {key}={' or '.join(map(repr, kinds))} but the dataset "
                    f"has {key}={kind!r}"
                )
        defaults = dict(self.optional)
        for c in self.channels:
            if c == input_kind or c in channels or (input_kind, c) in DERIVABLE or c in defaults:
                continue
            raise ValueError(
                f"model {self.name!r} reads the {c!r} channel, which the dataset lacks (input_kind="
                f"{input_kind!r}, extra inputs: {', '.join(channels) or 'none'}); add it as a data "
                "variable named in the attribute input_channels"
            )
        for label, n in (lengths or {}).items():
            if n < self.min_samples:
                raise ValueError(
                    f"experiment {label!r} has {n} samples; model {self.name!r} needs at least "
                    f"{self.min_samples}"
                )


class Prepared:
    """One record made ready for repeated evaluation: validated once, its inputs at the RK4 stage
    times, its reference, weights and normaliser computed once. The DE cost calls :meth:`cost`.

    Attributes
    ----------
    n_samples : samples of the record (the output of :meth:`simulate`).
    n_simulated : samples simulated (``periods`` times ``n_samples`` for a periodic record).
    norm : the denominator of eq. 8 over 100.
    """

    def __init__(
        self, fam: "Family", us, st, h, substeps, which, ref, weight, n_samples, norm, fast=None
    ) -> None:
        self.family = fam
        #: ``(u, dt)`` when the family's hand-written SSE kernel serves this record (zero-order
        #: hold, one channel, first output kind, unweighted), else None
        self.fast = fast
        self.us = us
        self.st = st
        self.h = h
        self.substeps = substeps
        self.which = which
        self.ref = ref
        self.weight = weight
        self.n_samples = n_samples
        self.n_simulated = us.shape[0]
        self.norm = norm
        #: the weight of the scored samples (their count when unweighted)
        self.wsum = float(self.n_simulated if weight is None else np.sum(weight))
        self.mode = MODE_SSE if weight is None else MODE_WEIGHTED_SSE
        self._none_1d = np.empty(0)
        self._none_2d = np.empty((0, 0))

    def _padded(self, params: np.ndarray) -> tuple[np.ndarray, int, tuple[int, ...]]:
        """``params (..., P)`` as ``(S_padded, P)`` rows, padded to whole vectors with copies of the
        last member (valid, same cost; sliced away after), the member count and the leading shape."""
        fam = self.family
        arr = np.asarray(params, dtype=float)
        if arr.ndim == 0 or arr.shape[-1] != fam.n_params:
            raise ValueError(f"params must have shape (..., {fam.n_params}); got {arr.shape}")
        lead = arr.shape[:-1]
        flat = arr.reshape(-1, fam.n_params)
        n = flat.shape[0]
        pad = -n % _kernels.LANES
        if pad:
            padded = np.empty((n + pad, fam.n_params))
            padded[:n] = flat
            padded[n:] = flat[-1]
            flat = padded
        return flat, n, lead

    def _table(self, params: np.ndarray) -> tuple[np.ndarray, int, tuple[int, ...]]:
        flat, n, lead = self._padded(params)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # wild members give inf
            q = self.family.table(flat, self.h)
        if not q.flags.c_contiguous:
            q = np.ascontiguousarray(q)
        return q, n, lead

    def simulate_all(self, params: np.ndarray) -> np.ndarray:
        """The output over every simulated sample, ``(..., n_simulated)``; ``+inf`` after a divergence."""
        q, n, lead = self._table(params)
        out = np.empty((self.n_simulated, q.shape[1]))
        sse = np.empty(q.shape[1])
        dead = np.empty(q.shape[1], dtype=np.int64)
        self.family.kernel(
            q,
            self.st,
            self.us,
            self._none_1d,
            self._none_1d,
            self.h,
            self.substeps,
            self.which,
            MODE_SIMULATE,
            out,
            sse,
            dead,
        )
        return np.ascontiguousarray(out[:, :n].T).reshape(*lead, self.n_simulated)

    def simulate(self, params: np.ndarray) -> np.ndarray:
        """The output at the record's own samples (the last period of a periodic record), ``(..., N)``."""
        return self.simulate_all(params)[..., self.n_simulated - self.n_samples :]

    def sse(self, params: np.ndarray) -> np.ndarray:
        """The (weighted) sum of squared errors of every member, no trajectory stored; ``+inf``
        where the simulation diverges."""
        if self.fast is not None:
            return self._fast_sse(params)
        q, n, lead = self._table(params)
        sse = np.empty(q.shape[1])
        dead = np.empty(q.shape[1], dtype=np.int64)
        self.family.kernel(
            q,
            self.st,
            self.us,
            self.ref,
            self._none_1d if self.weight is None else self.weight,
            self.h,
            self.substeps,
            self.which,
            self.mode,
            self._none_2d,
            sse,
            dead,
        )
        return sse[:n].reshape(lead)

    def _fast_sse(self, params: np.ndarray) -> np.ndarray:
        flat, n, lead = self._padded(params)
        pt = np.ascontiguousarray(flat.T)
        sse = np.empty(pt.shape[1])
        u, dt = self.fast
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            self.family.fast_sse(pt, u, self.ref, dt, self.substeps, sse)
        return sse[:n].reshape(lead)

    def cost(self, params: np.ndarray) -> np.ndarray:
        """Eq. 8 in percent of every member of ``params (..., P)``; ``+inf`` where it diverges."""
        out = np.atleast_1d(100.0 * self.sse(params) / self.norm)
        out[~np.isfinite(out)] = np.inf
        return out.reshape(np.shape(params)[:-1])

    def residuals(self, params: np.ndarray) -> np.ndarray:
        """Scaled residuals over the scored samples, ``(..., n_scored)``, whose sum of squares is
        :meth:`cost`: ``sqrt(100 w_i / norm) (ref_i - y_i)`` (the vector a least-squares
        refinement works on)."""
        return scaled_residuals(self.ref, self.simulate_all(params), self.weight, self.norm)

    def score(self, params: np.ndarray) -> tuple[float, float, float]:
        """``(mse, fit_percent, rmse)`` of one parameter vector over the scored samples: eq. 8, the
        fit ``100 (1 - NRMSE)`` of ``compare``-style reports (``NRMSE = sqrt(mse / 100)``) and the
        weighted RMS error in output units, ``sqrt(sum w e^2 / sum w)``; ``(inf, -inf, inf)``
        when the simulation diverges."""
        sse = float(self.sse(np.asarray(params, dtype=float)[None])[0])
        value = 100.0 * sse / self.norm
        if not np.isfinite(value):
            return np.inf, -np.inf, np.inf
        return value, float(100.0 * (1.0 - np.sqrt(value / 100.0))), float(np.sqrt(sse / self.wsum))


def _identity_table(params: np.ndarray, h: float) -> np.ndarray:
    return params.T


class Family:
    """A model family: its declaration and the prepared-record machinery (see :func:`family`)."""

    def __init__(
        self,
        name: str,
        params: Sequence[str],
        *,
        states: Sequence[str],
        inputs: Sequence[str],
        outputs: Sequence[str],
        readout: Callable,
        channels: Sequence[str] | None = None,
        optional: Mapping[str, float] | None = None,
        rhs: Callable | None = None,
        step: Callable | None = None,
        init: Callable | None = None,
        table: Callable[[np.ndarray, float], np.ndarray] | None = None,
        min_samples: int = 2,
        rate_independent: bool = False,
        fast_sse: Callable | None = None,
    ) -> None:
        self.name = name
        self.fast_sse = fast_sse
        self.param_names = tuple(params)
        self.n_params = len(self.param_names)
        self.states = tuple(states)
        self.input_kinds = tuple(inputs)
        self.output_kinds = tuple(outputs)
        self.channels = tuple(channels) if channels is not None else (self.input_kinds[0],)
        self.optional = dict(optional or {})
        self.table = table or _identity_table
        self.kernel = build_kernel(
            name, len(self.states), len(self.channels), readout, rhs=rhs, step=step, init=init
        )
        self.model = Model(
            name,
            self.param_names,
            self.input_kinds[0],
            self.output_kinds[0],
            self.simulate,
            self.cost,
            input_kinds=self.input_kinds,
            output_kinds=self.output_kinds,
            channels=self.channels,
            optional=tuple(self.optional.items()),
            states=self.states,
            prepare=self.prepare,
            min_samples=min_samples,
            rate_independent=rate_independent,
        )

    def prepare(
        self,
        u: np.ndarray,
        dt: float,
        *,
        ref: np.ndarray | None = None,
        weight: np.ndarray | None = None,
        substeps: int = 1,
        hold: str = "zoh",
        input_kind: str | None = None,
        output_kind: str | None = None,
        channels: Mapping[str, np.ndarray] | None = None,
        periodic: bool = False,
        periods: int = 1,
        warmup: int = 0,
    ) -> Prepared:
        """Validate one record and compute what every later evaluation shares.

        Parameters
        ----------
        u : (N,) the input, of kind ``input_kind`` (default: the model's first input kind).
        dt : sample interval.
        ref : (N,) the reference the cost compares with (None: simulation only).
        weight : (N,) sample weights ``>= 0`` of the cost (None: every sample counts once).
        substeps : RK4 steps per sample.
        hold : the input between samples, one of :data:`~pipeline.models.inputs.HOLDS`.
        input_kind, output_kind : the record's kinds; ``output_kind`` chooses the readout.
        channels : extra input channels ``{name: (N,)}`` (a damper's command voltage; a given
            velocity beside a displacement input, used instead of deriving it).
        periodic, periods : the record is one period of a periodic steady state: simulate
            ``periods`` periods from rest and compare the last.
        warmup : samples at the start of the simulated record left out of the cost.
        """
        u = check_signal("u", u)
        n = u.shape[0]
        dt, substeps = check_step(dt, substeps)
        hold = check_hold(hold)
        input_kind = self.input_kinds[0] if input_kind is None else input_kind
        output_kind = self.output_kinds[0] if output_kind is None else output_kind
        extra = {str(k): check_signal(str(k), v, n) for k, v in (channels or {}).items()}
        self.model.check_data(input_kind, output_kind, tuple(extra), {"record": n})
        if isinstance(periods, bool) or int(periods) != periods or periods < 1:
            raise ValueError(f"periods must be a positive integer; got {periods!r}")
        periods = int(periods) if periodic else 1
        m = n * periods
        if isinstance(warmup, bool) or int(warmup) != warmup or not 0 <= warmup < m - 1:
            raise ValueError(f"warmup must be an integer from 0 to {m - 2} samples; got {warmup!r}")
        us = np.empty((m, len(self.channels)))
        st = np.empty(((m - 1) * substeps, 3, len(self.channels)))
        for c, name in enumerate(self.channels):
            if name == input_kind:
                source, op = u, "value"
            elif name in extra:
                source, op = extra[name], "value"
            elif (input_kind, name) in DERIVABLE:
                source, op = u, DERIVABLE[(input_kind, name)]
            else:  # an optional channel the record lacks (check_data refused the others)
                us[:, c] = self.optional[name]
                st[:, :, c] = self.optional[name]
                continue
            us[:, c], st[:, :, c] = channel_inputs(
                source, dt, substeps, hold, operation=op, periodic=periodic, periods=periods
            )
        norm = 0.0
        w = None
        if ref is not None:
            ref = check_signal("ref", ref, n)
            if weight is not None:
                w = np.ascontiguousarray(np.asarray(weight, dtype=float))
                if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0) or not w.sum() > 0:
                    raise ValueError(
                        f"weight must be ({n},) finite, >= 0 and not all zero; got shape {w.shape}"
                    )
            if periodic and periods > 1:
                ref = np.tile(ref, periods)
                w = np.concatenate([np.zeros(m - n), np.ones(n) if w is None else w])
            if warmup:
                w = np.ones(m) if w is None else w.copy()
                w[:warmup] = 0.0
            if w is not None and np.all(w == 1.0):
                w = None  # every sample once: the unweighted sum, exactly as without weights
            norm = weighted_norm(ref, w)
        which = self.output_kinds.index(output_kind)
        fast = None
        if (
            self.fast_sse is not None
            and ref is not None
            and hold == "zoh"
            and w is None
            and which == 0
            and self.channels == (input_kind,)
            and m == n
        ):
            fast = (np.ascontiguousarray(u), dt)
        return Prepared(self, us, st, dt / substeps, substeps, which, ref, w, n, norm, fast)

    def simulate(
        self, params: np.ndarray, u: np.ndarray, dt: float, *, substeps: int = 1, hold: str = "zoh", **record
    ) -> np.ndarray:
        """The output ``(..., N)`` of every member of ``params (..., P)`` (see :meth:`prepare`);
        ``+inf`` after a divergence."""
        return self.prepare(u, dt, substeps=substeps, hold=hold, **record).simulate(params)

    def cost(
        self,
        params: np.ndarray,
        u: np.ndarray,
        ref: np.ndarray,
        dt: float,
        *,
        substeps: int = 1,
        hold: str = "zoh",
        **record,
    ) -> np.ndarray:
        """Eq. 8 in percent of every member against ``ref``, no trajectory stored; ``+inf`` where
        the simulation diverges."""
        return self.prepare(u, dt, ref=ref, substeps=substeps, hold=hold, **record).cost(params)


def family(
    name: str,
    params: Sequence[str],
    *,
    states: Sequence[str],
    inputs: Sequence[str],
    outputs: Sequence[str],
    readout: Callable,
    channels: Sequence[str] | None = None,
    optional: Mapping[str, float] | None = None,
    rhs: Callable | None = None,
    step: Callable | None = None,
    init: Callable | None = None,
    table: Callable[[np.ndarray, float], np.ndarray] | None = None,
    min_samples: int = 2,
    rate_independent: bool = False,
    fast_sse: Callable | None = None,
) -> Model:
    """Declare a model family; its module exports the result as ``MODEL`` (or several as ``MODELS``).

    Parameters
    ----------
    name : registry name (``model=NAME``; ``conf/model/NAME.yaml`` holds its box).
    params : parameter names, the order of ``params (..., P)``.
    states : state names; every state starts at zero unless ``init`` is given.
    inputs : the input kinds it takes; the first is the default.
    outputs : the output kinds ``readout`` gives, in the order of its ``which`` argument; the
        first is the default.
    readout : ``readout(y, u, q, m, which) -> float`` (see :mod:`pipeline.models.integrate`).
    channels : the channels the kernel reads (default: the first input kind alone). A motion-driven
        family reads ``("displacement", "velocity")`` and takes either as input: the other is
        derived (:mod:`pipeline.models.inputs`).
    optional : ``{channel: value}`` for channels a record may lack (a damper's voltage).
    rhs, step, init : the dynamics (exactly one of ``rhs`` and ``step``).
    table : ``table(params (S, P), h) -> (R, S)``, the rows the kernel reads as ``q`` (default
        ``params.T``); computed once per evaluation, for constants such as ``1 / m``.
    min_samples : the shortest record it can be fitted on.
    rate_independent : see :class:`Model`.
    fast_sse : optional hand-written ``fast_sse(pt (P, S), u (N,), ref (N,), dt, substeps, sse (S,))``
        for the commonest case, the one a sweep's runs evaluate millions of times: the input held
        over each sample, one input channel, the first output kind, every sample scored once. It
        must give the generated kernel's SSE to rounding (a test compares them); the generated
        kernel serves every other case.
    """
    return Family(
        name,
        params,
        states=states,
        inputs=inputs,
        outputs=outputs,
        readout=readout,
        channels=channels,
        optional=optional,
        rhs=rhs,
        step=step,
        init=init,
        table=table,
        min_samples=min_samples,
        rate_independent=rate_independent,
        fast_sse=fast_sse,
    ).model
