"""The results layout (README, "Results layout"), defined once: the runner fills it, the store writes it,
tables and notebooks read it.

Dims ``run``, ``generation`` (0 is the initial population), ``member``, ``param``, ``time``, and for
studies of a measured dataset ``experiment``. Sweep axes are plain coordinates on ``run`` (xarray
cannot store a MultiIndex in Zarr). When a store holds runs of several models, ``param`` is the union
of their parameter names and a run's entries for parameters its model lacks are NaN.

Every variable and coordinate carries CF-style ``long_name`` and, where it has one, ``units``
(:func:`cf_attrs`). Strings are fixed-width (numpy ``<U``, sized from the data).
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: data variables every run has, and their dims
VARIABLES: dict[str, tuple[str, ...]] = {
    "best_cost": ("run", "generation"),
    "best_params": ("run", "generation", "param"),
    "population": ("run", "generation", "member", "param"),
    "costs": ("run", "generation", "member"),
    "final_population": ("run", "member", "param"),
    "final_costs": ("run", "member"),
    "lower": ("run", "param"),
    "upper": ("run", "param"),
    "true_params": ("run", "param"),
    # 1 where DE and the refinement searched the parameter as ln|p| (scale: log), 0 where linearly
    "log_search": ("run", "param"),
}

#: the local refinement of DE's best (``de.polish``, :mod:`pipeline.polish`), NaN where it did not
#: run: its cost (the DE objective), vector, member simulations, seconds, and how it ended
#: (:data:`pipeline.polish.STATUS_NOT_FINITE` or ``scipy.optimize.least_squares``'s status). A run's
#: final estimate is the refined vector where ``polish_cost`` is below DE's best cost, else DE's best
#: (:func:`pipeline.results.final_estimate`); ``mse``, ``fit_percent`` and ``mse_clean`` describe
#: the final estimate
POLISH_VARIABLES: dict[str, tuple[str, ...]] = {
    "polish_cost": ("run",),
    "polish_params": ("run", "param"),
    "polish_n_evals": ("run",),
    "polish_wall_time": ("run",),
    "polish_status": ("run",),
}
VARIABLES.update(POLISH_VARIABLES)

#: runs on simulated records also store the record, the noise-free response and the clean MSE
SIMULATED_VARIABLES: dict[str, tuple[str, ...]] = {
    "input": ("run", "time"),
    "reference": ("run", "time"),
    "clean": ("run", "time"),
    "mse_clean": ("run",),
}

#: runs on a measured dataset store the eq. 8 MSE and the fit 100 (1 - NRMSE) of their best vector
#: on every experiment of the dataset (the cross-MSE matrix), while the dataset itself is stored
#: once, as ``data_input`` and ``data_output (experiment, time)``
DATA_VARIABLES: dict[str, tuple[str, ...]] = {
    "mse": ("run", "experiment"),
    "fit_percent": ("run", "experiment"),
    # the RMS error in output units over the scored samples (steady state, score window)
    "rmse": ("run", "experiment"),
}

STATUS_PENDING = "pending"
STATUS_DONE = "done"
#: a run that finished with a non-finite best cost (every member it ever held diverged)
STATUS_DIVERGED = "diverged"
#: a finished run holds data: done or diverged
FINISHED = (STATUS_DONE, STATUS_DIVERGED)


@dataclass(frozen=True)
class RunCoord:
    """A coordinate on ``run``.

    ``source`` is the :class:`pipeline.runner.RunSpec` attribute the sweep's template takes it from;
    coordinates without a source are written by the worker that runs the block, ``status`` last.
    ``dtype`` ``"U"`` is a fixed-width string sized from the data.
    """

    dtype: str
    long_name: str
    units: str | None = None
    source: str | None = None


RUN_COORDS: dict[str, RunCoord] = {
    "run_key": RunCoord("U", "unique key of the run (fixes its DE generator)", source="key"),
    "study": RunCoord("U", "study of the sweep", source="study"),
    "noise_kind": RunCoord("U", "kind of noise added to the simulated record", source="noise_kind"),
    "nsr": RunCoord("float64", "noise-to-signal ratio (ratio of standard deviations)", "%", "nsr"),
    "stage": RunCoord("int64", "stage of the study (eq. 13 range reduction, two-step fits)", source="stage"),
    "seed": RunCoord("int64", "seed index of the run within its study", source="seed"),
    "experiment": RunCoord(
        "U", "experiment the run fits ('simulated': a simulated record)", source="experiment"
    ),
    "fitted_on": RunCoord("U", "experiments of the dataset fitted, joined by '+'", source="experiment"),
    "fit": RunCoord("U", "name of the fit of a fits study ('' elsewhere)", source="fit"),
    "model": RunCoord("U", "model fitted", source="model"),
    "init_from": RunCoord(
        "U", "run whose final population started this one ('' if none)", source="init_from"
    ),
    "de_setting": RunCoord(
        "U", "named DE setting of a study comparing settings ('' if none)", source="de_setting"
    ),
    "de_strategy": RunCoord("U", "DE strategy", source="de.strategy"),
    "de_F": RunCoord("float64", "DE differential weight F", "1", "de.F"),
    "de_CR": RunCoord("float64", "DE crossover probability CR", "1", "de.CR"),
    "de_pop_size": RunCoord("int64", "DE population size", "1", "de.pop_size"),
    "wall_time": RunCoord("float64", "wall time of the run", "s"),
    "n_evals": RunCoord("int64", "cost evaluations of the run", "1"),
    "digest": RunCoord("U", "CRC-32 of the run's stored values (integrity check on resume)"),
    "status": RunCoord("U", "run status: pending, done or diverged"),
}

#: run coordinates a worker writes with the run's data (``status`` last); the others come from the plan
WORKER_COORDS = ("wall_time", "n_evals", "digest", "status")

#: long names and units of the data variables and the other dims' coordinates; the units of the
#: signals depend on the model's input and output kinds (:data:`KIND_UNITS`), filled in by the store
_ATTRS: dict[str, tuple[str, str | None]] = {
    "best_cost": ("best cost per generation (eq. 8 MSE plus eq. 10 penalty)", "%"),
    "best_params": ("best parameter vector per generation", None),
    "population": ("DE population per generation", None),
    "costs": ("cost of every member per generation (eq. 8 MSE plus eq. 10 penalty)", "%"),
    "final_population": ("final DE population", None),
    "final_costs": ("cost of every member of the final population", "%"),
    "lower": ("lower bound of the search box (a fixed parameter's value)", None),
    "upper": ("upper bound of the search box (a fixed parameter's value)", None),
    "true_params": ("true parameters of the simulated system (NaN for a measured system)", None),
    "input": ("measured input of the simulated record", None),
    "reference": ("reference the fit is compared with (noisy output)", None),
    "clean": ("noise-free response of the simulated system", None),
    "mse_clean": ("eq. 8 MSE of the final best vector against the noise-free response", "%"),
    "mse": ("eq. 8 MSE of the final best vector on each experiment", "%"),
    "fit_percent": ("fit 100 (1 - NRMSE) of the final best vector on each experiment", "%"),
    "rmse": ("RMS error of the final best vector on each experiment (scored samples)", None),
    "log_search": ("1 where DE searched ln|p| (model.params.NAME.scale=log), 0 where p", "1"),
    "polish_cost": ("cost of the locally refined vector (eq. 8 MSE; NaN: not refined)", "%"),
    "polish_params": ("locally refined parameter vector (NaN: not refined)", None),
    "polish_n_evals": ("member simulations of the local refinement", "1"),
    "polish_wall_time": ("wall time of the local refinement", "s"),
    "polish_status": ("least_squares status of the refinement (-2: DE's best not finite)", "1"),
    "data_input": ("measured input of each experiment", None),
    "data_output": ("measured output of each experiment", None),
    "data_n_samples": ("samples of each experiment (the rest is padding)", "1"),
    "generation": ("DE generation (0: the initial population)", None),
    "member": ("member of the DE population", None),
    "param": ("model parameter", None),
    "time": ("time", "s"),
}

#: SI units of each input and output kind
KIND_UNITS = {
    "force": "N",
    "displacement": "m",
    "velocity": "m s-1",
    "acceleration": "m s-2",
    "base_acceleration": "m s-2",
}

#: the variables whose unit is that of the input, or of the output
INPUT_SIGNALS = ("input", "data_input")
OUTPUT_SIGNALS = ("reference", "clean", "data_output", "rmse")


def cf_attrs(name: str, input_kind: str | None = None, output_kind: str | None = None) -> dict[str, str]:
    """CF ``long_name`` and ``units`` (where ``name`` has a unit) of a variable or coordinate."""
    if name in RUN_COORDS:
        long_name, units = RUN_COORDS[name].long_name, RUN_COORDS[name].units
    else:
        long_name, units = _ATTRS.get(name, (name.replace("_", " "), None))
    if name in INPUT_SIGNALS and input_kind:
        long_name, units = f"{long_name} ({input_kind})", KIND_UNITS.get(input_kind)
    if name in OUTPUT_SIGNALS and output_kind:
        long_name, units = f"{long_name} ({output_kind})", KIND_UNITS.get(output_kind)
    return {"long_name": long_name, **({"units": units} if units else {})}


def fill_value(dtype: str):
    """What an unwritten entry holds: NaN, -1 or the empty string."""
    kind = np.dtype(dtype).kind
    return {"f": np.nan, "i": -1, "U": ""}[kind]


def string_array(values: Sequence[str], min_width: int = 1) -> np.ndarray:
    """Fixed-width strings as wide as the longest value: never truncated."""
    values = [str(v) for v in values]
    width = max([min_width, *map(len, values)])
    return np.array(values, dtype=f"<U{width}")


def coord_array(name: str, values: Sequence) -> np.ndarray:
    """The values of run coordinate ``name`` in its stored dtype."""
    dtype = RUN_COORDS[name].dtype
    return string_array(values) if dtype == "U" else np.asarray(values, dtype=dtype)


def spec_coords(specs: Sequence, on_data: bool) -> dict[str, np.ndarray]:
    """The planned run coordinates of ``specs`` (:class:`pipeline.runner.RunSpec`): every coordinate
    with a source. On a measured dataset ``experiment`` is the dataset's dim, so the experiments a
    run fits are ``fitted_on``; on simulated records there is no ``fitted_on``."""
    skip = "experiment" if on_data else "fitted_on"
    out = {}
    for name, coord in RUN_COORDS.items():
        if coord.source is None or name == skip:
            continue
        values = []
        for s in specs:
            v = s
            for part in coord.source.split("."):
                v = getattr(v, part, "")
            values.append(v)
        out[name] = coord_array(name, values)
    return out
