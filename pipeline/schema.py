"""The results layout (DESIGN.md section 2), shared by the runner that fills it and the store that
writes it, so that the two cannot drift apart.

Dims ``run``, ``generation`` (0 is the initial population), ``member``, ``param``, ``time``. Sweep
axes are plain coordinates on ``run`` (xarray cannot store a MultiIndex in Zarr).
"""

import numpy as np

#: data variables and their dims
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
    "input": ("run", "time"),
    "reference": ("run", "time"),
    "clean": ("run", "time"),
    "mse_clean": ("run",),
}

#: coordinates on ``run`` and their dtypes; ``status`` is written last
RUN_COORDS: dict[str, str] = {
    "run_key": "<U160",
    "study": "<U32",
    "noise_kind": "<U32",
    "nsr": "float64",
    "stage": "int64",
    "seed": "int64",
    "experiment": "<U64",
    "wall_time": "float64",
    "n_evals": "int64",
    "status": "<U16",
}

STATUS_PENDING = "pending"
STATUS_DONE = "done"


def fill_value(dtype: str):
    """What an unwritten entry holds: NaN, -1 or the empty string."""
    kind = np.dtype(dtype).kind
    return {"f": np.nan, "i": -1, "U": ""}[kind]
