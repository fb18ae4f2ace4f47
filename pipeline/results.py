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
