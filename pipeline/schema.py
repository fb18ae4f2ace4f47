"""The results layout (DESIGN.md section 2), shared by the runner that fills it and the store that
writes it, so that the two cannot drift apart.

Dims ``run``, ``generation`` (0 is the initial population), ``member``, ``param``, ``time``, and for
studies of a measured dataset ``experiment``. Sweep axes are plain coordinates on ``run`` (xarray
cannot store a MultiIndex in Zarr). When a store holds runs of several models, ``param`` is the union
of their parameter names and a run's entries for parameters its model lacks are NaN.
"""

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
}

#: coordinates on ``run`` and their dtypes; ``status`` is written last. ``experiment`` is "simulated"
#: for runs on simulated records; runs on a measured dataset have ``fitted_on`` instead (the labels of
#: the experiments fitted, joined by "+"), since there ``experiment`` is the dataset's dimension.
#: ``init_from`` is the run whose final population started this one (two-step method), else ""
RUN_COORDS: dict[str, str] = {
    "run_key": "<U160",
    "study": "<U32",
    "noise_kind": "<U32",
    "nsr": "float64",
    "stage": "int64",
    "seed": "int64",
    "experiment": "<U64",
    "fitted_on": "<U160",
    "model": "<U64",
    "init_from": "<U160",
    "de_setting": "<U64",
    "de_strategy": "<U16",
    "de_F": "float64",
    "de_CR": "float64",
    "de_pop_size": "int64",
    "wall_time": "float64",
    "n_evals": "int64",
    "status": "<U16",
}

#: run coordinates every store has, whatever its study; the others are present when a sweep sets them
ALWAYS_RUN_COORDS = ("run_key", "wall_time", "n_evals", "status")

STATUS_PENDING = "pending"
STATUS_DONE = "done"


def fill_value(dtype: str):
    """What an unwritten entry holds: NaN, -1 or the empty string."""
    kind = np.dtype(dtype).kind
    return {"f": np.nan, "i": -1, "U": ""}[kind]
