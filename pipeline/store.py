"""The Zarr results store: a template written first, then blocks of runs written by the workers.

Layout. Every per-run array is chunked along ``run`` in blocks of ``B`` consecutive runs (the store's
``block_size`` attribute) and whole along every other dim, so a store holds one file per array per
block, however many runs it has. Strings are fixed-width (numpy ``<U``, as wide as the longest
value: never truncated), which Zarr format 2 stores as plain arrays readable by zarr-python 2 and 3
and by xarray without a custom codec. Zarr format 3 is not used because its string encoding is not
yet specified and zarr-python warns that it may change.

Who writes what. The driver writes the template once, before any run is dispatched: every array's
metadata, the planned run coordinates, the axes, the dataset of a data sweep, and ``status``
"pending"; it appears under its final name only once complete. A block's task then runs its runs
and writes their rows of every data variable and worker coordinate through zarr's public API,
``status`` last, so a task killed half-way leaves its runs pending and they are simply recomputed on
resume. The tasks of one stage own disjoint chunks; a chunk holding the end of one stage and the
start of the next is written by the second stage only after the first is complete (the workers
must share a filesystem with the driver: a LocalCluster, or SLURM/PBS on a shared filesystem).

Integrity. With its status each run stores a BLAKE2b digest of its stored values; on resume every
finished block is read back and checked (:meth:`ResultsStore.verify`): a chunk that is missing,
empty, unreadable or altered marks its runs pending again, naming the file. The metadata is
consolidated once a sweep ends (:meth:`ResultsStore.finish`).
"""

import contextlib
import hashlib
import json
import os
import platform
import shutil
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numcodecs
import numpy as np
import zarr

from pipeline.schema import (
    FINISHED,
    RUN_COORDS,
    STATUS_DIVERGED,
    STATUS_DONE,
    STATUS_PENDING,
    WORKER_COORDS,
    cf_attrs,
    fill_value,
    string_array,
)

STORE_FORMAT = "pipeline-results/2"
ZARR_FORMAT = 2
#: bytes of a run's digest (16 hex characters)
DIGEST_BYTES = 8
#: fixed dtypes of the coordinates a worker writes
WORKER_DTYPES = {
    "wall_time": "float64",
    "n_evals": "int64",
    "digest": f"<U{2 * DIGEST_BYTES}",
    "status": f"<U{max(len(STATUS_PENDING), len(STATUS_DONE), len(STATUS_DIVERGED))}",
}
#: fast, lossless; readable by every zarr-python
COMPRESSOR = numcodecs.Blosc(cname="lz4", clevel=5, shuffle=numcodecs.Blosc.SHUFFLE)
CONSOLIDATED = ".zmetadata"


class StoreError(RuntimeError):
    """The path holds something that is not this sweep's store, another process is writing it, or
    it is damaged beyond repair; nothing was written to it."""


# ---------------------------------------------------------------- the one-writer lock


def lock_path(path: Path) -> Path:
    """The lock file of the store at ``path``: beside it, ``results.zarr.lock``."""
    return Path(path).with_name(Path(path).name + ".lock")


def check_not_busy(path: Path) -> None:
    """Refuse a store another process is writing, creating nothing (a lock file exists only where
    a sweep has run: where there is none, nobody writes)."""
    lock = lock_path(path)
    if lock.exists():
        with writer_lock(path):
            pass


@contextlib.contextmanager
def writer_lock(path: Path) -> Iterator[None]:
    """Hold the one-writer lock of the store at ``path`` (:func:`lock_path`).

    An OS lock (``filelock``: ``flock`` on POSIX, ``msvcrt`` on Windows) is released by the kernel
    when its holder dies, so a killed sweep never leaves a stale lock behind; a second sweep into
    the same folder is refused instead of racing the first.
    """
    import filelock

    where = lock_path(path)
    lock = filelock.FileLock(where, timeout=0)
    try:
        lock.acquire()
    except filelock.Timeout:
        holder = where.read_text().strip() if where.exists() else ""
        raise StoreError(
            f"{path} is being written by {holder or 'another process'}; wait for it to finish or "
            "choose another hydra.run.dir"
        ) from None
    try:
        where.write_text(f"pid {os.getpid()} on {platform.node()}")  # named to a refused second writer
        yield
    finally:
        lock.release()


# ---------------------------------------------------------------- identity


def read_attrs(path: Path) -> dict[str, Any]:
    """The store's attributes, refusing a path that is no readable pipeline store."""
    try:
        group = zarr.open_group(path, mode="r", zarr_format=ZARR_FORMAT)
        attrs = dict(group.attrs)
    except Exception as err:
        raise StoreError(
            f"{path} exists but is not a readable Zarr store ({err}); "
            "move it away or choose another hydra.run.dir"
        ) from None
    if attrs.get("store_format") != STORE_FORMAT:
        raise StoreError(
            f"{path} is not a pipeline results store of this version (store_format="
            f"{attrs.get('store_format')!r}, expected {STORE_FORMAT!r}); nothing was overwritten"
        )
    return attrs


def check_identity(path: Path, identity: dict[str, Any]) -> None:
    """Refuse to resume a store made with other settings, naming the first key that differs.

    ``identity`` is a flat mapping of everything that determines a run's result; the store keeps
    its own as JSON in the ``identity`` attribute and the two are compared key by key.
    """
    stored = json.loads(read_attrs(path).get("identity", "{}"))
    current = json.loads(json.dumps(identity))
    missing = "(not set)"
    for key in [*current, *(k for k in stored if k not in current)]:
        old, new = stored.get(key, missing), current.get(key, missing)
        if old != new:
            raise StoreError(
                f"{path} was made with other settings: {key} = {_show(old)} there, {_show(new)} now; "
                "nothing was changed (rerun with the stored settings to resume it, or choose another "
                "hydra.run.dir)"
            )


def _show(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, str) or value == "(not set)" else repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


# ---------------------------------------------------------------- layout


@dataclass(frozen=True)
class Layout:
    """What a worker needs to write a block (plain data: it pickles)."""

    path: str
    block: int
    #: the per-run data variables and their dims
    variables: tuple[tuple[str, tuple[str, ...]], ...]
    #: the store's ``param`` axis, and the sizes of its other axes
    params: tuple[str, ...]
    sizes: tuple[tuple[str, int], ...]

    def shape(self, dims: tuple[str, ...], n: int) -> tuple[int, ...]:
        sizes = dict(self.sizes)
        return (n, *(sizes[d] for d in dims[1:]))


def digest_names(layout: Layout) -> list[str]:
    """The arrays a run's digest covers: every data variable and ``n_evals`` (not the wall time,
    which a repeated run does not reproduce)."""
    return sorted([name for name, _ in layout.variables] + ["n_evals"])


def run_digest(rows: dict[str, np.ndarray], names: Sequence[str]) -> str:
    """BLAKE2b of one run's values of ``names``, in the store's dtypes."""
    h = hashlib.blake2b(digest_size=DIGEST_BYTES)
    for name in names:
        h.update(name.encode())
        h.update(np.ascontiguousarray(rows[name]).tobytes())
    return h.hexdigest()


def chunk_file(name: str, ndim: int, block: int) -> str:
    """The file of block ``block`` of array ``name`` (Zarr format 2, ``.`` separator)."""
    return f"{name}/{'.'.join([str(block)] + ['0'] * (ndim - 1))}"


# ---------------------------------------------------------------- writing blocks (workers)


def _writing():
    """Every chunk written is stored, even one equal to the fill value (zarr skips those by
    default): each block then has exactly one file per array, and a missing one is damage."""
    return zarr.config.set({"array.write_empty_chunks": True})


@dataclass(frozen=True)
class BlockWrite:
    """What a block's task reports to the driver: counts and timings, never run data."""

    rows: tuple[int, ...]
    done: int
    diverged: tuple[str, ...]
    write_seconds: float


def _row(layout: Layout, name: str, dims: tuple[str, ...], run) -> np.ndarray:
    """Run ``run``'s values of ``name`` laid out as one row of the store's array: a model with
    fewer parameters, or a smaller population or history, than the store's leaves NaN in the rest.
    Plain numpy: xarray's reindex and pad deep-copy attributes and cost more than the write."""
    var = run[name]
    values = np.asarray(var.values[0], dtype="float64")
    shape = layout.shape(dims, 1)[1:]
    if values.shape == shape and ("param" not in dims or tuple(run["param"].values) == layout.params):
        return values
    full = np.full(shape, np.nan)
    index = []
    for axis, dim in enumerate(dims[1:]):
        if dim == "param":
            index.append([layout.params.index(str(p)) for p in run["param"].values])
        else:
            index.append(np.arange(values.shape[axis]))
    full[np.ix_(*index)] = values
    return full


def write_block(layout: Layout, rows: Sequence[int], runs: Sequence[Any]) -> BlockWrite:
    """Write finished runs into their rows: data, wall times, evaluations and digests, then status.

    Parameters
    ----------
    layout : the store's layout (:meth:`ResultsStore.layout`).
    rows : the runs' row indices, all inside one block (chunk) that no other task writes now.
    runs : each a one-run dataset from :func:`pipeline.runner.run_one`, or None for a run that
        failed (left pending, its rows NaN).
    """
    import time

    start = time.perf_counter()
    n = len(rows)
    names = digest_names(layout)
    values = {name: np.full(layout.shape(dims, n), np.nan) for name, dims in layout.variables}
    coords = {
        "wall_time": np.full(n, np.nan),
        "n_evals": np.full(n, -1, dtype="int64"),
        "digest": np.full(n, "", dtype=WORKER_DTYPES["digest"]),
        "status": np.full(n, STATUS_PENDING, dtype=WORKER_DTYPES["status"]),
    }
    diverged = []
    for i, run in enumerate(runs):
        if run is None:
            continue
        for name, dims in layout.variables:
            if name in run:
                values[name][i] = _row(layout, name, dims, run)
        coords["wall_time"][i] = float(run["wall_time"].values[0])
        coords["n_evals"][i] = int(run["n_evals"].values[0])
        one = {name: values[name][i] for name in names if name != "n_evals"}
        one["n_evals"] = coords["n_evals"][i : i + 1]
        coords["digest"][i] = run_digest(one, names)
        if np.isfinite(float(run["best_cost"].values[0][-1])):  # its own last generation, not padding
            coords["status"][i] = STATUS_DONE
        else:
            coords["status"][i] = STATUS_DIVERGED
            diverged.append(str(run["run_key"].values[0]))
    segments = _segments(rows)
    with _writing():
        group = zarr.open_group(layout.path, mode="r+", zarr_format=ZARR_FORMAT)
        for name in [*values, *WORKER_COORDS]:  # status last
            array = group[name]
            data = values[name] if name in values else coords[name]
            for lo, hi, at in segments:
                array[lo:hi] = data[at : at + hi - lo]
    done = int(np.sum(coords["status"] != STATUS_PENDING))
    return BlockWrite(tuple(rows), done, tuple(diverged), time.perf_counter() - start)


def _segments(rows: Sequence[int]) -> list[tuple[int, int, int]]:
    """Maximal runs of consecutive rows as ``(first, last + 1, position in rows)``."""
    out = []
    for i, r in enumerate(rows):
        if out and out[-1][1] == r:
            out[-1] = (out[-1][0], r + 1, out[-1][2])
        else:
            out.append((r, r + 1, i))
    return out


# ---------------------------------------------------------------- the store (driver)


@dataclass(frozen=True)
class Damage:
    """A finished block that failed verification: the file to blame and the runs to recompute."""

    file: str
    reason: str
    rows: tuple[int, ...]


def _create(group, name: str, dims: tuple[str, ...], dtype: str, shape, chunks, attrs, data=None):
    fill = None if np.dtype(dtype).kind in "iU" else fill_value(dtype)  # ints and strings read as is
    array = group.create_array(
        name,
        shape=shape,
        chunks=chunks,
        dtype=dtype,
        fill_value=fill,
        compressors=COMPRESSOR,
        attributes={"_ARRAY_DIMENSIONS": list(dims), **attrs},
    )
    if data is not None:
        array[...] = data
    return array


class ResultsStore:
    """A sweep's store at ``path``: :meth:`create` it, or :meth:`open` it to resume."""

    def __init__(self, path: Path, *, mode: str = "r+"):
        self.path = Path(path)
        self._group = zarr.open_group(self.path, mode=mode, zarr_format=ZARR_FORMAT)
        self.block = int(self._group.attrs["block_size"])

    @classmethod
    def create(
        cls,
        path: Path,
        *,
        coords: dict[str, np.ndarray],
        variables: dict[str, tuple[str, ...]],
        axes: dict[str, np.ndarray],
        attrs: dict[str, Any],
        block: int,
        extra: dict[str, tuple[tuple[str, ...], np.ndarray]] | None = None,
        kinds: tuple[str | None, str | None] = (None, None),
    ) -> "ResultsStore":
        """Write the template of a new store; it appears at ``path`` only once complete.

        Parameters
        ----------
        path : where the store lives; must not exist.
        coords : the planned run coordinates (:func:`pipeline.schema.spec_coords`), one row per run.
        variables : per-run data variables and their dims (from :mod:`pipeline.schema`).
        axes : the values of every other dim: ``generation``, ``member``, ``param``, ``time``, ...
        attrs : dataset attributes (JSON-serialisable values).
        block : runs per chunk along ``run``; one task writes one block.
        extra : store-level variables ``name: (dims, values)`` (a measured dataset).
        kinds : the input and output kinds, for the units of the signals.
        """
        path = Path(path)
        tmp = path.with_name(path.name + ".partial")
        if tmp.exists():
            shutil.rmtree(tmp)  # a template whose writing was interrupted holds no results
        with _writing():
            cls._write_template(tmp, coords, variables, axes, attrs, block, extra or {}, kinds)
        os.replace(tmp, path)  # the store appears only once its template is complete
        return cls(path)

    @staticmethod
    def _write_template(tmp, coords, variables, axes, attrs, block, extra, kinds) -> None:
        n = len(coords["run_key"])
        group = zarr.open_group(
            tmp, mode="w-", zarr_format=ZARR_FORMAT, attributes={**attrs, "store_format": STORE_FORMAT}
        )
        group.attrs["block_size"] = int(block)
        sizes = {"run": n, **{d: len(v) for d, v in axes.items()}}
        for dim, values in axes.items():
            values = string_array(values) if np.asarray(values).dtype.kind in "US" else np.asarray(values)
            _create(group, dim, (dim,), values.dtype.str, values.shape, values.shape, cf_attrs(dim), values)
        for name, (dims, values) in extra.items():
            values = np.asarray(values)
            attrs_ = cf_attrs(name, *kinds)
            _create(group, name, dims, values.dtype.str, values.shape, values.shape, attrs_, values)
        # CF: the run coordinates of every per-run variable, so that xarray reads them as coordinates
        on_run = {"coordinates": " ".join([*coords, *WORKER_DTYPES])}
        for name, dims in variables.items():
            shape = tuple(sizes[d] for d in dims)
            attrs_ = {**cf_attrs(name, *kinds), **on_run}
            _create(group, name, dims, "float64", shape, (block, *shape[1:]), attrs_)
        for name, values in coords.items():
            _create(group, name, ("run",), values.dtype.str, (n,), (block,), cf_attrs(name), values)
        for name, dtype in WORKER_DTYPES.items():
            data = np.full(n, STATUS_PENDING, dtype=dtype) if name == "status" else None
            _create(group, name, ("run",), dtype, (n,), (block,), cf_attrs(name), data)

    # ------------------------------------------------------------ reading

    def layout(self) -> Layout:
        g = self._group
        variables = []
        for name in sorted(g.array_keys()):
            dims = tuple(g[name].attrs.get("_ARRAY_DIMENSIONS", ()))
            if dims and dims[0] == "run" and name not in RUN_COORDS:
                variables.append((name, dims))
        sizes = {d: g[d].shape[0] for d in ("generation", "member", "param", "time", "experiment") if d in g}
        params = tuple(str(p) for p in g["param"][:])
        return Layout(str(self.path), self.block, tuple(variables), params, tuple(sizes.items()))

    @property
    def attrs(self) -> dict[str, Any]:
        return dict(self._group.attrs)

    @property
    def n_rows(self) -> int:
        return self._group["status"].shape[0]

    def keys(self) -> np.ndarray:
        """The run key of every row."""
        return self._read("run_key")

    def _read(self, name: str) -> np.ndarray:
        try:
            return self._group[name][:]
        except Exception as err:
            raise StoreError(f"{self.path / name} is damaged ({_reason(err)}); move the store away") from None

    def blocks_of(self, rows: Sequence[int]) -> dict[int, list[int]]:
        """``rows`` grouped by the block (chunk) that holds them, in order."""
        out: dict[int, list[int]] = {}
        for r in sorted(rows):
            out.setdefault(r // self.block, []).append(r)
        return out

    def status(self) -> tuple[np.ndarray, list[Damage]]:
        """Every run's status; a block whose status chunk cannot be read counts as pending (and is
        reported), so that its runs are recomputed."""
        array = self._group["status"]
        out = np.full(array.shape[0], STATUS_PENDING, dtype=array.dtype)
        damage = []
        for b in range(-(-array.shape[0] // self.block)):
            lo, hi = b * self.block, min((b + 1) * self.block, array.shape[0])
            try:
                out[lo:hi] = array[lo:hi]
            except Exception as err:
                damage.append(Damage(chunk_file("status", 1, b), _reason(err), tuple(range(lo, hi))))
        return out, damage

    def verify(self, status: np.ndarray) -> list[Damage]:
        """Read back every block holding finished runs and check each run's digest.

        A chunk that is missing, empty or unreadable, or a run whose values no longer match its
        digest, is reported with the file to blame; its finished runs must be recomputed.
        """
        layout = self.layout()
        names = digest_names(layout)
        arrays = {n: self._group[n] for n in [*names, "digest", "wall_time"]}
        finished = np.isin(status, FINISHED)
        damage = []
        for b, rows in self.blocks_of(np.flatnonzero(finished)).items():
            lo, hi = b * self.block, min((b + 1) * self.block, len(status))
            values, bad = {}, None
            for name, array in arrays.items():
                file = chunk_file(name, array.ndim, b)
                if not (self.path / file).is_file():
                    bad = Damage(file, "missing", tuple(rows))
                    break
                try:
                    values[name] = array[lo:hi]
                except Exception as err:
                    bad = Damage(file, _reason(err), tuple(rows))
                    break
            if bad is None:
                wrong = [
                    r
                    for r in rows
                    if run_digest({n: values[n][r - lo] for n in names}, names) != values["digest"][r - lo]
                ]
                if wrong:
                    bad = Damage(
                        f"block {b} (runs {lo}-{hi - 1})", "values differ from their digest", tuple(wrong)
                    )
            if bad is not None:
                damage.append(bad)
        return damage

    def check_template(self, expected: dict[str, np.ndarray]) -> list[str]:
        """Compare the driver's arrays (planned coordinates, axes, the dataset) with ``expected``
        and rewrite any that is damaged: they follow from the plan, which the identity fixes."""
        repaired = []
        for name, values in expected.items():
            array = self._group[name]
            try:
                ok = np.array_equal(array[:], values, equal_nan=values.dtype.kind == "f")
            except Exception:
                ok = False
            if not ok:
                with _writing():
                    array[...] = values.astype(array.dtype)
                repaired.append(name)
        return repaired

    # ------------------------------------------------------------ writing (driver)

    def mark_pending(self, rows: Sequence[int]) -> None:
        """Set ``rows`` pending (their blocks are not being written by anyone)."""
        array = self._group["status"]
        for b, rs in self.blocks_of(rows).items():
            lo, hi = b * self.block, min((b + 1) * self.block, array.shape[0])
            try:
                block = array[lo:hi]
            except Exception:  # an unreadable status chunk: the whole block is recomputed
                block = np.full(hi - lo, STATUS_PENDING, dtype=array.dtype)
            block[np.asarray(rs) - lo] = STATUS_PENDING
            with _writing():
                array[lo:hi] = block

    def append_rows(self, coords: dict[str, np.ndarray]) -> range:
        """Add pending rows for new runs (their planned coordinates written, their data not yet):
        for studies whose runs are decided as they go, such as the diagnosis. Only the driver calls
        this, between batches; strings wider than a column so far widen the column."""
        with _writing():
            return self._append(coords)

    def _append(self, coords: dict[str, np.ndarray]) -> range:
        self._unconsolidate()
        g = self._group
        n0 = self.n_rows
        n_new = len(coords["run_key"])
        for name in g.array_keys():
            array = g[name]
            dims = array.attrs.get("_ARRAY_DIMENSIONS", [])
            if dims and dims[0] == "run":
                array.resize((n0 + n_new, *array.shape[1:]))
        for name, values in coords.items():
            array = g[name]
            if values.dtype.kind == "U" and values.dtype.itemsize > array.dtype.itemsize:
                old = array[:n0]
                attrs = dict(array.attrs)
                del g[name]
                array = _create(g, name, ("run",), values.dtype.str, (n0 + n_new,), (self.block,), {})
                array.attrs.update(attrs)
                array[:n0] = old
            array[n0:] = values
        g["status"][n0:] = np.full(n_new, STATUS_PENDING)
        return range(n0, n0 + n_new)

    def set_attrs(self, **attrs: Any) -> None:
        self._unconsolidate()
        self._group.attrs.update(attrs)

    def finish(self) -> None:
        """Consolidate the metadata (plain ``xr.open_zarr`` then reads one file and does not warn)
        and drop what interrupted writes left behind."""
        for tmp in self.path.rglob("*.partial"):
            tmp.unlink(missing_ok=True)
        zarr.consolidate_metadata(self.path, zarr_format=ZARR_FORMAT)

    def _unconsolidate(self) -> None:
        """Metadata about to change: a stale consolidated copy must not outlive it."""
        (self.path / CONSOLIDATED).unlink(missing_ok=True)


def _reason(err: BaseException) -> str:
    text = str(err) or type(err).__name__
    return text.splitlines()[0][:120]


def count_files(path: Path) -> int:
    """Files in a store (what a parallel file system or object store has to hold)."""
    return sum(len(files) for _, _, files in os.walk(path))
