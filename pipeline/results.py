"""Reading stored results: for tables, figures and notebooks."""

from pathlib import Path

import numpy as np
import xarray as xr
import zarr

from pipeline.schema import FINISHED, RUN_COORDS


def store_path(path: str | Path) -> Path:
    """The ``results.zarr`` at ``path``, or inside the output folder ``path``."""
    path = Path(path)
    if (path / "results.zarr").exists():
        path = path / "results.zarr"
    if not path.exists():
        raise FileNotFoundError(f"no results store at {path}")
    return path


def check_store(path: str | Path) -> None:
    """Verify every finished block of a store (:meth:`pipeline.store.ResultsStore.verify`) and
    refuse a damaged one, naming the first damaged file in one line.

    Raises
    ------
    StoreError
        naming the file; rerunning the sweep's command recomputes the damaged runs.
    """
    from pipeline.store import ResultsStore, StoreError, read_attrs

    path = store_path(path)
    read_attrs(path)
    store = ResultsStore(path, mode="r")
    status, damage = store.status()
    damage += store.verify(status)
    if damage:
        first = damage[0]
        more = f" (and {len(damage) - 1} more damaged blocks)" if len(damage) > 1 else ""
        raise StoreError(
            f"{path / first.file} is damaged ({first.reason}){more}; rerun the sweep's command to "
            "recompute its runs"
        )


def open_results(path: str | Path, *, done_only: bool = True) -> xr.Dataset:
    """Open a results store: the run coordinates in memory and indexed, the data lazy (dask).

    ``run`` is indexed by the run key; every other run coordinate (``nsr``, ``study``, ``seed``,
    ``status``, ...) is a plain numpy coordinate, so that ``ds.where(ds.nsr == 10, drop=True)``,
    ``ds.isel(run=ds.nsr == 10)`` and ``ds.groupby("nsr").mean()`` work as on any dataset.

    Parameters
    ----------
    path : a ``results.zarr`` store, or the output folder holding one.
    done_only : keep only the finished runs (status done or diverged): the others hold no data yet.

    Returns
    -------
    xarray.Dataset in the results layout of the README ("Results layout") (see :mod:`pipeline.store`).
    """
    path = store_path(path)
    # consolidated once a sweep has ended; a store being written is read array by array
    consolidated = (path / ".zmetadata").exists()
    ds = xr.open_zarr(path, consolidated=consolidated)
    names = [n for n in RUN_COORDS if n in ds.variables and ds[n].dims == ("run",)]
    # read straight through zarr: a dask graph per coordinate costs more than the reads
    group = (zarr.open_consolidated if consolidated else zarr.open_group)(path, mode="r", zarr_format=2)
    coords = {n: group[n][:] for n in names}
    ds = ds.assign_coords(
        {name: xr.Variable(("run",), values, ds[name].attrs) for name, values in coords.items()}
    )
    ds = ds.assign_coords(run=xr.Variable(("run",), coords["run_key"], {"long_name": "run key"}))
    if done_only:
        ds = ds.isel(run=np.isin(coords["status"], FINISHED))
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


def final_estimate(ds: xr.Dataset) -> xr.Dataset:
    """Each run's final estimate, by the one rule of the package: the locally refined vector where
    refining lowered DE's best cost (:func:`pipeline.polish.polish_accepted`), else DE's best.

    Parameters
    ----------
    ds : a results store (or a selection of its runs).

    Returns
    -------
    xarray.Dataset in memory with ``final_params (run, param)``, ``final_cost (run)``, ``polished
    (run)`` and DE's own best, ``de_params (run, param)`` and ``de_cost (run)`` (penalty included).
    The per-run ``mse``, ``fit_percent`` and ``mse_clean`` describe the final estimate.
    """
    from pipeline.polish import polish_accepted

    # DE's best from the final population: unlike the history's last generation it is never
    # padding, whatever the generations of the store's other runs
    costs = np.asarray(ds["final_costs"].values, dtype=float)
    costs[np.isnan(costs)] = np.inf
    pick = np.argmin(costs, axis=1) if costs.size else np.zeros(0, dtype=int)
    rows = np.arange(costs.shape[0])
    run_coords = {c: ds[c] for c in ds["final_costs"].coords if ds[c].dims == ("run",)}
    de_cost = costs[rows, pick]
    de_params = np.asarray(ds["final_population"].transpose("run", "member", "param").values)[rows, pick]
    if "polish_cost" in ds:
        polish_cost = np.asarray(ds["polish_cost"].values, dtype=float)
        polished = polish_accepted(de_cost, polish_cost)
        polish_params = np.asarray(ds["polish_params"].transpose("run", "param").values)
        final_params = np.where(polished[:, None], polish_params, de_params)
        final_cost = np.where(polished, polish_cost, de_cost)
    else:  # a store written before the refinement existed
        polished = np.zeros(de_cost.shape, dtype=bool)
        final_params, final_cost = de_params, de_cost
    return xr.Dataset(
        {
            "final_params": (("run", "param"), final_params),
            "final_cost": ("run", final_cost),
            "polished": ("run", polished),
            "de_params": (("run", "param"), de_params),
            "de_cost": ("run", de_cost),
        },
        coords={**run_coords, "param": ds["param"].values},
    )
