"""Measured (or simulated) input/output records in the project's dataset layout: load, validate, save.

Layout (README, "Datasets"), an :class:`xarray.Dataset` with

- dims ``experiment`` and ``time``;
- data variables ``input (experiment, time)`` and ``output (experiment, time)``, float;
- coords ``experiment`` (unique string labels such as ``"low"``, ``"high"``), ``time`` in seconds,
  uniform with step ``1 / fs``: ``time[i] = time[0] + i / fs``;
- attrs ``fs`` (Hz), ``input_kind`` (one of :data:`INPUT_KINDS`) and ``output_kind`` (one of
  :data:`OUTPUT_KINDS`): the kinds some registered model takes (:func:`pipeline.models.kinds`).

Optional parts of the layout:

- **extra input channels** (a damper's command voltage; a recorded velocity beside a
  displacement input): data variables ``NAME (experiment, time)`` named in the attribute
  ``input_channels``, a comma-separated string (``"voltage"``, ``"velocity,voltage"``); names are
  Python identifiers other than the layout's own (:data:`RESERVED`). A model reads the channels it
  declares (:attr:`pipeline.models.base.Model.channels`) and ignores the others.
- **sample weights** ``weight (experiment, time)``: finite and ``>= 0`` within each experiment,
  not all zero; 0 leaves a sample out of the cost (a clipped sample, a window), the eq. 8 cost
  becomes the weighted sum over the weighted variance (:mod:`pipeline.models.base`). Several
  experiments may be views of one record with different weights (fit the first 60 %, score the
  rest, both simulated from the record's start): :func:`window_views` makes them.
- **the input hold** ``input_hold``, an attribute, one of
  :data:`pipeline.models.inputs.HOLDS`: how the record's input is best reconstructed between samples,
  declared by a loader that knows how the record was measured (``"bandlimited"`` for an
  anti-aliased record of a continuous signal). ``data.input_hold=auto`` (the default for a file)
  takes it (:func:`resolve_hold`); a dataset that declares none is held (``"zoh"``).
- **periodic experiments** ``periodic (experiment)``, a boolean coordinate: the experiment is one
  period of a periodic steady state. It is simulated over ``data.periods`` periods from rest and
  compared on the last, so its MSE and fit are steady-state figures.

**Experiments of different lengths.** One ``time`` axis serves every experiment, so a shorter
experiment is padded with NaN after its end, and an integer coordinate ``n_samples (experiment)``
records each experiment's length. Every experiment starts at ``time[0]`` (models start from zero
initial conditions at the first sample, so an experiment's clock is relative to its own start). The
rules the validator enforces:

- samples ``[0, n_samples)`` of ``input`` and ``output`` are finite (no NaN, no inf);
- samples ``[n_samples, len(time))`` are NaN in both (the padding; a number there would mean a
  wrong ``n_samples`` and would be silently dropped, so it is refused);
- ``2 <= n_samples <= len(time)`` (a model needs at least two samples).

``n_samples`` is optional in a file: when absent every experiment spans the whole ``time`` axis (so
the data must be finite everywhere); :func:`load` and :func:`make_dataset` always add it, so code
downstream can rely on it. Use :func:`experiment_arrays` to get each record trimmed to its length.

**CSV.** Columns ``experiment,time,input,output``, one row per sample, rows of an experiment in
time order; experiments may be interleaved and may have different lengths (no padding rows: an
experiment simply has fewer rows). Optional columns ``weight`` and ``periodic`` (``true``/``false``
or ``1``/``0``, the same on every row of an experiment), and one column per extra input channel;
any other columns are ignored. A CSV cannot carry attributes, so :func:`load` takes
``input_kind=``, ``output_kind=`` and ``input_channels=`` (the channel columns); ``fs`` is inferred
from the time column unless given as ``fs=``. Every experiment's time column must start at the same
time and step by
``1 / fs``; an inferred ``fs`` is the shortest decimal within 1e-12 of the estimate, so that 200 Hz
reads back as 200.0 (:func:`_snap_fs`). A CSV written by :func:`save` holds only those four columns:
other coords and attrs (units, source) are lost.

Time tolerance: a time stamp may be off its nominal ``time[0] + i / fs`` by at most
:data:`TIME_TOL` of a sample interval plus :data:`TIME_ULPS` units in the last place of the largest
time stamp, which accepts times printed with rounding and float time stamps far from zero (epoch
seconds at 10 kHz carry only about 2e-7 s of precision, 2e-3 of a sample), and refuses any jitter
or a wrong ``fs`` that matters for a model whose input is held over each sample.

**Fit for identification** (:func:`check_identifiable`, run by a sweep before any store exists):
a valid layout can still hold a record nothing can be identified from. The rules, per experiment:
the output varies over the scored samples (a constant output cannot normalise eq. 8); the input
varies (a constant input, all-zero included, leaves a model at rest or gives it one step); every
value has a magnitude of at most :data:`MAX_MAGNITUDE` and the output's spread at least
:data:`MIN_SPREAD` (squares of larger values overflow the cost, of smaller ones underflow its
normaliser, and states of that size look like a divergence to the kernels). Labels are kept as
given (any non-empty unique strings).

Every problem raises a ``ValueError`` naming the key and the bad value before anything is built or
written.
"""

import warnings
from collections.abc import Iterable, Mapping
from numbers import Real
from pathlib import Path
from typing import NamedTuple

import numpy as np
import xarray as xr

from pipeline.models.inputs import HOLDS

#: largest allowed deviation of a time stamp from ``time[0] + i / fs``, as a fraction of ``1 / fs``
TIME_TOL = 1e-3
#: ... plus this many units in the last place of the largest time stamp (float precision)
TIME_ULPS = 2
#: largest magnitude of any value (the cost squares and sums them; kernel states of 1e100 diverge)
MAX_MAGNITUDE = 1e75
#: smallest standard deviation of an output over its scored samples (its variance must not underflow)
MIN_SPREAD = 1e-75
#: names an extra input channel cannot take
RESERVED = ("input", "output", "weight", "periodic", "time", "experiment", "n_samples")
#: file extensions :func:`load` and :func:`save` understand
EXTENSIONS = (".zarr", ".nc", ".csv")
CSV_COLUMNS = ("experiment", "time", "input", "output")
DATA_VARS = ("input", "output")
#: the attribute in which a dataset declares its input hold (:func:`resolve_hold`)
HOLD_ATTR = "input_hold"
#: ``data.input_hold`` that takes the dataset's declared hold
AUTO_HOLD = "auto"


def __getattr__(name: str) -> tuple[str, ...]:
    # the kinds are the registry's (a family declares them), so they are looked up when asked for
    if name in ("INPUT_KINDS", "OUTPUT_KINDS"):
        from pipeline.models import kinds

        return kinds()[0 if name == "INPUT_KINDS" else 1]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class Record(NamedTuple):
    """One experiment's arrays as a model takes them (:func:`records`).

    ``label, input, output`` first, so code that reads ``(label, u, y)`` keeps working.
    """

    label: str
    input: np.ndarray
    output: np.ndarray
    channels: Mapping[str, np.ndarray] = {}
    weight: np.ndarray | None = None
    periodic: bool = False


# --------------------------------------------------------------------------------------------------
# validation


def _show(x: object) -> str:
    """``repr`` for messages, numpy scalars as plain Python values (``0.5``, not ``np.float64(0.5)``)."""
    return repr(x.item() if isinstance(x, np.generic) else x)


def check_kinds(input_kind: object, output_kind: object) -> None:
    """Refuse an input or output kind no registered model takes (:data:`INPUT_KINDS` /
    :data:`OUTPUT_KINDS`)."""
    from pipeline.models import kinds

    inputs, outputs = kinds()
    if input_kind not in inputs:
        raise ValueError(f"unknown input_kind {_show(input_kind)}; expected one of {', '.join(inputs)}")
    if output_kind not in outputs:
        raise ValueError(f"unknown output_kind {_show(output_kind)}; expected one of {', '.join(outputs)}")


def _check_fs(fs: object) -> float:
    # bool is a Real in Python; fs=True is a bug, not 1 Hz
    if isinstance(fs, bool) or not isinstance(fs, Real) or not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs must be a positive finite number of Hz; got {_show(fs)}")
    return float(fs)


def time_tolerance(t: np.ndarray, fs: float) -> float:
    """How far a time stamp may be off ``t[0] + i / fs``: :data:`TIME_TOL` of a sample plus
    :data:`TIME_ULPS` units in the last place of the largest stamp (module docstring)."""
    return TIME_TOL / fs + TIME_ULPS * float(np.spacing(np.max(np.abs(t)))) if t.size else TIME_TOL / fs


def _check_time(t: np.ndarray, fs: float, where: str) -> None:
    """``t`` (N,) must be finite and equal ``t[0] + i / fs`` within :func:`time_tolerance`."""
    dt = 1.0 / fs
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        j = int(bad[0])
        raise ValueError(f"{where} is {t[j]} at sample {j}; time must be finite")
    tol = time_tolerance(t, fs)
    if t.size < 2:
        return
    step = np.diff(t)
    off = np.abs(step - dt)
    if np.all(np.abs(step - step[0]) <= tol) and off[0] > tol:
        # uniform, but not at 1/fs: the time axis and fs disagree
        implied = f"{1.0 / float(step[0])!r} Hz" if step[0] != 0 else "no rate: time stands still"
        raise ValueError(
            f"{where} does not match fs: its step is {_show(step[0])} s but 1/fs = {_show(dt)} s "
            f"(fs = {_show(fs)} Hz; time implies {implied})"
        )
    big = np.flatnonzero(off > tol)
    if big.size:
        j = int(big[0]) + 1
        raise ValueError(
            f"{where} is not uniform: the step into sample {j} (time {_show(t[j])} s) is "
            f"{_show(step[j - 1])} s, expected 1/fs = {_show(dt)} s "
            f"(off by {step[j - 1] - dt:.3g} s; fs = {_show(fs)} Hz)"
        )
    # each step within tolerance can still add up to a drift from 1/fs
    drift = t - (t[0] + np.arange(t.size) / fs)
    j = int(np.argmax(np.abs(drift)))
    if abs(drift[j]) > tol:
        raise ValueError(
            f"{where} drifts from fs: at sample {j} it is {_show(t[j])} s, expected {_show(t[0] + j / fs)} s "
            f"from fs = {_show(fs)} Hz (off by {drift[j]:.3g} s)"
        )


def _labels(ds: xr.Dataset) -> np.ndarray:
    labels = ds["experiment"].values
    if labels.ndim != 1:
        raise ValueError(f"coordinate 'experiment' must be 1-D; got shape {labels.shape}")
    for lab in labels:
        if not isinstance(lab, str):
            raise ValueError(
                f"experiment labels must be strings; got {_show(lab)} ({type(lab).__name__}) in 'experiment'"
            )
        if lab == "":
            raise ValueError("experiment labels must be non-empty strings; got '' in 'experiment'")
    uniq, counts = np.unique(labels.astype(str), return_counts=True)
    if np.any(counts > 1):
        raise ValueError(f"experiment labels must be unique; {_show(str(uniq[counts > 1][0]))} repeats")
    return labels


def _n_samples(ds: xr.Dataset, n_time: int) -> np.ndarray:
    if "n_samples" not in ds.variables:
        return np.full(ds.sizes["experiment"], n_time, dtype=np.int64)
    ns = ds["n_samples"]
    if ns.dims != ("experiment",):
        raise ValueError(f"n_samples must have dims ('experiment',); got {ns.dims}")
    if not np.issubdtype(ns.dtype, np.integer):
        raise ValueError(f"n_samples must be integers; got dtype {ns.dtype}")
    values = ns.values.astype(np.int64)
    for lab, n in zip(ds["experiment"].values, values, strict=True):
        if not 2 <= n <= n_time:
            raise ValueError(
                f"n_samples of experiment {_show(str(lab))} is {int(n)}; it must be between 2 and "
                f"len(time) = {n_time}"
            )
    return values


def validate(ds: xr.Dataset) -> xr.Dataset:
    """Check that ``ds`` follows the dataset layout (module docstring) and return it unchanged.

    Parameters
    ----------
    ds : the dataset to check.

    Returns
    -------
    ``ds`` itself.

    Raises
    ------
    ValueError
        naming the key and the bad value: a missing variable, coordinate or attribute; wrong dims;
        an unknown ``input_kind`` / ``output_kind``; a bad ``fs``; non-string or repeated labels;
        non-uniform time or time not matching ``fs`` (where and by how much); a bad ``n_samples``;
        NaN or inf in the data (variable, experiment and sample) or a value in the padding.
    """
    if not isinstance(ds, xr.Dataset):
        raise TypeError(f"expected an xarray.Dataset; got {type(ds).__name__}")
    missing = [f"data variable {_show(v)}" for v in DATA_VARS if v not in ds.data_vars]
    missing += [f"coordinate {_show(c)}" for c in ("experiment", "time") if c not in ds.coords]
    missing += [f"attribute {_show(a)}" for a in ("fs", "input_kind", "output_kind") if a not in ds.attrs]
    if missing:
        raise ValueError(f"dataset is missing {', '.join(missing)} (see pipeline.data for the layout)")
    for v in DATA_VARS:
        if ds[v].dims != ("experiment", "time"):
            raise ValueError(f"{_show(v)} must have dims ('experiment', 'time'); got {ds[v].dims}")
        dtype = ds[v].dtype
        if not (np.issubdtype(dtype, np.floating) or np.issubdtype(dtype, np.integer)):
            raise ValueError(f"{_show(v)} must hold real numbers; got dtype {dtype}")
    check_kinds(ds.attrs["input_kind"], ds.attrs["output_kind"])
    if HOLD_ATTR in ds.attrs and ds.attrs[HOLD_ATTR] not in HOLDS:
        bad = ds.attrs[HOLD_ATTR]
        raise ValueError(f"attribute {HOLD_ATTR!r} = {bad!r} is not one of {', '.join(HOLDS)}")
    fs = _check_fs(ds.attrs["fs"])
    labels = _labels(ds)
    if labels.size == 0:
        raise ValueError("dataset has no experiment (the 'experiment' coordinate is empty)")
    if ds["time"].dims != ("time",):
        raise ValueError(f"coordinate 'time' must have dims ('time',); got {ds['time'].dims}")
    t = np.asarray(ds["time"].values)
    if not (np.issubdtype(t.dtype, np.floating) or np.issubdtype(t.dtype, np.integer)):
        raise ValueError(f"coordinate 'time' must be in seconds (float); got dtype {t.dtype}")
    if t.size < 2:
        raise ValueError(f"'time' has {t.size} sample(s); a model needs at least 2")
    _check_time(t.astype(float), fs, "'time'")
    n = _n_samples(ds, t.size)
    _check_channels(ds, labels, n, t)
    for v in DATA_VARS:
        values = np.asarray(ds[v].values, dtype=float)
        for e, lab in enumerate(labels):
            seg = values[e, : n[e]]
            bad = np.flatnonzero(~np.isfinite(seg))
            if bad.size:
                j = int(bad[0])
                hint = (
                    "; experiments of different lengths record them in an 'n_samples (experiment)' "
                    "coordinate and pad with NaN after the end"
                    if "n_samples" not in ds.variables and np.isnan(seg[j])
                    else ""
                )
                raise ValueError(
                    f"{_show(v)} is {seg[j]} in experiment {_show(lab)} at sample {j} "
                    f"(time {_show(t[j])} s); the data must be finite{hint}"
                )
            pad = np.flatnonzero(~np.isnan(values[e, n[e] :]))
            if pad.size:
                j = int(pad[0]) + int(n[e])
                raise ValueError(
                    f"{_show(v)} of experiment {_show(lab)} is {values[e, j]} at sample {j}, past its length "
                    f"n_samples = {int(n[e])}: samples after the end must be NaN padding"
                )
    _check_weight(ds, labels, n, t)
    _check_periodic(ds)
    return ds


def input_channels(ds: xr.Dataset) -> tuple[str, ...]:
    """The extra input channels a dataset declares (attribute ``input_channels``), checked."""
    raw = ds.attrs.get("input_channels", "")
    if not isinstance(raw, str):
        raise ValueError(f"attribute input_channels must be a comma-separated string; got {_show(raw)}")
    names = tuple(c.strip() for c in raw.split(",") if c.strip())
    for c in names:
        if not c.isidentifier() or c in RESERVED:
            raise ValueError(
                f"input_channels names {_show(c)}: a channel name must be an identifier other than "
                f"{', '.join(RESERVED)}"
            )
        if names.count(c) > 1:
            raise ValueError(f"input_channels names {_show(c)} twice")
        if c not in ds.data_vars:
            raise ValueError(
                f"input_channels names {_show(c)} but the dataset has no data variable {_show(c)}"
            )
    return names


def _check_weight(ds: xr.Dataset, labels: np.ndarray, n: np.ndarray, t: np.ndarray) -> None:
    if "weight" not in ds.variables:
        return
    if ds["weight"].dims != ("experiment", "time"):
        raise ValueError(f"'weight' must have dims ('experiment', 'time'); got {ds['weight'].dims}")
    w = np.asarray(ds["weight"].values, dtype=float)
    for e, lab in enumerate(labels):
        seg = w[e, : n[e]]
        bad = np.flatnonzero(~(np.isfinite(seg) & (seg >= 0)))
        if bad.size:
            j = int(bad[0])
            raise ValueError(
                f"'weight' is {seg[j]} in experiment {_show(lab)} at sample {j} (time {_show(t[j])} s); "
                "weights must be finite and >= 0"
            )
        if not seg.sum() > 0:
            raise ValueError(
                f"'weight' of experiment {_show(lab)} is zero everywhere: nothing would be scored"
            )


def _check_periodic(ds: xr.Dataset) -> None:
    if "periodic" not in ds.variables:
        return
    p = ds["periodic"]
    if p.dims != ("experiment",) or p.dtype != bool:
        raise ValueError(
            f"'periodic' must be a boolean coordinate along 'experiment'; got {p.dims} {p.dtype}"
        )


def _check_channels(ds: xr.Dataset, labels: np.ndarray, n: np.ndarray, t: np.ndarray) -> None:
    for c in input_channels(ds):
        if ds[c].dims != ("experiment", "time"):
            raise ValueError(f"{_show(c)} must have dims ('experiment', 'time'); got {ds[c].dims}")
        values = np.asarray(ds[c].values, dtype=float)
        for e, lab in enumerate(labels):
            bad = np.flatnonzero(~np.isfinite(values[e, : n[e]]))
            if bad.size:
                j = int(bad[0])
                raise ValueError(
                    f"{_show(c)} is {values[e, j]} in experiment {_show(lab)} at sample {j} "
                    f"(time {_show(t[j])} s); the data must be finite"
                )


# --------------------------------------------------------------------------------------------------
# building


def _real_1d(name: str, lab: str, a: object, n: int | None = None) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != 1 or arr.shape[0] < 2:
        raise ValueError(
            f"{name} of experiment {_show(lab)} must be 1-D with at least 2 samples; got shape {arr.shape}"
        )
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name} of experiment {_show(lab)} must hold real numbers; got dtype {arr.dtype}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"experiment {_show(lab)} has {n} input samples but {arr.shape[0]} {name} samples")
    return arr.astype(float)


def make_dataset(
    inputs: Mapping[str, np.ndarray],
    outputs: Mapping[str, np.ndarray],
    fs: float,
    input_kind: str,
    output_kind: str,
    *,
    attrs: Mapping[str, object] | None = None,
    channels: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    weights: Mapping[str, np.ndarray] | None = None,
    periodic: Mapping[str, bool] | Iterable[str] | None = None,
) -> xr.Dataset:
    """Build a validated dataset from per-experiment records.

    Parameters
    ----------
    inputs, outputs : ``{label: (N_e,) array}`` with the same labels; the order of ``inputs`` is the
        order of the ``experiment`` coordinate. ``inputs[label]`` and ``outputs[label]`` must have
        the same length ``N_e >= 2``; lengths may differ between experiments.
    fs : sampling rate in Hz; ``time = arange(max N_e) / fs``.
    input_kind, output_kind : see :data:`INPUT_KINDS`, :data:`OUTPUT_KINDS`.
    attrs : extra attributes (units, source, ...), plain str or numbers so that NetCDF can hold them.
    channels : extra input channels ``{name: {label: (N_e,) array}}``, every experiment in each
        (listed in the attribute ``input_channels``).
    weights : sample weights ``{label: (N_e,) array}``; experiments left out weigh 1 everywhere.
    periodic : the experiments that are one period of a periodic steady state (labels, or
        ``{label: bool}``).

    Returns
    -------
    The dataset, padded with NaN after each experiment's end, with ``n_samples (experiment)``.
    """
    check_kinds(input_kind, output_kind)
    fs = _check_fs(fs)
    if set(inputs) != set(outputs):
        raise ValueError(
            f"inputs and outputs must have the same experiment labels; only in inputs: "
            f"{sorted(set(inputs) - set(outputs))}, only in outputs: {sorted(set(outputs) - set(inputs))}"
        )
    if not inputs:
        raise ValueError("no experiment given (inputs is empty)")
    labels = list(inputs)
    for lab in labels:
        if not isinstance(lab, str) or not lab:
            raise ValueError(f"experiment labels must be non-empty strings; got {_show(lab)}")
    records = []
    for lab in labels:
        u = _real_1d("input", lab, inputs[lab])
        y = np.asarray(outputs[lab])
        _real_1d("output", lab, y)
        if u.shape != y.shape:
            raise ValueError(
                f"experiment {_show(lab)} has {u.shape[0]} input samples but {y.shape[0]} output samples"
            )
        records.append((u, y.astype(float)))
    n = np.array([u.shape[0] for u, _ in records], dtype=np.int64)
    n_time = int(n.max())

    def padded(per_label: Mapping[str, np.ndarray], name: str, fill: float = np.nan) -> np.ndarray:
        out = np.full((len(labels), n_time), np.nan)
        for e, lab in enumerate(labels):
            out[e, : n[e]] = _real_1d(name, lab, per_label[lab], int(n[e])) if lab in per_label else fill
        return out

    variables = {
        "input": padded({lab: r[0] for lab, r in zip(labels, records, strict=True)}, "input"),
        "output": padded({lab: r[1] for lab, r in zip(labels, records, strict=True)}, "output"),
    }
    channel_names = list(channels or {})
    for c in channel_names:
        missing = [lab for lab in labels if lab not in channels[c]]
        if missing:
            raise ValueError(f"channel {_show(c)} lacks experiment(s) {missing}")
        variables[c] = padded(channels[c], c)
    unknown = sorted((set(weights or {}) | set(periodic or ())) - set(labels))
    if unknown:
        raise ValueError(
            f"weights or periodic name unknown experiment(s) {unknown}; the experiments are {labels}"
        )
    if weights:
        variables["weight"] = padded(weights, "weight", fill=1.0)
    coords = {
        "experiment": np.array(labels, dtype=str),
        "time": np.arange(n_time) / fs,
        "n_samples": ("experiment", n),
    }
    if periodic:
        flags = periodic if isinstance(periodic, Mapping) else dict.fromkeys(periodic, True)
        coords["periodic"] = ("experiment", np.array([bool(flags.get(lab, False)) for lab in labels]))
    all_attrs = {**(attrs or {}), "fs": fs, "input_kind": input_kind, "output_kind": output_kind}
    if channel_names:
        all_attrs["input_channels"] = ",".join(channel_names)
    ds = xr.Dataset(
        {v: (("experiment", "time"), a) for v, a in variables.items()}, coords=coords, attrs=all_attrs
    )
    return validate(ds)


def _wanted(ds: xr.Dataset, labels: str | Iterable[str] | None) -> tuple[list[str], list[str]]:
    known = [str(lab) for lab in ds["experiment"].values]
    if labels is None:
        wanted = known
    elif isinstance(labels, str):
        wanted = [labels]
    else:
        wanted = [str(lab) for lab in labels]
    unknown = [lab for lab in wanted if lab not in known]
    if unknown:
        raise ValueError(
            f"unknown experiment {_show(unknown[0])}; the dataset has {', '.join(map(repr, known))}"
        )
    return known, wanted


def experiment_arrays(
    ds: xr.Dataset, labels: str | Iterable[str] | None = None
) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Each experiment's input and output, trimmed to its length.

    Parameters
    ----------
    ds : a dataset in the layout (validated: this function does not re-check the data).
    labels : one label, several, or ``None`` for all in the dataset's order.

    Returns
    -------
    ``[(label, u, y), ...]`` with ``u``, ``y`` float (N_e,) arrays.
    """
    return [(r.label, r.input, r.output) for r in records(ds, labels)]


def resolve_hold(requested: str, ds: xr.Dataset | None) -> str:
    """The input hold a fit of ``ds`` uses: ``requested`` (``data.input_hold``), or for
    ``"auto"`` the hold the dataset declares in its attribute ``input_hold`` (its loader knows how
    the record was measured), ``"zoh"`` where it declares none or there is no dataset (the
    simulated studies, whose inputs are held).
    """
    if requested != AUTO_HOLD:
        return requested
    return str(ds.attrs.get(HOLD_ATTR, "zoh")) if ds is not None else "zoh"


def records(ds: xr.Dataset, labels: str | Iterable[str] | None = None) -> list[Record]:
    """Each experiment as a :class:`Record`: input, output, extra channels, weights and the
    periodic flag, trimmed to its length (weights ``None`` where every sample weighs 1).

    Parameters
    ----------
    ds : a dataset in the layout (validated: this function does not re-check the data).
    labels : one label, several, or ``None`` for all in the dataset's order.
    """
    known, wanted = _wanted(ds, labels)
    n = _n_samples(ds, ds.sizes["time"])
    names = input_channels(ds)
    arrays = {v: np.asarray(ds[v].values, dtype=float) for v in ("input", "output", *names)}
    w_all = np.asarray(ds["weight"].values, dtype=float) if "weight" in ds.variables else None
    per = np.asarray(ds["periodic"].values, dtype=bool) if "periodic" in ds.variables else None
    out = []
    for lab in wanted:
        e = known.index(lab)

        def row(a: np.ndarray, e: int = e) -> np.ndarray:
            return np.ascontiguousarray(a[e, : n[e]])

        w = None if w_all is None else row(w_all)
        out.append(
            Record(
                lab,
                row(arrays["input"]),
                row(arrays["output"]),
                {c: row(arrays[c]) for c in names},
                None if w is None or np.all(w == 1.0) else w,
                bool(per[e]) if per is not None else False,
            )
        )
    return out


def scored_span(rec: Record | None, n: int) -> tuple[int, int]:
    """The samples ``[a, b)`` of a record of ``n`` samples that its score reads: from its first to
    its last weighted sample (a score window after a stretch simulated from the record's start),
    or all of them when it has no weights (or, ``rec`` None, none are known)."""
    if rec is None or rec.weight is None:
        return 0, n
    on = np.flatnonzero(rec.weight > 0)
    return int(on[0]), int(on[-1]) + 1


def describe(ds: xr.Dataset) -> dict[str, object]:
    """What a model checks a dataset against (:meth:`pipeline.models.base.Model.check_data`):
    ``input_kind``, ``output_kind``, ``channels`` and ``lengths`` (samples per experiment)."""
    n = _n_samples(ds, ds.sizes["time"])
    return {
        "input_kind": ds.attrs["input_kind"],
        "output_kind": ds.attrs["output_kind"],
        "channels": input_channels(ds),
        "lengths": {str(lab): int(k) for lab, k in zip(ds["experiment"].values, n, strict=True)},
    }


def check_identifiable(ds: xr.Dataset) -> None:
    """Refuse a dataset nothing can be identified from, naming the experiment and the rule (the
    rules are in the module docstring: a varying output and input, magnitudes within
    :data:`MAX_MAGNITUDE`, an output spread above :data:`MIN_SPREAD`).
    """
    for r in records(ds):
        lab = _show(r.label)
        for name, a in (("input", r.input), ("output", r.output), *r.channels.items()):
            big = float(np.max(np.abs(a)))
            if big > MAX_MAGNITUDE:
                raise ValueError(
                    f"{name} of experiment {lab} reaches {big:.3g}; values beyond {MAX_MAGNITUDE:.0e} "
                    "overflow the cost (rescale the data, e.g. other units)"
                )
        if np.all(r.input == r.input[0]):
            what = "zero" if r.input[0] == 0 else f"constant ({_show(r.input[0])})"
            raise ValueError(
                f"input of experiment {lab} is {what} everywhere: it does not excite a model at rest "
                "(nothing to identify from it)"
            )
        y = r.output if r.weight is None else r.output[r.weight > 0]
        spread = float(np.std(y))
        if not spread > MIN_SPREAD:
            what = "constant" if spread == 0 else f"nearly constant (std {spread:.3g})"
            raise ValueError(
                f"output of experiment {lab} is {what} over its scored samples: its variance cannot "
                "normalise the MSE (eq. 8)"
            )


def window_views(ds: xr.Dataset, experiment: str, windows: Mapping[str, tuple[float, float]]) -> xr.Dataset:
    """``ds`` with one more experiment per window: the whole record of ``experiment``, weighted 1
    inside the window and 0 outside, so that a fit on one view and the score on another are both
    simulated from the record's start (fit the first 60 %, score the last 40 %).

    Parameters
    ----------
    ds : a dataset in the layout.
    experiment : the record to view.
    windows : ``{label: (start, stop)}`` fractions of the record, ``0 <= start < stop <= 1``;
        samples ``[round(start N), round(stop N))`` are scored (times the record's own weights).

    Returns
    -------
    A validated dataset with the views appended after the experiments of ``ds``.
    """
    recs = {r.label: r for r in records(ds)}
    if experiment not in recs:
        raise ValueError(f"unknown experiment {experiment!r}; the dataset has {', '.join(map(repr, recs))}")
    base = recs[experiment]
    n = base.input.size
    new = dict(recs)
    for label, (start, stop) in windows.items():
        if label in new:
            raise ValueError(f"experiment {label!r} exists already; give the view another name")
        if not 0.0 <= start < stop <= 1.0:
            raise ValueError(f"window {label!r} = ({start}, {stop}) must satisfy 0 <= start < stop <= 1")
        w = np.zeros(n)
        w[round(start * n) : round(stop * n)] = 1.0
        if base.weight is not None:
            w *= base.weight
        new[label] = base._replace(label=label, weight=w)
    attrs = {
        k: v for k, v in ds.attrs.items() if k not in ("fs", "input_kind", "output_kind", "input_channels")
    }
    out = make_dataset(
        {lab: r.input for lab, r in new.items()},
        {lab: r.output for lab, r in new.items()},
        ds.attrs["fs"],
        ds.attrs["input_kind"],
        ds.attrs["output_kind"],
        attrs=attrs,
        channels={c: {lab: r.channels[c] for lab, r in new.items()} for c in input_channels(ds)},
        weights={lab: r.weight for lab, r in new.items() if r.weight is not None},
        periodic={lab: r.periodic for lab, r in new.items()} if "periodic" in ds.variables else None,
    )
    # keep the file's own time stamps and any per-experiment coordinate (a view copies its parent's)
    coords = {"time": ds["time"].values}
    parent = list(recs).index(experiment)
    for c, var in ds.coords.items():
        if c in ("experiment", "n_samples", "periodic") or var.dims != ("experiment",):
            continue
        coords[c] = ("experiment", np.append(var.values, [var.values[parent]] * len(windows)))
    if "start_index" in ds.coords:  # a view starts where its parent does
        coords["start_index"] = (
            "experiment",
            np.append(ds["start_index"].values, [ds["start_index"].values[parent]] * len(windows)),
        )
    return validate(out.assign_coords(coords))


# --------------------------------------------------------------------------------------------------
# files


def check_extension(path: str | Path) -> str:
    """The lower-case extension of ``path`` if :func:`load` and :func:`save` know it (no I/O)."""
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in EXTENSIONS:
        raise ValueError(
            f"unknown file extension {_show(ext or '(none)')} of {_show(str(p))}; "
            f"expected one of {', '.join(EXTENSIONS)}"
        )
    return ext


def _normalise(ds: xr.Dataset) -> xr.Dataset:
    """Undo what a file format did to types: labels back to str (NetCDF returns object or bytes,
    Zarr v3 numpy StringDType), ``n_samples`` back to int64 (NetCDF3 has no 64-bit integers),
    ``periodic`` back to bool (NetCDF has no booleans), encodings dropped so a dataset read from one
    format writes cleanly to another."""
    if "experiment" in ds.coords:
        labels = [lab.decode() if isinstance(lab, bytes) else lab for lab in ds["experiment"].values]
        if all(isinstance(lab, str) for lab in labels):
            ds = ds.assign_coords(experiment=np.array(labels, dtype=str))
    if "n_samples" in ds.variables and np.issubdtype(ds["n_samples"].dtype, np.integer):
        ds = ds.assign_coords(n_samples=ds["n_samples"].astype(np.int64))
    if "periodic" in ds.variables and np.issubdtype(ds["periodic"].dtype, np.integer):
        values = ds["periodic"].values
        if np.all((values == 0) | (values == 1)):
            ds = ds.assign_coords(periodic=("experiment", values.astype(bool)))
    for var in ds.variables.values():
        var.encoding = {}
        var.attrs.pop("dtype", None) if var.attrs.get("dtype") == "bool" else None
    return ds


def _float_column(values: np.ndarray, column: str, labels: np.ndarray) -> np.ndarray:
    try:
        return np.asarray(values, dtype=float)
    except ValueError:
        pass
    for i, s in enumerate(values):
        try:
            float(s)
        except ValueError:
            raise ValueError(
                f"column {_show(column)} has the non-numeric value {_show(s)} at CSV line {i + 2} "
                f"(experiment {_show(labels[i])})"
            ) from None
    raise AssertionError("unreachable")  # pragma: no cover


def _snap_fs(estimate: float, rel: float = 1e-12) -> float:
    """The shortest decimal within ``rel`` (relative) of an ``fs`` estimated from time stamps.

    Time stamps ``i / fs`` are rounded, so the estimate is off by a few ulps (200 Hz comes back as
    200.00000000000003), more for stamps far from zero (``rel`` then says how much); the usual
    sampling rates are short decimals, and a change that small is far below :data:`TIME_TOL`.
    """
    for digits in range(16):
        snapped = round(estimate, digits)
        if abs(snapped - estimate) <= max(rel, 1e-12) * estimate:
            return snapped
    return estimate


_TRUE = ("true", "1", "True", "TRUE")
_FALSE = ("false", "0", "False", "FALSE")


def _load_csv(
    path: Path,
    input_kind: str | None,
    output_kind: str | None,
    fs: float | None,
    channels: tuple[str, ...] = (),
) -> xr.Dataset:
    import pandas as pd

    from pipeline.models import kinds as registry_kinds

    for name, kind, known in zip(
        ("input_kind", "output_kind"), (input_kind, output_kind), registry_kinds(), strict=True
    ):
        if kind is None:
            raise ValueError(
                f"a CSV cannot carry {name}: pass {name}= (one of {', '.join(known)}; data.{name}= on "
                f"the command line) when loading {_show(str(path))}"
            )
    check_kinds(input_kind, output_kind)
    if fs is not None:
        fs = _check_fs(fs)
    # everything as text: labels such as "1" or "NA" stay labels, and numbers are parsed by Python's
    # correctly rounded float(), so a CSV written by save() reads back bit for bit
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    missing = [c for c in (*CSV_COLUMNS, *channels) if c not in df.columns]
    if missing:
        raise ValueError(
            f"CSV {_show(str(path))} is missing column(s) {', '.join(map(repr, missing))}; it has "
            f"{', '.join(map(repr, df.columns))} and needs {','.join((*CSV_COLUMNS, *channels))}"
        )
    if len(df) == 0:
        raise ValueError(f"CSV {_show(str(path))} has no data rows")
    labels = df["experiment"].to_numpy(dtype=object)
    empty = np.flatnonzero(labels == "")
    if empty.size:
        raise ValueError(f"column 'experiment' is empty at CSV line {int(empty[0]) + 2}")
    numeric = ("time", "input", "output", *channels, *(("weight",) if "weight" in df.columns else ()))
    cols = {c: _float_column(df[c].to_numpy(dtype=object), c, labels) for c in numeric}
    order = list(dict.fromkeys(labels))  # first appearance
    rows = {lab: np.flatnonzero(labels == lab) for lab in order}
    for c, values in cols.items():
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            i = int(bad[0])
            lab = labels[i]
            j = int(np.searchsorted(rows[lab], i))
            raise ValueError(
                f"{_show(c)} is {values[i]} in experiment {_show(lab)} at sample {j} (CSV line {i + 2}); "
                "the data must be finite"
            )
    periodic = None
    if "periodic" in df.columns:
        flags = df["periodic"].to_numpy(dtype=object)
        periodic = {}
        for lab in order:
            values = set(flags[rows[lab]])
            if not (values <= set(_TRUE) or values <= set(_FALSE)):
                raise ValueError(
                    f"column 'periodic' of experiment {_show(lab)} must be one of true/false or 1/0 on "
                    f"every row; got {sorted(values)}"
                )
            periodic[lab] = values <= set(_TRUE)
    for lab in order:
        if rows[lab].size < 2:
            raise ValueError(f"experiment {_show(lab)} has {rows[lab].size} row(s); a model needs at least 2")
    longest = max(order, key=lambda lab: rows[lab].size)
    t_axis = cols["time"][rows[longest]]
    if fs is None:
        span = t_axis[-1] - t_axis[0]
        if not span > 0:
            raise ValueError(
                f"time of experiment {_show(longest)} does not increase ({_show(t_axis[0])} s to "
                f"{_show(t_axis[-1])} s); cannot infer fs"
            )
        # far from zero, float stamps are coarse (epoch seconds): the estimate is that much off
        coarse = TIME_ULPS * float(np.spacing(np.max(np.abs(t_axis)))) / span
        fs = _snap_fs((t_axis.size - 1) / span, coarse)
    tol = time_tolerance(t_axis, fs)
    # the longest experiment first: it sets the time axis, so a fault in it is reported as its own
    for lab in [longest, *(lab for lab in order if lab != longest)]:
        t = cols["time"][rows[lab]]
        _check_time(t, fs, f"time of experiment {_show(lab)}")
        if abs(t[0] - t_axis[0]) > tol:
            raise ValueError(
                f"time of experiment {_show(lab)} starts at {_show(t[0])} s but experiment "
                f"{_show(longest)} at {_show(t_axis[0])} s; every experiment must start at the same time"
            )
    ds = make_dataset(
        {lab: cols["input"][rows[lab]] for lab in order},
        {lab: cols["output"][rows[lab]] for lab in order},
        fs,
        input_kind,
        output_kind,
        channels={c: {lab: cols[c][rows[lab]] for lab in order} for c in channels},
        weights={lab: cols["weight"][rows[lab]] for lab in order} if "weight" in cols else None,
        periodic=periodic,
    )
    # keep the file's own time stamps (make_dataset computed arange / fs): exact round trips
    return validate(ds.assign_coords(time=t_axis))


def load(
    path: str | Path,
    *,
    input_kind: str | None = None,
    output_kind: str | None = None,
    fs: float | None = None,
    input_channels: Iterable[str] | None = None,
) -> xr.Dataset:
    """Read a dataset in the layout from a Zarr store (``.zarr``), NetCDF file (``.nc``, NetCDF3 or
    NetCDF4/HDF5) or CSV.

    Parameters
    ----------
    path : the file or store; its extension selects the format.
    input_kind, output_kind : required for a CSV, which cannot carry them. For Zarr and NetCDF the
        file's attributes are authoritative: a value that disagrees is ignored with a warning.
    fs : sampling rate in Hz for a CSV (inferred from its time column when omitted, see
        :func:`_snap_fs`); for Zarr and NetCDF as the kinds.
    input_channels : the CSV columns that are extra input channels; for Zarr and NetCDF as the kinds.

    Returns
    -------
    The validated dataset, in memory (no file handle left open), with ``n_samples (experiment)``.

    Raises
    ------
    ValueError
        an unknown extension, or any layout violation (see :func:`validate`).
    FileNotFoundError
        the path does not exist.
    """
    ext = check_extension(path)
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"dataset not found: {_show(str(p))}")
    channels = tuple(input_channels or ())
    if ext == ".csv":
        return _load_csv(p, input_kind, output_kind, fs, channels)
    # time is plain float seconds: no datetime or timedelta decoding
    with xr.open_dataset(
        p, engine="zarr" if ext == ".zarr" else None, decode_times=False, decode_timedelta=False
    ) as f:
        ds = _normalise(f.load())
    validate(ds)
    given_channels = ",".join(channels) if input_channels is not None else None
    for key, given in (
        ("input_kind", input_kind),
        ("output_kind", output_kind),
        ("fs", fs),
        ("input_channels", given_channels),
    ):
        # a value given for a CSV and a file that says otherwise: the file wins, but say it
        if given is not None and given != ds.attrs.get(key, ""):
            warnings.warn(
                f"{key}={_show(given)} ignored: {_show(str(p))} says {key}={_show(ds.attrs.get(key, ''))} "
                f"(the keyword arguments apply to CSV files only)",
                UserWarning,
                stacklevel=2,
            )
    if "n_samples" not in ds.variables:
        ds = ds.assign_coords(n_samples=("experiment", np.full(ds.sizes["experiment"], ds.sizes["time"])))
    return ds


def save(ds: xr.Dataset, path: str | Path) -> Path:
    """Write ``ds`` (validated first, so nothing is written when it is invalid) to ``path``.

    The extension selects the format: ``.zarr`` (a Zarr v2 store: its string labels have a stable
    encoding there, which Zarr v3 lacks), ``.nc`` (NetCDF4 through h5netcdf when installed, else
    the engine xarray finds) or ``.csv`` (the layout columns, plus ``weight``, ``periodic`` and the
    extra input channels where the dataset has them, each experiment's samples up to its length,
    floats at full precision; other coordinates and attributes are lost). An existing file or store
    is replaced; missing parent folders are created.

    Returns
    -------
    The path written.
    """
    ext = check_extension(path)
    validate(ds)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    ds = _normalise(ds.copy())
    if ext == ".zarr":
        ds.to_zarr(p, mode="w", zarr_format=2, consolidated=True)
    elif ext == ".nc":
        ds.to_netcdf(p)
    else:
        import pandas as pd

        frames = []
        for r in records(ds):
            cols = {
                "experiment": r.label,
                "time": ds["time"].values[: r.input.size],
                "input": r.input,
                "output": r.output,
            }
            if "weight" in ds.variables:
                cols["weight"] = np.ones(r.input.size) if r.weight is None else r.weight
            if "periodic" in ds.variables:
                cols["periodic"] = "true" if r.periodic else "false"
            cols.update(r.channels)
            frames.append(pd.DataFrame(cols))
        # pandas writes floats with repr (shortest round-tripping form): nothing lost
        pd.concat(frames, ignore_index=True).to_csv(p, index=False)
    return p
