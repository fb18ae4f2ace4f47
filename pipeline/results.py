"""Reading stored results: for tables, figures and notebooks."""

from pathlib import Path

import xarray as xr

from pipeline.schema import STATUS_DONE


def open_results(path: str | Path, *, done_only: bool = True) -> xr.Dataset:
    """Open a results store lazily, ``run`` indexed by the run key.

    Parameters
    ----------
    path : a ``results.zarr`` store, or the output folder holding one.
    done_only : keep only the runs whose status is done (the others hold no data yet).

    Returns
    -------
    xarray.Dataset in the DESIGN.md results layout.
    """
    path = Path(path)
    if (path / "results.zarr").exists():
        path = path / "results.zarr"
    if not path.exists():
        raise FileNotFoundError(f"no results store at {path}")
    ds = xr.open_zarr(path, consolidated=False)
    ds = ds.assign_coords(run=ds["run_key"].values)
    if done_only:
        ds = ds.isel(run=(ds["status"] == STATUS_DONE).values)
    return ds


#: per-run variables small enough to hold in memory for tables and figures
SUMMARY_VARIABLES = (
    "best_cost",
    "best_params",
    "mse_clean",
    "true_params",
    "lower",
    "upper",
    "mse",
    "fit_percent",
    "rmse",
)


def final_summary(ds: xr.Dataset) -> xr.Dataset:
    """Each run's final best vector and cost with its truth, box and clean MSE, loaded in memory.

    Reading these once, rather than indexing the lazy store per table row, keeps tables fast.
    """
    present = [v for v in SUMMARY_VARIABLES if v in ds]
    out = ds[present].drop_vars([c for c in ds.coords if c not in ds[present].coords], errors="ignore")
    return out.isel(generation=-1).load()
