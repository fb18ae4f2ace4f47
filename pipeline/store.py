"""The Zarr results store: a template written first, then each finished run into its own region.

Crash safety rests on three rules. The template (every array, metadata and the run coordinates) is
written once before any run is dispatched; one chunk per run along ``run`` means no two runs share
a chunk; and a run's ``status`` is written only after all its data, so a run interrupted half-way is
never marked done and is simply recomputed on resume. Only the driver process writes.

Zarr format 2 is used because its fixed-width strings are a stable, portable encoding; strings in
format 3 are not yet specified and zarr-python warns that they may become unreadable.
"""

import asyncio
import contextlib
import fcntl
import hashlib
import json
import os
import shutil
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import dask.array as da
import numpy as np
import xarray as xr
import zarr.api.asynchronous as zarr_async
from zarr.core.sync import sync

from pipeline.schema import ALWAYS_RUN_COORDS, RUN_COORDS, STATUS_PENDING, fill_value

STORE_FORMAT = "pipeline-results/1"
ZARR_FORMAT = 2


#: run coordinates fixed when the template is written; a run's write leaves them alone
_TEMPLATE_COORDS = (
    "de_setting",
    "de_strategy",
    "de_F",
    "de_CR",
    "de_pop_size",
    "run_key",
    "study",
    "noise_kind",
    "nsr",
    "stage",
    "seed",
    "experiment",
    "fitted_on",
    "model",
    "init_from",
)


class StoreError(RuntimeError):
    """The path holds something that is not this sweep's store, or another process is writing it;
    nothing was written to it."""


@contextlib.contextmanager
def writer_lock(path: Path) -> Iterator[None]:
    """Hold the one-writer lock of the store at ``path`` (a ``.lock`` file beside it).

    ``flock`` is released by the kernel when the holder dies, so a killed sweep never leaves a stale
    lock behind; a second sweep into the same folder is refused instead of racing the first.
    """
    lock_path = Path(path).with_name(Path(path).name + ".lock")
    with open(lock_path, "a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            raise StoreError(
                f"{path} is being written by {holder}; wait for it to finish or choose another hydra.run.dir"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()}")
        handle.flush()
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def signature(run_keys: Sequence[str], sizes: dict[str, int], axes: dict[str, Sequence]) -> str:
    """What makes a store the same sweep: its run keys, array sizes and axis labels."""
    text = json.dumps(
        [list(run_keys), sorted(sizes.items()), {k: [str(v) for v in axes[k]] for k in sorted(axes)}]
    )
    return hashlib.sha256(text.encode()).hexdigest()


def _template(
    coords: dict[str, Sequence],
    variables: dict[str, tuple[str, ...]],
    axes: dict[str, np.ndarray],
    extra: xr.Dataset | None,
    attrs: dict[str, Any],
) -> xr.Dataset:
    n_runs = len(coords["run_key"])
    shape = {"run": n_runs, **{dim: len(values) for dim, values in axes.items()}}
    data_vars = {}
    for name, dims in variables.items():
        dims_shape = tuple(shape[d] for d in dims)
        chunks = (1, *dims_shape[1:])
        # dask-backed so that compute=False writes metadata only: no chunk is written for a pending run
        data_vars[name] = (dims, da.full(dims_shape, np.nan, chunks=chunks))
    run_coords = {}
    for name, dtype in RUN_COORDS.items():
        if name not in coords and name not in ALWAYS_RUN_COORDS:
            continue
        if name in coords:
            values = np.asarray(coords[name]).astype(dtype)
        elif name == "status":
            values = np.full(n_runs, STATUS_PENDING, dtype=dtype)
        else:
            values = np.full(n_runs, fill_value(dtype), dtype=dtype)
        run_coords[name] = ("run", values)
    ds = xr.Dataset(
        data_vars,
        coords={**run_coords, **{dim: (dim, np.asarray(v)) for dim, v in axes.items()}},
        attrs=attrs,
    )
    return ds if extra is None else ds.merge(extra, combine_attrs="drop_conflicts")


class ResultsStore:
    """A sweep's store at ``path``. Use :meth:`open_or_create`."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._arrays = None
        self._params: list[str] | None = None

    @classmethod
    def open_or_create(
        cls,
        path: Path,
        coords: dict[str, Sequence],
        variables: dict[str, tuple[str, ...]],
        axes: dict[str, np.ndarray],
        attrs: dict[str, Any],
        extra: xr.Dataset | None = None,
    ) -> "ResultsStore":
        """Create the template, or reopen a store this same sweep made (to resume it).

        Parameters
        ----------
        path : where the store lives.
        coords : run coordinates, each a sequence over runs; ``run_key`` is required.
        variables : per-run data variables and their dims (from :mod:`pipeline.schema`).
        axes : the values of every other dim: ``generation``, ``member``, ``param``, ``time``, ...
        attrs : stored as dataset attributes (the resolved config, versions, commit).
        extra : store-level variables written with the template (a measured dataset).

        Raises
        ------
        StoreError
            if ``path`` exists but is not a store of this sweep; it is left untouched.
        """
        path = Path(path)
        axes = {dim: np.asarray(v) for dim, v in axes.items()}
        sig = signature(
            coords["run_key"],
            {d: len(v) for d, v in axes.items()},
            {d: v for d, v in axes.items() if d in ("param", "experiment")},
        )
        if path.exists():
            try:
                existing = xr.open_zarr(path, consolidated=False)
            except Exception as err:
                raise StoreError(
                    f"{path} exists but is not a readable Zarr store ({err}); "
                    "move it away or choose another hydra.run.dir"
                ) from None
            if existing.attrs.get("store_format") != STORE_FORMAT:
                raise StoreError(
                    f"{path} is not a pipeline results store (store_format="
                    f"{existing.attrs.get('store_format')!r}); nothing was overwritten"
                )
            if existing.attrs.get("signature") != sig:
                raise StoreError(
                    f"{path} holds a different sweep (other runs, sizes or parameters); "
                    "nothing was overwritten: choose another hydra.run.dir"
                )
            return cls(path)
        attrs = {**attrs, "store_format": STORE_FORMAT, "signature": sig}
        template = _template(coords, variables, axes, extra, attrs)
        tmp = path.with_name(path.name + ".partial")
        if tmp.exists():
            shutil.rmtree(tmp)  # a template whose writing was interrupted holds no results
        # every run variable, coordinates included, one chunk per run: no write touches another run's chunk
        encoding = {name: {"chunks": (1,)} for name in RUN_COORDS if name in template.variables}
        template.to_zarr(
            tmp, mode="w-", compute=False, zarr_format=ZARR_FORMAT, consolidated=False, encoding=encoding
        )
        os.replace(tmp, path)  # the store appears only once its template is complete
        return cls(path)

    def append_rows(
        self, coords: dict[str, Sequence], variables: dict[str, tuple[str, ...]], axes: dict
    ) -> None:
        """Add pending rows for new runs (their coordinates written, their data not yet): for studies
        whose runs are decided as they go, such as the diagnosis. Only the one writer calls this."""
        # appending rewrites the group's attributes: carry the existing ones over
        attrs = dict(xr.open_zarr(self.path, consolidated=False).attrs)
        rows = _template(coords, variables, {k: v for k, v in axes.items()}, None, attrs)
        rows = rows.drop_vars([d for d in axes if d in rows.variables])
        rows.to_zarr(self.path, append_dim="run", compute=False, consolidated=False)
        self._arrays = None  # shapes changed: reopen before the next write

    def keys(self) -> np.ndarray:
        """The run key of every row."""
        return xr.open_zarr(self.path, consolidated=False)["run_key"].values

    def status(self) -> np.ndarray:
        """The status of every run, read fresh from disk."""
        return xr.open_zarr(self.path, consolidated=False)["status"].values

    def write_runs(self, runs: Sequence[tuple[int, xr.Dataset]]) -> None:
        """Write finished runs, each a dataset with ``run`` of length 1, into their rows; then
        their statuses, so that a crash in between leaves them pending, never half done.

        Each assignment replaces whole chunks of one run only (one chunk per run). All arrays of a
        batch are written concurrently through zarr's asynchronous API: a write costs about a
        millisecond of latency per array and little else, so one batch of many runs amortises it.
        """
        if runs:
            sync(self._write_async(runs))

    def _row(self, name: str, run: xr.Dataset) -> np.ndarray:
        """Run ``run``'s values of ``name`` laid out as one row of the store's array: a model with
        fewer parameters, or a smaller population, than the store's leaves NaN in the rest. Plain
        numpy: xarray's reindex and pad deep-copy attributes and cost more than the write itself."""
        var = run[name]
        values = np.asarray(var.values[0]).astype(RUN_COORDS.get(name, "float64"))
        for axis, dim in enumerate(var.dims[1:]):
            if dim == "param" and list(run["param"].values) != self._params:
                where = [self._params.index(str(p)) for p in run["param"].values]
            elif dim in ("member", "generation") and values.shape[axis] < self._sizes[dim]:
                where = list(range(values.shape[axis]))
            else:
                continue
            shape = list(values.shape)
            shape[axis] = len(self._params) if dim == "param" else self._sizes[dim]
            full = np.full(shape, np.nan)
            full[(slice(None),) * axis + (where,)] = values
            values = full
        return values

    async def _write_async(self, runs: Sequence[tuple[int, xr.Dataset]]) -> None:
        if self._arrays is None:  # metadata never changes after the template: open the arrays once
            group = await zarr_async.open_group(self.path, mode="r+", zarr_format=ZARR_FORMAT)
            names = [n async for n in group.array_keys() if n not in _TEMPLATE_COORDS]
            arrays = await asyncio.gather(*(group.getitem(n) for n in names))
            self._arrays = {n: a for n, a in zip(names, arrays, strict=True) if a.ndim and _is_run_array(a)}
            self._params = [str(p) for p in (await (await group.getitem("param")).getitem(slice(None)))]
            self._sizes = {d: (await group.getitem(d)).shape[0] for d in ("member", "generation")}
        arrays = self._arrays

        await asyncio.gather(
            *(
                arrays[n].setitem(i, self._row(n, run))
                for i, run in runs
                for n in arrays
                if n != "status" and n in run
            )
        )
        await asyncio.gather(*(arrays["status"].setitem(i, self._row("status", run)) for i, run in runs))


def _is_run_array(array) -> bool:
    """Whether an array lies along ``run`` (zarr v2 keeps xarray's dim names in its attributes)."""
    dims = array.attrs.get("_ARRAY_DIMENSIONS", [])
    return bool(dims) and dims[0] == "run"
