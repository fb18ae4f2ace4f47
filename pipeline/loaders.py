"""Turn the real data sets in the shared data folder into the dataset layout of :mod:`pipeline.data`.

The shared data root is found through one setting, :func:`shared_data_root`: the environment
variable ``PIPELINE_SHARED_DATA``, else the ``shared/data`` folder beside the repository. Each loader
takes its data set's folder (default: ``shared_data_root() / NAME``) and returns a validated
:class:`xarray.Dataset`.

Command line: ``python -m pipeline.loaders NAME OUT [--root DIR] [--segment EXP:START:STOP ...]``
writes data set ``NAME`` (one of :data:`LOADERS`) to ``OUT`` (``.zarr``, ``.nc`` or ``.csv``), for
``python -m pipeline +sweep=identify data.path=OUT``; each ``--segment`` adds the experiment
``EXP_START_STOP``, samples ``[START, STOP)`` of ``EXP`` (:func:`cut_segment`).
"""

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import xarray as xr

from pipeline import data

ENV_VAR = "PIPELINE_SHARED_DATA"

#: Silverbox SNLS80mV segments, 0-based half-open, as in nonlinearbenchmark.org's dataloader
#: ``nonlinear_benchmarks.Silverbox()`` (see the data set's README)
SILVERBOX_SEGMENTS = {
    "multisine": (40650, 105712),  # odd random-phase multisines, training / estimation part
    "multisine_test": (105712, 127400),  # the same kind of multisines, test part
    "arrow_full": (100, 40575),  # filtered Gaussian noise, linearly increasing amplitude
    "arrow_no_extrapolation": (100, 32100),  # the arrow while it stays in the multisines' range
}
#: one period (1024 samples) of the Schroeder-phase multisine in Schroeder80mV (MATLAB 10585:10585+1023)
SILVERBOX_SCHROEDER = (10584, 10584 + 1024)


def shared_data_root() -> Path:
    """The folder holding the shared data sets.

    ``$PIPELINE_SHARED_DATA`` when set and non-empty, else ``shared/data`` beside the repository
    (``Path(__file__).resolve().parents[2] / "shared" / "data"``: the repository's parent folder
    holds ``shared/``, in a developer's tree and in CI's clone alike).
    """
    env = os.environ.get(ENV_VAR, "")
    if env:
        return Path(env).expanduser()
    return Path(__file__).resolve().parents[2] / "shared" / "data"


def _folder(root: str | Path | None, name: str) -> Path:
    folder = shared_data_root() / name if root is None else Path(root)
    if not folder.is_dir():
        raise FileNotFoundError(
            f"data set folder not found: {str(folder)!r}; set {ENV_VAR} to the folder holding {name}/"
        )
    return folder


def _npz(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise FileNotFoundError(f"data file not found: {str(path)!r}")
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def silverbox(root: str | Path | None = None, *, remove_offset: bool = True) -> xr.Dataset:
    """The Silverbox benchmark (Wigren & Schoukens 2013): an electronic Duffing-type oscillator,

    .. math:: m \\ddot y + d \\dot y + (a + b y^2) y = u ,

    input ``V1`` (volts, force-like) and output ``V2`` (volts, displacement-like), both measured.

    Experiments (0-based half-open index ranges of ``SNLS80mV``, the community split of
    nonlinearbenchmark.org, :data:`SILVERBOX_SEGMENTS`):

    - ``multisine`` ``[40650, 105712)``: odd random-phase multisines, for estimation;
    - ``multisine_test`` ``[105712, 127400)``: multisines held out for testing;
    - ``arrow_full`` ``[100, 40575)``: the "arrow", Gaussian noise of linearly increasing amplitude;
    - ``arrow_no_extrapolation`` ``[100, 32100)``: the arrow while its input amplitude stays within
      the estimation multisines' (offsets removed: input peak 0.0949 V against their 0.0955 V; the
      arrow's input first exceeds that at sample 32221); after that a model fitted on ``multisine``
      extrapolates. The cut is the community's, kept for comparable figures; it is set by the
      input: the output already exceeds the multisines' output peak (0.2155 V) from sample 26362,
      by up to 8 % (0.2331 V). A subset of ``arrow_full``: do not fit on one and test on the other;
    - ``schroeder``: the one period of Schroeder-phase multisine in ``Schroeder80mV``
      (:data:`SILVERBOX_SCHROEDER`), the official README's extra record.

    Each experiment is re-timed from 0 and a model starts from rest at its first sample, while the
    circuit was moving there (except for the arrow, which starts from a zero section): the
    benchmark lets the first 50 samples initialise the state, so score after a start-up transient.

    Parameters
    ----------
    root : the ``silverbox`` folder (default ``shared_data_root() / "silverbox"``).
    remove_offset : subtract each record's mean of ``V1`` and ``V2``, as the official README does
        (the input is designed zero-mean; the ~6 mV mean of ``V1`` is the offset visible in the
        zero sections). A model started from rest with no bias term cannot absorb an offset. The
        offsets removed are kept in the attrs ``input_offset`` and ``output_offset`` (SNLS80mV) and
        ``schroeder_input_offset`` / ``schroeder_output_offset``.

    Returns
    -------
    Dataset with ``input_kind = "force"``, ``output_kind = "displacement"``, ``fs`` =
    610.3515625 Hz (from the files), and coords ``record`` and ``start_index`` per experiment.
    """
    folder = _folder(root, "silverbox")
    main = _npz(folder / "SNLS80mV.npz")
    extra = _npz(folder / "Schroeder80mV.npz")
    fs = float(main["fs"])
    if float(extra["fs"]) != fs:
        raise ValueError(f"Schroeder80mV fs = {float(extra['fs'])} Hz differs from SNLS80mV's {fs} Hz")

    def offsets(rec: dict[str, np.ndarray]) -> tuple[float, float]:
        return (float(rec["V1"].mean()), float(rec["V2"].mean())) if remove_offset else (0.0, 0.0)

    off_u, off_y = offsets(main)
    s_off_u, s_off_y = offsets(extra)
    inputs, outputs, records, starts = {}, {}, [], []
    for label, (a, b) in SILVERBOX_SEGMENTS.items():
        inputs[label] = main["V1"][a:b] - off_u
        outputs[label] = main["V2"][a:b] - off_y
        records.append("SNLS80mV")
        starts.append(a)
    a, b = SILVERBOX_SCHROEDER
    inputs["schroeder"] = extra["V1"][a:b] - s_off_u
    outputs["schroeder"] = extra["V2"][a:b] - s_off_y
    records.append("Schroeder80mV")
    starts.append(a)
    ds = data.make_dataset(
        inputs,
        outputs,
        fs,
        "force",
        "displacement",
        attrs={
            "source": "Silverbox benchmark (Wigren & Schoukens 2013), SNLS80mV and Schroeder80mV",
            "input_quantity": "voltage V1 (force-like)",
            "output_quantity": "voltage V2 (displacement-like)",
            "input_units": "V",
            "output_units": "V",
            "input_offset": off_u,
            "output_offset": off_y,
            "schroeder_input_offset": s_off_u,
            "schroeder_output_offset": s_off_y,
        },
    )
    return ds.assign_coords(
        record=("experiment", np.array(records)), start_index=("experiment", np.array(starts))
    )


def boucwen_benchmark(root: str | Path | None = None) -> xr.Dataset:
    """The official test signals of the Bouc-Wen benchmark (Noël & Schoukens 2016), simulated and
    noise-free,

    .. math::

        m \\ddot y + c \\dot y + k y + z = u, \\qquad
        \\dot z = \\alpha \\dot y - \\beta (\\gamma |\\dot y| |z|^{\\nu-1} z + \\delta \\dot y |z|^\\nu).

    Experiments ``multisine`` (8192 samples: one period in periodic steady state, marked
    ``periodic``, so a model is simulated over ``data.periods`` periods from rest and scored on
    the last, the benchmark's steady-state figure) and ``sinesweep`` (153 000 samples, from rest:
    :math:`u(t) = 40 \\sin(2 \\pi (18 t + t^2 / 12))` N, 18 Hz rising by 1/6 Hz/s, reproduced by the
    samples to 1e-9 N). Input force in N, output displacement in m, fs = 750 Hz.

    The two records are not equally consistent with the nominal system: simulated exactly
    (band-limited input, 4 RK4 substeps, or ``scipy.integrate.solve_ivp`` on the continuous
    sweep), the nominal parameters reproduce the multisine to 3.5e-7 m RMS (0.05 % of its RMS)
    but the sweep only to 2.6e-6 m (0.4 %), the error growing towards the resonance; the
    benchmark's own integrator is the likely source. A fit on the sweep absorbs that error into
    its parameters (see ``conf/sweep/boucwen_benchmark.yaml``).

    Parameters
    ----------
    root : the ``boucwen_benchmark`` folder (default ``shared_data_root() / "boucwen_benchmark"``).
    """
    folder = _folder(root, "boucwen_benchmark")
    f = _npz(folder / "boucwen_validation.npz")
    return data.make_dataset(
        {"multisine": f["uval_multisine"], "sinesweep": f["uval_sinesweep"]},
        {"multisine": f["yval_multisine"], "sinesweep": f["yval_sinesweep"]},
        float(f["fs"]),
        "force",
        "displacement",
        attrs={
            "source": "Bouc-Wen benchmark (Noël & Schoukens 2016), official test signals",
            "input_units": "N",
            "output_units": "m",
        },
        periodic=["multisine"],
    )


def mr_damper_keio(root: str | Path | None = None) -> xr.Dataset:
    """The MATLAB ``mrdamper`` data set: a magneto-rheological damper driven by a shaker at
    constant 1.25 V, measured at Keio University; input damper velocity (cm/s), output damper force
    (N), Ts = 0.005 s (fs 200 Hz).

    Experiments ``estimation`` (samples 0-1999) and ``validation`` (2000-3498, 1499 samples, padded),
    the split of the MATLAB example. Each is re-timed from 0; ``start_index`` records where it
    starts in the 3499-sample record.

    Departure from the layout: the specimen is driven kinematically and its force is measured, the
    reverse of the force-driven oscillators in the registry. The layout's kinds cannot say that,
    so this data set uses the two kinds added for it, ``input_kind = "velocity"`` and
    ``output_kind = "force"`` (:data:`pipeline.data.INPUT_KINDS`); no registered model accepts them,
    so it cannot be fitted by mistake with a model that assumes a force input. Units are kept as
    recorded (velocity in cm/s, not m/s) to match the literature; see the attrs. The force is
    negatively correlated with the velocity (sign convention of the recording).

    Parameters
    ----------
    root : the ``mr_damper_keio`` folder (default ``shared_data_root() / "mr_damper_keio"``).
    """
    folder = _folder(root, "mr_damper_keio")
    f = _npz(folder / "mrdamper.npz")
    v, force = f["V_cm_per_s"], f["F_N"]
    n_est = int(f["n_estimation"])
    ds = data.make_dataset(
        {"estimation": v[:n_est], "validation": v[n_est:]},
        {"estimation": force[:n_est], "validation": force[n_est:]},
        1.0 / float(f["Ts"]),
        "velocity",
        "force",
        attrs={
            "source": "MATLAB System Identification Toolbox mrdamper (Wang, Sano, Chen & Huang 2009)",
            "input_units": "cm/s",
            "output_units": "N",
            "kinds_note": "velocity input and force output extend the DESIGN.md kinds",
        },
    )
    return ds.assign_coords(start_index=("experiment", np.array([0, n_est])))


def cut_segment(
    ds: xr.Dataset, experiment: str, start: int, stop: int, *, name: str | None = None
) -> xr.Dataset:
    """``ds`` with one more experiment: samples ``[start, stop)`` of ``experiment``, re-timed from 0.

    For fitting on part of a long record (the Bouc-Wen benchmark's 153 000-sample sine sweep, whose
    resonance lies past sample 90 000). The model starts from rest at the segment's first sample
    while the recorded system was moving there, so the fit sees a start-up transient: choose a
    segment that starts at the record's start where that matters.

    Parameters
    ----------
    ds : a dataset in the layout.
    experiment : the experiment to cut from.
    start, stop : 0-based half-open sample range within that experiment, ``0 <= start``,
        ``start + 2 <= stop <= n_samples``.
    name : the new experiment's label (default ``f"{experiment}_{start}_{stop}"``).

    Returns
    -------
    A validated dataset: the experiments of ``ds`` followed by the segment. Coordinates along
    ``experiment`` are carried over from the parent, ``start_index`` offset by ``start`` (added,
    zero for the other experiments, when ``ds`` has none); the attribute ``segments`` records
    ``label=parent[start:stop]`` for every cut.
    """
    arrays = {lab: (u, y) for lab, u, y in data.experiment_arrays(ds)}
    if experiment not in arrays:
        raise ValueError(f"unknown experiment {experiment!r}; the dataset has {', '.join(map(repr, arrays))}")
    for key, value in (("start", start), ("stop", stop)):
        if isinstance(value, bool) or int(value) != value:
            raise ValueError(f"segment {key} must be an integer; got {value!r}")
    start, stop = int(start), int(stop)
    n = arrays[experiment][0].size
    if not (0 <= start and start + 2 <= stop <= n):
        raise ValueError(
            f"segment [{start}, {stop}) of experiment {experiment!r} must satisfy 0 <= start, "
            f"start + 2 <= stop <= n_samples = {n}"
        )
    label = f"{experiment}_{start}_{stop}" if name is None else str(name)
    if label in arrays:
        raise ValueError(f"experiment {label!r} exists already; give the segment another name")
    u, y = arrays[experiment]
    arrays[label] = (u[start:stop].copy(), y[start:stop].copy())
    attrs = dict(ds.attrs)
    for key in ("fs", "input_kind", "output_kind"):
        attrs.pop(key)
    cut = f"{label}={experiment}[{start}:{stop}]"
    attrs["segments"] = f"{attrs['segments']}; {cut}" if attrs.get("segments") else cut
    out = data.make_dataset(
        {lab: a[0] for lab, a in arrays.items()},
        {lab: a[1] for lab, a in arrays.items()},
        ds.attrs["fs"],
        ds.attrs["input_kind"],
        ds.attrs["output_kind"],
        attrs=attrs,
    )
    parent = list(map(str, ds["experiment"].values)).index(experiment)
    coords = {}
    for c, var in ds.coords.items():
        if c in ("experiment", "n_samples") or var.dims != ("experiment",):
            continue
        values = var.values
        extra = values[parent] + start if c == "start_index" else values[parent]
        coords[c] = ("experiment", np.append(values, extra))
    if "start_index" not in coords:
        zeros = np.zeros(ds.sizes["experiment"], dtype=np.int64)
        coords["start_index"] = ("experiment", np.append(zeros, start))
    return data.validate(out.assign_coords(coords))


#: data set name (also its folder under the shared data root) -> loader
LOADERS: dict[str, Callable[..., xr.Dataset]] = {
    "silverbox": silverbox,
    "boucwen_benchmark": boucwen_benchmark,
    "mr_damper_keio": mr_damper_keio,
}


def _parse_segment(text: str) -> tuple[str, int, int]:
    """``"EXP:START:STOP"`` -> ``(EXP, START, STOP)``."""
    experiment, _, rest = text.rpartition(":")
    experiment, _, start = experiment.rpartition(":")
    try:
        if not experiment:
            raise ValueError
        return experiment, int(start), int(rest)
    except ValueError:
        raise ValueError(
            f"--segment {text!r}: expected EXPERIMENT:START:STOP with integer START and STOP"
        ) from None


def main(argv: list[str] | None = None, prog: str = "python -m pipeline.loaders") -> int:
    """``pipeline loaders NAME OUT [--root DIR] [--segment EXP:START:STOP ...]`` (or ``python -m
    pipeline.loaders``): write a data set in the layout, with the segments asked for as extra
    experiments."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Write a shared data set in the pipeline's dataset layout (.zarr, .nc or .csv).",
    )
    parser.add_argument("name", choices=sorted(LOADERS), help="data set")
    parser.add_argument("out", type=Path, help="output path ending in .zarr, .nc or .csv")
    parser.add_argument(
        "--root",
        type=Path,
        default=None,
        help=f"the data set's folder (default: ${ENV_VAR}/NAME or shared/data/NAME beside the repository)",
    )
    parser.add_argument(
        "--segment",
        action="append",
        default=[],
        metavar="EXP:START:STOP",
        help="add experiment EXP_START_STOP: samples [START, STOP) of experiment EXP (repeatable)",
    )
    args = parser.parse_args(argv)
    try:
        # checked before loading so that a typo does not cost a full read
        data.check_extension(args.out)
        segments = [_parse_segment(text) for text in args.segment]
        ds = LOADERS[args.name](args.root)
        for experiment, start, stop in segments:
            ds = cut_segment(ds, experiment, start, stop)
        path = data.save(ds, args.out)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sizes = ", ".join(
        f"{lab} {n}" for lab, n in zip(ds["experiment"].values, ds["n_samples"].values, strict=True)
    )
    print(f"wrote {args.name} ({sizes} samples at {ds.attrs['fs']} Hz) to {path}")
    if path.suffix.lower() == ".csv":
        print(
            f"  a CSV cannot carry the kinds: pass data.input_kind={ds.attrs['input_kind']} "
            f"data.output_kind={ds.attrs['output_kind']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
