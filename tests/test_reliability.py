"""Faults a long sweep meets: killed workers, a second writer, damaged stores, bad input, a real
multi-process cluster, batch-system job scripts, diverging members."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
import xarray as xr

from pipeline.cluster import jobqueue_cluster
from pipeline.schema import STATUS_DONE
from pipeline.settings import ClusterConfig
from pipeline.store import StoreError, writer_lock
from pipeline.sweep import run

from .test_sweep import REPO, TINY, app_for, comparable

CLI = [sys.executable, "-m", "pipeline"]
SWEEP = [
    "+sweep=noise",
    "sweep.seeds=8",
    "de.generations=60",
    "de.pop_size=10",
    "data.n_samples=400",
    "sweep.studies.noise.levels=[0,10,50]",
]


def test_a_second_writer_is_refused_and_the_store_kept(tmp_path):
    app = app_for(["+sweep=noise", "cluster=sync", *TINY], tmp_path)
    path = run(app, progress=False)
    before = xr.open_zarr(path, consolidated=False).load()
    with writer_lock(path), pytest.raises(StoreError, match=rf"being written by pid {os.getpid()} on "):
        run(app, progress=False)
    xr.testing.assert_identical(before, xr.open_zarr(path, consolidated=False).load())


def test_a_damaged_or_foreign_store_is_refused_untouched(tmp_path):
    app = app_for(["+sweep=noise", "cluster=sync", *TINY], tmp_path)
    store = tmp_path / "results.zarr"
    store.mkdir()
    (store / "notes.txt").write_text("someone else's data")
    with pytest.raises(StoreError, match=r"not a readable Zarr store|not a pipeline results store"):
        run(app, progress=False)
    assert sorted(p.name for p in store.iterdir()) == ["notes.txt"]
    assert (store / "notes.txt").read_text() == "someone else's data"
    shutil.rmtree(store)
    xr.Dataset({"x": ("t", np.arange(3.0))}).to_zarr(store, zarr_format=2)  # a foreign Zarr store
    with pytest.raises(StoreError, match="not a pipeline results store"):
        run(app, progress=False)
    np.testing.assert_array_equal(xr.open_zarr(store).x.values, np.arange(3.0))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["+sweep=nope"], "nope"),
        (["+sweep=noise", "model=nope"], "nope"),
        (["+sweep=noise", "model.params.m.lower=20"], "model.params.m"),
        (["+sweep=noise", "sweep.studies.noise.levels=[-5]"], "NSR must be >= 0; got -5"),
        (["+sweep=noise", "de.pop_size=3"], "de.pop_size=3"),
        (["+sweep=identify", "data.path=/no/such/file.nc"], "/no/such/file.nc"),
    ],
)
def test_bad_input_exits_non_zero_naming_the_value_before_any_work(tmp_path, args, message):
    out = tmp_path / "out"
    proc = subprocess.run(
        [*CLI, *args, f"hydra.run.dir={out}"], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode != 0
    assert message in proc.stderr + proc.stdout
    assert not (out / "results.zarr").exists()


def test_bad_data_file_is_refused_naming_the_sample(tmp_path):
    csv = tmp_path / "bad.csv"
    rows = ["experiment,time,input,output"] + [
        f"a,{i * 0.004:.3f},{np.sin(i)},{np.cos(i)}" for i in range(50)
    ]
    rows[20] = "a,0.076,nan,0.5"
    csv.write_text("\n".join(rows) + "\n")
    proc = subprocess.run(
        [*CLI, "+sweep=identify", f"data.path={csv}", "model=linear", f"hydra.run.dir={tmp_path / 'out'}"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode != 0
    assert "'input' is nan in experiment 'a' at sample 19" in proc.stderr
    assert not (tmp_path / "out" / "results.zarr").exists()


def test_diverging_members_never_crash_a_run_nor_store_nan(tmp_path):
    # strongly softening (alpha + beta << 0) and light: most of this box blows up
    wide = [
        "model.params.m.lower=0.01",
        "model.params.beta.lower=-5000",
        "model.params.beta.upper=-100",
        "model.params.alpha.lower=0.01",
        "model.params.alpha.upper=1",
    ]
    app = app_for(["+sweep=noise", "cluster=sync", *TINY, *wide], tmp_path)
    ds = xr.open_zarr(run(app, progress=False), consolidated=False).load()
    assert np.all(ds.status.values == STATUS_DONE)
    assert not np.isnan(ds.costs.values).any()
    assert np.isinf(ds.costs.values).any(), "the box was meant to contain diverging members"
    assert np.all(np.isfinite(ds.best_cost.isel(generation=-1).values))


@pytest.mark.parametrize("kind", ["slurm", "pbs"])
def test_jobqueue_job_scripts(kind):
    cfg = ClusterConfig(
        kind=kind,
        n_workers=3,
        queue="short",
        account="proj42",
        memory="3GiB",
        walltime="00:30:00",
        job_extra_directives=("--exclusive",) if kind == "slurm" else ("-V",),
    )
    # the scheduler on loopback: a test has no compute nodes to reach it
    cluster = jobqueue_cluster(cfg, scheduler_options={"host": "127.0.0.1", "dashboard_address": ":0"})
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    prefix = "#SBATCH" if kind == "slurm" else "#PBS"
    assert f"{prefix} -A proj42" in script
    assert ("#SBATCH -p short" if kind == "slurm" else "#PBS -q short") in script
    assert "00:30:00" in script
    assert ("#SBATCH --exclusive" if kind == "slurm" else "#PBS -V") in script
    assert sys.executable in script  # the workers run this environment's interpreter
    assert "--nthreads 1" in script and "--memory-limit 3.00GiB" in script


def _wait_for(predicate, timeout: float, what: str):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise TimeoutError(f"timed out waiting for {what}")


def _n_done(store: Path) -> int:
    try:
        return int((xr.open_zarr(store, consolidated=False).status.values == STATUS_DONE).sum())
    except Exception:  # not there yet, or its template is being written
        return 0


@pytest.mark.slow
def test_real_cluster_with_a_worker_killed_mid_sweep(tmp_path):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1; one worker is SIGKILLed while
    the sweep runs; the sweep completes and its store equals an undisturbed in-process run."""
    ref = run(app_for([*SWEEP, "cluster=sync"], tmp_path / "ref"), progress=False)
    sched_file = tmp_path / "scheduler.json"
    bin_dir = Path(sys.executable).parent
    procs = [
        subprocess.Popen(
            [
                str(bin_dir / "dask"),
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(sched_file),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        _wait_for(sched_file.exists, 60, "the scheduler")
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [
                        str(bin_dir / "dask"),
                        "worker",
                        "--scheduler-file",
                        str(sched_file),
                        "--nthreads",
                        "1",
                        "--nworkers",
                        "1",
                        "--no-dashboard",
                        "--host",
                        "127.0.0.1",
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        import json

        address = json.loads(sched_file.read_text())["address"]
        out = tmp_path / "cluster"
        sweep = subprocess.Popen(
            [*CLI, *SWEEP, "cluster=address", f"cluster.address={address}", f"hydra.run.dir={out}"],
            cwd=REPO,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        store = out / "results.zarr"
        _wait_for(lambda: _n_done(store) >= 3 or sweep.poll() is not None, 180, "the first runs")
        # the worker process itself, not its nanny (which then starts a fresh worker)
        victims = psutil.Process(procs[1].pid).children(recursive=True)
        assert victims, "the nanny has a worker child"
        for v in victims:
            v.send_signal(signal.SIGKILL)
        n_at_kill = _n_done(store)
        _, err = sweep.communicate(timeout=300)
        assert sweep.returncode == 0, err[-2000:]
        assert n_at_kill < 24, "the kill must land mid-sweep"
        xr.testing.assert_identical(comparable(ref), comparable(store))
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
