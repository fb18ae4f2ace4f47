"""Measured (or simulated) input/output records in the project's dataset layout: load, validate, save.

Layout (DESIGN.md, "Dataset layout"), an :class:`xarray.Dataset` with

- dims ``experiment`` and ``time``;
- data variables ``input (experiment, time)`` and ``output (experiment, time)``, float;
- coords ``experiment`` (unique string labels such as ``"low"``, ``"high"``), ``time`` in seconds,
  uniform with step ``1 / fs``: ``time[i] = time[0] + i / fs``;
- attrs ``fs`` (Hz), ``input_kind`` (one of :data:`INPUT_KINDS`) and ``output_kind`` (one of
  :data:`OUTPUT_KINDS`).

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

**CSV.** Columns ``experiment,time,input,output`` (any other columns are ignored), one row per
sample, rows of an experiment in time order; experiments may be interleaved and may have different
lengths (no padding rows: an experiment simply has fewer rows). A CSV cannot carry the kinds, so
:func:`load` takes ``input_kind=`` and ``output_kind=``; ``fs`` is inferred from the time column
unless given as ``fs=``. Every experiment's time column must start at the same time and step by
``1 / fs``; an inferred ``fs`` is the shortest decimal within 1e-12 of the estimate, so that 200 Hz
reads back as 200.0 (:func:`_snap_fs`). A CSV written by :func:`save` holds only those four columns:
other coords and attrs (units, source) are lost.

Time tolerance: a time stamp may be off its nominal ``time[0] + i / fs`` by at most
:data:`TIME_TOL` of a sample interval, which accepts times printed with rounding and refuses any
jitter or a wrong ``fs`` that matters for a model whose input is held over each sample.

Every problem raises a ``ValueError`` naming the key and the bad value before anything is built or
written.
"""

import warnings
from collections.abc import Iterable, Mapping
from numbers import Real
from pathlib import Path

import numpy as np
import xarray as xr

#: what the input drives. ``velocity`` is an extension of DESIGN.md's list for kinematically driven
#: specimens (the MR damper of :func:`pipeline.loaders.mr_damper_keio`); no registered model takes it.
INPUT_KINDS = ("force", "base_acceleration", "velocity")
#: what the output measures. ``force`` is an extension of DESIGN.md's list (a damper's reaction force).
OUTPUT_KINDS = ("displacement", "velocity", "acceleration", "force")
#: largest allowed deviation of a time stamp from ``time[0] + i / fs``, as a fraction of ``1 / fs``
TIME_TOL = 1e-3
#: file extensions :func:`load` and :func:`save` understand
EXTENSIONS = (".zarr", ".nc", ".csv")
CSV_COLUMNS = ("experiment", "time", "input", "output")
DATA_VARS = ("input", "output")


# --------------------------------------------------------------------------------------------------
# validation


def _show(x: object) -> str:
    """``repr`` for messages, numpy scalars as plain Python values (``0.5``, not ``np.float64(0.5)``)."""
    return repr(x.item() if isinstance(x, np.generic) else x)


def check_kinds(input_kind: object, output_kind: object) -> None:
    """Refuse an input or output kind outside :data:`INPUT_KINDS` / :data:`OUTPUT_KINDS`."""
    if input_kind not in INPUT_KINDS:
        raise ValueError(f"unknown input_kind {_show(input_kind)}; expected one of {', '.join(INPUT_KINDS)}")
    if output_kind not in OUTPUT_KINDS:
        raise ValueError(
            f"unknown output_kind {_show(output_kind)}; expected one of {', '.join(OUTPUT_KINDS)}"
        )


def _check_fs(fs: object) -> float:
    # bool is a Real in Python; fs=True is a bug, not 1 Hz
    if isinstance(fs, bool) or not isinstance(fs, Real) or not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"fs must be a positive finite number of Hz; got {_show(fs)}")
    return float(fs)


def _check_time(t: np.ndarray, fs: float, where: str) -> None:
    """``t`` (N,) must be finite and equal ``t[0] + i / fs`` within ``TIME_TOL / fs``."""
    dt = 1.0 / fs
    tol = TIME_TOL * dt
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        j = int(bad[0])
        raise ValueError(f"{where} is {t[j]} at sample {j}; time must be finite")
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
    return ds


# --------------------------------------------------------------------------------------------------
# building


def make_dataset(
    inputs: Mapping[str, np.ndarray],
    outputs: Mapping[str, np.ndarray],
    fs: float,
    input_kind: str,
    output_kind: str,
    *,
    attrs: Mapping[str, object] | None = None,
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
    records = []
    for lab in labels:
        if not isinstance(lab, str) or not lab:
            raise ValueError(f"experiment labels must be non-empty strings; got {_show(lab)}")
        u = np.asarray(inputs[lab])
        y = np.asarray(outputs[lab])
        for name, a in (("input", u), ("output", y)):
            if a.ndim != 1 or a.shape[0] < 2:
                raise ValueError(
                    f"{name} of experiment {_show(lab)} must be 1-D with at least 2 samples; "
                    f"got shape {a.shape}"
                )
            if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
                raise ValueError(
                    f"{name} of experiment {_show(lab)} must hold real numbers; got dtype {a.dtype}"
                )
        if u.shape != y.shape:
            raise ValueError(
                f"experiment {_show(lab)} has {u.shape[0]} input samples but {y.shape[0]} output samples"
            )
        records.append((u.astype(float), y.astype(float)))
    n = np.array([u.shape[0] for u, _ in records], dtype=np.int64)
    n_time = int(n.max())
    data = {v: np.full((len(labels), n_time), np.nan) for v in DATA_VARS}
    for e, (u, y) in enumerate(records):
        data["input"][e, : n[e]] = u
        data["output"][e, : n[e]] = y
    ds = xr.Dataset(
        {v: (("experiment", "time"), data[v]) for v in DATA_VARS},
        coords={
            "experiment": np.array(labels, dtype=str),
            "time": np.arange(n_time) / fs,
            "n_samples": ("experiment", n),
        },
        attrs={**(attrs or {}), "fs": fs, "input_kind": input_kind, "output_kind": output_kind},
    )
    return validate(ds)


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
    n = _n_samples(ds, ds.sizes["time"])
    u_all = np.asarray(ds["input"].values, dtype=float)
    y_all = np.asarray(ds["output"].values, dtype=float)
    out = []
    for lab in wanted:
        e = known.index(lab)
        out.append((lab, np.ascontiguousarray(u_all[e, : n[e]]), np.ascontiguousarray(y_all[e, : n[e]])))
    return out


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
    encodings dropped so a dataset read from one format writes cleanly to another."""
    if "experiment" in ds.coords:
        labels = [lab.decode() if isinstance(lab, bytes) else lab for lab in ds["experiment"].values]
        if all(isinstance(lab, str) for lab in labels):
            ds = ds.assign_coords(experiment=np.array(labels, dtype=str))
    if "n_samples" in ds.variables and np.issubdtype(ds["n_samples"].dtype, np.integer):
        ds = ds.assign_coords(n_samples=ds["n_samples"].astype(np.int64))
    for var in ds.variables.values():
        var.encoding = {}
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


def _snap_fs(estimate: float) -> float:
    """The shortest decimal within 1e-12 (relative) of an ``fs`` estimated from time stamps.

    Time stamps ``i / fs`` are rounded, so the estimate is off by a few ulps (200 Hz comes back as
    200.00000000000003); the usual sampling rates are short decimals, and a change of 1e-12 is far
    below :data:`TIME_TOL`.
    """
    for digits in range(16):
        snapped = round(estimate, digits)
        if abs(snapped - estimate) <= 1e-12 * estimate:
            return snapped
    return estimate


def _load_csv(path: Path, input_kind: str | None, output_kind: str | None, fs: float | None) -> xr.Dataset:
    import pandas as pd

    for name, kind, kinds in (
        ("input_kind", input_kind, INPUT_KINDS),
        ("output_kind", output_kind, OUTPUT_KINDS),
    ):
        if kind is None:
            raise ValueError(
                f"a CSV cannot carry {name}: pass {name}= (one of {', '.join(kinds)}) "
                f"when loading {_show(str(path))}"
            )
    check_kinds(input_kind, output_kind)
    if fs is not None:
        fs = _check_fs(fs)
    # everything as text: labels such as "1" or "NA" stay labels, and numbers are parsed by Python's
    # correctly rounded float(), so a CSV written by save() reads back bit for bit
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    missing = [c for c in CSV_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(
            f"CSV {_show(str(path))} is missing column(s) {', '.join(map(repr, missing))}; it has "
            f"{', '.join(map(repr, df.columns))} and needs {','.join(CSV_COLUMNS)}"
        )
    if len(df) == 0:
        raise ValueError(f"CSV {_show(str(path))} has no data rows")
    labels = df["experiment"].to_numpy(dtype=object)
    empty = np.flatnonzero(labels == "")
    if empty.size:
        raise ValueError(f"column 'experiment' is empty at CSV line {int(empty[0]) + 2}")
    cols = {c: _float_column(df[c].to_numpy(dtype=object), c, labels) for c in ("time", "input", "output")}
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
        fs = _snap_fs((t_axis.size - 1) / span)
    tol = TIME_TOL / fs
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
    )
    # keep the file's own time stamps (make_dataset computed arange / fs): exact round trips
    return validate(ds.assign_coords(time=t_axis))


def load(
    path: str | Path,
    *,
    input_kind: str | None = None,
    output_kind: str | None = None,
    fs: float | None = None,
) -> xr.Dataset:
    """Read a dataset in the layout from a Zarr store (``.zarr``), NetCDF file (``.nc``) or CSV.

    Parameters
    ----------
    path : the file or store; its extension selects the format.
    input_kind, output_kind : required for a CSV, which cannot carry them. For Zarr and NetCDF the
        file's attributes are authoritative: a value that disagrees is ignored with a warning.
    fs : sampling rate in Hz for a CSV (inferred from its time column when omitted, see
        :func:`_snap_fs`); for Zarr and NetCDF as the kinds.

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
    if ext == ".csv":
        return _load_csv(p, input_kind, output_kind, fs)
    # time is plain float seconds: no datetime or timedelta decoding
    with xr.open_dataset(
        p, engine="zarr" if ext == ".zarr" else None, decode_times=False, decode_timedelta=False
    ) as f:
        ds = _normalise(f.load())
    validate(ds)
    for key, given in (("input_kind", input_kind), ("output_kind", output_kind), ("fs", fs)):
        # the config passes CSV settings whatever the format (conf/data/file.yaml): the file wins,
        # but a disagreement is worth saying
        if given is not None and given != ds.attrs[key]:
            warnings.warn(
                f"{key}={_show(given)} ignored: {_show(str(p))} says {key}={_show(ds.attrs[key])} "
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
    encoding there, which Zarr v3 lacks), ``.nc`` (NetCDF, the engine xarray finds) or ``.csv``
    (the four layout columns only, each experiment's samples up to its length, floats at full
    precision). An existing file or store is replaced; missing parent folders are created.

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

        frames = [
            pd.DataFrame({"experiment": lab, "time": ds["time"].values[: u.size], "input": u, "output": y})
            for lab, u, y in experiment_arrays(ds)
        ]
        # pandas writes floats with repr (shortest round-tripping form): nothing lost
        pd.concat(frames, ignore_index=True).to_csv(p, index=False)
    return p
