"""Turn the real data sets in the shared data folder into the dataset layout of :mod:`pipeline.data`.

The shared data root is found through one setting, :func:`shared_data_root`: the environment
variable ``PIPELINE_SHARED_DATA``, else the ``shared/data`` folder beside the repository. Each loader
takes its data set's folder (default: that folder under ``shared_data_root()``, named in each
loader's docstring) and returns a validated :class:`xarray.Dataset`.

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
            # anti-aliased records of a continuous excitation (the benchmark's own description)
            data.HOLD_ATTR: "bandlimited",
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
            # its multisine and sweep are continuous signals sampled below Nyquist (class docstring)
            data.HOLD_ATTR: "bandlimited",
            "input_units": "N",
            "output_units": "m",
        },
        periodic=["multisine"],
    )


def mr_damper_keio(root: str | Path | None = None, *, flip_force: bool = True) -> xr.Dataset:
    """The MATLAB ``mrdamper`` data set: a magneto-rheological damper driven by a shaker at
    constant 1.25 V, measured at Keio University; input damper velocity (cm/s), output damper force
    (N), Ts = 0.005 s (fs 200 Hz).

    Experiments, the split of the MATLAB example (estimation on samples 0-1999, validation on
    2000-3498):

    - ``estimation``: samples 0-1999;
    - ``validation``: the whole 3499-sample record, weighted 0 on samples 0-1999 and 1 on the 1499
      after them (:func:`pipeline.data.window_views`). The validation part continues the
      estimation part: simulated from the record's start, a model enters it with the hysteretic
      state and the displacement origin the motion gave it, not from rest at an arbitrary origin.
      Only the validation samples are scored, and a fit on ``estimation`` never sees them.

    Hold: the velocity was estimated from a 1 kHz displacement record at the 5 ms period, a
    smooth signal (99.9 % of its power below 43 Hz, the Nyquist frequency 100 Hz), so the dataset
    declares ``input_hold = "bandlimited"`` (:func:`pipeline.data.resolve_hold`).

    Departure from the layout: the specimen is driven kinematically and its force is measured, the
    reverse of the force-driven oscillators in the registry. The layout's kinds cannot say that,
    so this data set uses the two kinds added for it, ``input_kind = "velocity"`` and
    ``output_kind = "force"`` (:data:`pipeline.data.INPUT_KINDS`); no registered model accepts them,
    so it cannot be fitted by mistake with a model that assumes a force input. Units are kept as
    recorded (velocity in cm/s, not m/s) to match the literature; see the attrs.

    Sign: the recorded force is negatively correlated with the velocity (correlation -0.81, the
    recording's sign convention: the force on the shaker, not the damper's force along its own
    stroke). A damper model's force ``c0 v + alpha z`` with ``alpha > 0`` follows the velocity, so the
    loader returns ``-F`` by default (``flip_force``; attribute ``force_sign = -1``), which the
    damper families' boxes (``conf/model/boucwen_damper.yaml``) are written for.

    Parameters
    ----------
    root : the ``mr_damper_keio`` folder (default ``shared_data_root() / "mr_damper_keio"``).
    flip_force : return ``-F`` (default) or the force as recorded.
    """
    folder = _folder(root, "mr_damper_keio")
    f = _npz(folder / "mrdamper.npz")
    sign = -1.0 if flip_force else 1.0
    v, force = f["V_cm_per_s"], sign * f["F_N"]
    n_est = int(f["n_estimation"])
    validation_w = np.ones(v.size)
    validation_w[:n_est] = 0.0
    ds = data.make_dataset(
        {"estimation": v[:n_est], "validation": v},
        {"estimation": force[:n_est], "validation": force},
        1.0 / float(f["Ts"]),
        "velocity",
        "force",
        weights={"validation": validation_w},
        attrs={
            "source": "MATLAB System Identification Toolbox mrdamper (Wang, Sano, Chen & Huang 2009)",
            "input_units": "cm/s",
            "output_units": "N",
            "kinds_note": "velocity input and force output (motion-driven damper)",
            "force_sign": int(sign),
            "validation_scored_from": n_est,
            data.HOLD_ATTR: "bandlimited",
        },
    )
    return ds.assign_coords(start_index=("experiment", np.array([0, 0])))


#: force at which the ransim_u load cell saturates (its README: 217 samples sit exactly there)
DYKE_CLIP_N = 4545.4545
#: the part of ranran_50 a Dyke fit sees (from its start); the rest is held out
DYKE_FIT_FRACTION = 0.3


def mr_damper_dyke(root: str | Path | None = None, *, fit_fraction: float = DYKE_FIT_FRACTION) -> xr.Dataset:
    """The prototype MR damper characterisation tests of Dyke (NEES-2012-1158): a hydraulic actuator
    drives the damper with band-limited white-noise displacement while the command voltage varies
    randomly; input damper displacement (cm) with the command voltage (V) as the extra channel
    ``voltage`` and the providers' velocity (cm/s) as the channel ``velocity``, output damper force
    (N), fs = 3004.8 Hz (both files' ``fs``).

    Experiments (every one simulated from its record's start, from rest):

    - ``ranran_50``: the whole 74 068-sample random-random record (0-50 Hz displacement);
    - ``ranran_50_fit``: its first ``fit_fraction`` (default 30 %, 22 220 samples, 7.4 s of a
      0-50 Hz random stroke), the fit record;
    - ``ranran_50_test``: the whole record weighted 0 on those samples and 1 after them, the
      held-out score (:func:`pipeline.data.window_views`);
    - ``ransim_u``: the 60 096-sample second record, weighted 0 on the 217 samples where the force
      sits exactly at :data:`DYKE_CLIP_N` (the load cell's saturation; its README), 1 elsewhere: the
      record is kept whole, so the model runs through the clipped stretches and is not scored there.

    The velocity the providers derived from the displacement is kept (it correlates 0.993 with
    ``np.gradient`` of the displacement); the models read it instead of differencing again. The
    time stamps of the files are printed to 0.1 ms; their mean step (0.33280 ms) is 1 / fs within
    2e-6, so the time axis is ``i / fs``.

    Parameters
    ----------
    root : the ``mr_damper_dyke_nees`` folder (default ``shared_data_root() / "mr_damper_dyke_nees"``).
    fit_fraction : the part of ``ranran_50`` in ``ranran_50_fit``, ``0 < fit_fraction < 1``.
    """
    if not 0.0 < fit_fraction < 1.0:
        raise ValueError(f"fit_fraction must be between 0 and 1 (exclusive); got {fit_fraction!r}")
    folder = _folder(root, "mr_damper_dyke_nees")
    recs = {name: _npz(folder / f"{name}.npz") for name in ("ranran_50", "ransim_u")}
    fs = float(recs["ranran_50"]["fs"])
    for name, rec in recs.items():
        if float(rec["fs"]) != fs:
            raise ValueError(f"{name} fs = {float(rec['fs'])} Hz differs from ranran_50's {fs} Hz")
        mean_step = float(rec["t_s"][-1] - rec["t_s"][0]) / (rec["t_s"].size - 1)
        if abs(mean_step * fs - 1.0) > 1e-4:
            raise ValueError(f"{name}: mean time step {mean_step} s does not match fs = {fs} Hz")
    ran, sim = recs["ranran_50"], recs["ransim_u"]
    n_fit = round(fit_fraction * ran["D_cm"].size)
    clipped = sim["F_N"] == DYKE_CLIP_N
    test_w = np.ones(ran["D_cm"].size)
    test_w[:n_fit] = 0.0
    parts = {
        "ranran_50": (ran, slice(None)),
        "ranran_50_fit": (ran, slice(0, n_fit)),
        "ranran_50_test": (ran, slice(None)),
        "ransim_u": (sim, slice(None)),
    }

    def col(key: str) -> dict[str, np.ndarray]:
        return {lab: rec[key][cut] for lab, (rec, cut) in parts.items()}

    ds = data.make_dataset(
        col("D_cm"),
        col("F_N"),
        fs,
        "displacement",
        "force",
        channels={"voltage": col("Y_V"), "velocity": col("V_cm_per_s")},
        weights={"ranran_50_test": test_w, "ransim_u": (~clipped).astype(float)},
        attrs={
            "source": "S. Dyke, Prototype MR Damper Characterization Tests Using White Noise, "
            "NEES-2012-1158 (doi:10.4231/D3V11VM6X)",
            "input_quantity": "damper displacement",
            "output_quantity": "damper force",
            "input_units": "cm",
            "output_units": "N",
            "voltage_units": "V",
            "velocity_units": "cm/s",
            "clipped_samples": int(clipped.sum()),
            "clip_level_N": DYKE_CLIP_N,
            "fit_samples": int(n_fit),
        },
    )
    starts = np.array([0, 0, 0, 0])
    return ds.assign_coords(
        record=("experiment", np.array(["ranran_50", "ranran_50", "ranran_50", "ransim_u"])),
        start_index=("experiment", starts),
    )


#: sample interval of the Labcontrol tests one dataset holds by default (66 of the 84 tests)
LABCONTROL_TS = 0.01
#: a test identical to another one (its README), left out
LABCONTROL_DUPLICATES = {"data_simulation_4_2_MRdamper": "ensaio1_2_2"}


def mr_damper_labcontrol(root: str | Path | None = None, *, ts: float = LABCONTROL_TS) -> xr.Dataset:
    """The Labcontrol (UTFPR) shaking-table tests of a small MR damper: harmonic strokes of about
    0.8-2.4 Hz and 2-25 mm; input position (mm) with the recorded velocity (mm/s) as the channel
    ``velocity``, output force (N). Units are inferred by the data's README (mm, mm/s, N).

    Three sampling rates in one set of 84 tests, and the layout has one ``fs``: a dataset holds the
    tests of one sample interval ``ts`` (from ``tests_index.csv``), one experiment per test, labelled
    by its test id, each of its own length (751-3001 samples, NaN padded): ``ts = 0.01`` s (the
    default) gives the 66 tests at 100 Hz less ``data_simulation_4_2_MRdamper``, an exact copy of
    ``ensaio1_2_2`` (:data:`LABCONTROL_DUPLICATES`), so 65; ``0.02`` the 17 at 50 Hz; ``0.015``
    ``ensaio15``. Nothing is resampled. The boolean coordinate ``post_processed`` marks the tests the
    README calls post-processed (an exactly symmetric force range and centred position:
    ``force_range_symmetric = 1`` in the index); they are kept, flagged. The tests are not marked
    periodic: each holds many strokes from the table's start, not one period of a steady state.

    Parameters
    ----------
    root : the ``mr_damper_labcontrol`` folder (default ``shared_data_root() / "mr_damper_labcontrol"``).
    ts : the sample interval in seconds, one of those in the index (0.01, 0.015, 0.02).
    """
    import pandas as pd

    folder = _folder(root, "mr_damper_labcontrol")
    index_path = folder / "tests_index.csv"
    if not index_path.is_file():
        raise FileNotFoundError(f"data file not found: {str(index_path)!r}")
    index = pd.read_csv(index_path)
    known = sorted(set(index["Ts_s"].astype(float)))
    if ts not in known:
        raise ValueError(f"ts = {ts!r} s is not a sample interval of the tests; they have {known}")
    tests = _npz(folder / "labcontrol_mr_damper_tests.npz")
    rows = index[(index["Ts_s"].astype(float) == ts) & ~index["test_id"].isin(list(LABCONTROL_DUPLICATES))]
    pos, force, vel, flags = {}, {}, {}, []
    for row in rows.itertuples():
        a = tests[row.test_id]
        if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] != row.n_samples:
            raise ValueError(
                f"test {row.test_id!r} has shape {a.shape}; the index says ({row.n_samples}, 3) "
                "[position, velocity, force]"
            )
        pos[row.test_id], vel[row.test_id], force[row.test_id] = a[:, 0], a[:, 1], a[:, 2]
        flags.append(bool(row.force_range_symmetric))
    ds = data.make_dataset(
        pos,
        force,
        1.0 / ts,
        "displacement",
        "force",
        channels={"velocity": vel},
        attrs={
            "source": "A. N. Vargas, shaking table with MR damper, Labcontrol UTFPR "
            "(doi:10.5281/zenodo.4445334)",
            "input_quantity": "table (damper) position",
            "output_quantity": "damper force",
            "input_units": "mm",
            "output_units": "N",
            "velocity_units": "mm/s",
            "units_note": "units inferred by the data's README, not stated by the source",
            "sample_interval_s": ts,
        },
    )
    return ds.assign_coords(post_processed=("experiment", np.array(flags)))


#: the RC column record's windows: fit the first 60 % of the load steps, score the last 40 %
RC_WINDOWS = {"first_60": (0.0, 0.6), "last_40": (0.6, 1.0)}


def rc_column(root: str | Path | None = None) -> xr.Dataset:
    """The quasi-static cyclic test of a rectangular RC column (Gill, Park & Priestley 1979, PEER
    Structural Performance Database): input lateral displacement (m), output lateral load
    normalised by the column's weight (-).

    No time base: the 481 rows are load steps, not equally spaced in time. The layout needs a
    uniform ``time``; it counts steps (``fs = 1``, ``time`` = step number, attribute
    ``time_base = "load steps"``), which only a rate-independent model may be fitted on
    (``bwbn``: :attr:`pipeline.models.base.Model.rate_independent`).

    Experiments, all three the whole record simulated from its first step: ``record`` (every
    step scored), ``first_60`` (steps 0-288 scored, :data:`RC_WINDOWS`) and ``last_40`` (steps
    289-480 scored), so a fit on ``first_60`` predicts ``last_40`` through the load history before it
    (:func:`pipeline.data.window_views`).

    Parameters
    ----------
    root : the ``rc_column_cyclic_peer`` folder (default ``shared_data_root() / "rc_column_cyclic_peer"``).
    """
    folder = _folder(root, "rc_column_cyclic_peer")
    f = _npz(folder / "rc_column_gill1979.npz")
    x, load = f["displacement_m"], f["lateral_load_normalized"]
    if x.shape != load.shape:
        raise ValueError(f"displacement has {x.size} steps but the load {load.size}")
    ds = data.make_dataset(
        {"record": x},
        {"record": load},
        1.0,
        "displacement",
        "force",
        attrs={
            "source": "Gill, Park & Priestley 1979 (PEER Structural Performance Database), as in "
            "sebin-oh/Bouc-Wen-class-model",
            "input_quantity": "lateral displacement",
            "output_quantity": "lateral load / weight",
            "input_units": "m",
            "output_units": "-",
            "time_base": "load steps",
            "time_units": "load step (fs = 1 counts steps; no time base)",
        },
    )
    return data.window_views(ds, "record", RC_WINDOWS)


#: the six impact tests, with magnet (mag) and without (mec)
DUFFING_HITS = ("mag_t1", "mag_t2", "mag_t3", "mec_t1", "mec_t2", "mec_t3")
#: seconds of each hit kept from the impact on
DUFFING_DURATION_S = 0.3
#: cut-off (Hz) of the zero-phase low-pass that keeps the first bending mode of the velocity
DUFFING_LOWPASS_HZ = 400.0


def duffing_beam(
    root: str | Path | None = None,
    *,
    duration: float = DUFFING_DURATION_S,
    lowpass_hz: float | None = DUFFING_LOWPASS_HZ,
    flip_velocity: bool = True,
) -> xr.Dataset:
    """Impact-hammer tests of a clamped-clamped beam with (``mag_t1..3``) and without
    (``mec_t1..3``) a permanent magnet acting on it: input hammer force (N), output beam velocity
    (m/s, laser vibrometer), fs = 10 kHz; one experiment per hit.

    Each record starts at its impact (the hammer force is 5-7 N at the first sample and peaks at
    sample 4 or 5), so a model started from rest there sees the whole hit. Only the first
    ``duration`` seconds are kept (default 0.3 s, 3000 samples, about 40 cycles of the first mode
    near 130-140 Hz): the velocity envelope falls to about a third of its peak by then, so they hold
    the amplitudes where a hardening spring matters; over a longer lightly damped ringing a
    frequency error of a fraction of a hertz dephases the whole tail, which leaves the least-squares
    cost a needle of a minimum (``mec_t1`` also has a second, light hit at 5.3 s).

    The velocity holds more than the first mode: Welch spectra of the first second peak at 129-139
    Hz (88-94 % of the power), 366, 491 and 903-908 Hz (most of the rest). A single-mode model
    cannot follow the higher modes, so by default the velocity is low-passed at ``lowpass_hz`` =
    400 Hz (4th-order Butterworth run forwards and backwards, zero phase, :func:`scipy.signal.sosfiltfilt`
    over the whole 10 s record before cutting it); ``lowpass_hz=None`` keeps it as measured. The
    force is kept as measured. The attribute ``output_lowpass_hz`` says which (0: none).

    Sign: the first bending mode of a clamped-clamped beam has one sign along the span, so its
    velocity right after a push has the sign of the force wherever it is measured; the recorded
    first-mode response is the opposite (after a brief positive blip at samples 3-4, during the
    hammer's contact, the velocity reaches -0.198 m/s at sample 10 of ``mag_t1`` and the low-passed
    velocity is -0.088 m/s at sample 11, with the force positive throughout): the vibrometer's axis
    points against the hammer's. The loader returns ``-v`` (attribute ``output_sign = -1``;
    ``flip_velocity=False`` keeps the recorded sign).

    Parameters
    ----------
    root : the ``duffing_beam_magnetic`` folder (default ``shared_data_root() / "duffing_beam_magnetic"``).
    duration : seconds kept from each record's start, ``0 < duration <= 10``.
    lowpass_hz : the velocity's low-pass cut-off in Hz, below the Nyquist frequency (5 kHz), or None.
    flip_velocity : return ``-v`` (default) or the velocity as recorded.
    """
    from scipy import signal

    folder = _folder(root, "duffing_beam_magnetic")
    f = _npz(folder / "impact_tests.npz")
    dt = float(np.median(np.diff(f[f"{DUFFING_HITS[0]}_t_s"])))
    fs = round(1.0 / dt, 6)
    n_all = f[f"{DUFFING_HITS[0]}_t_s"].size
    n = round(duration * fs)
    if not 2 <= n <= n_all:
        raise ValueError(f"duration = {duration!r} s must keep between 2 and {n_all} samples at {fs} Hz")
    if lowpass_hz is not None and not 0 < lowpass_hz < fs / 2:
        raise ValueError(
            f"lowpass_hz = {lowpass_hz!r} must be between 0 and the Nyquist frequency {fs / 2} Hz"
        )
    sos = signal.butter(4, lowpass_hz, fs=fs, output="sos") if lowpass_hz is not None else None
    forces, velocities = {}, {}
    for hit in DUFFING_HITS:
        t = f[f"{hit}_t_s"]
        data._check_time(t, fs, f"time of {hit}")
        v = f[f"{hit}_velocity_m_per_s"]
        forces[hit] = f[f"{hit}_force_N"][:n]
        v = signal.sosfiltfilt(sos, v) if sos is not None else v
        velocities[hit] = (-v if flip_velocity else v)[:n]
    ds = data.make_dataset(
        forces,
        velocities,
        fs,
        "force",
        "velocity",
        attrs={
            "source": "catarinaluz/non_linear_beam (GitHub, 2024), clamped-clamped beam impact tests",
            "input_quantity": "hammer force",
            "output_quantity": "beam velocity (laser vibrometer)",
            "input_units": "N",
            "output_units": "m/s",
            "duration_s": float(duration),
            "output_lowpass_hz": float(lowpass_hz or 0.0),
            "output_sign": -1 if flip_velocity else 1,
        },
    )
    return ds.assign_coords(magnet=("experiment", np.array([h.startswith("mag") for h in DUFFING_HITS])))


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
        if c == "periodic":  # a part of one period is no period of a steady state
            extra = bool(values[parent]) and start == 0 and stop == n
        coords[c] = ("experiment", np.append(values, extra))
    if "start_index" not in coords:
        zeros = np.zeros(ds.sizes["experiment"], dtype=np.int64)
        coords["start_index"] = ("experiment", np.append(zeros, start))
    return data.validate(out.assign_coords(coords))


#: data set name -> loader (each reads its own folder under the shared data root: the name, or
#: ``mr_damper_dyke_nees``, ``rc_column_cyclic_peer``, ``duffing_beam_magnetic``)
LOADERS: dict[str, Callable[..., xr.Dataset]] = {
    "silverbox": silverbox,
    "boucwen_benchmark": boucwen_benchmark,
    "mr_damper_keio": mr_damper_keio,
    "mr_damper_dyke": mr_damper_dyke,
    "mr_damper_labcontrol": mr_damper_labcontrol,
    "rc_column": rc_column,
    "duffing_beam": duffing_beam,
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
        help=f"the data set's folder (default: its folder under ${ENV_VAR} or shared/data by the repository)",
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
