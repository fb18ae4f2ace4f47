"""Clusters that do not work fail fast, in one line, leaving nothing behind; Ctrl-C resumes."""

import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.cluster import ClusterError
from pipeline.schema import FINISHED
from pipeline.store import ResultsStore
from pipeline.sweep import run

from .test_sweep import REPO, TINY, app_for

CLI = [sys.executable, "-m", "pipeline", "+sweep=noise", *TINY]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def left_behind(folder: Path) -> list[str]:
    """What a refused command left in its run folder, Hydra's own files aside."""
    if not folder.exists():
        return []
    return sorted(p.name for p in folder.iterdir() if p.name not in (".hydra", "__main__.log"))


def test_no_scheduler_at_the_address_fails_in_one_line_and_creates_nothing(tmp_path):
    out = tmp_path / "out"
    address = f"tcp://127.0.0.1:{free_port()}"
    start = time.perf_counter()
    proc = subprocess.run(
        [*CLI, "cluster=address", f"cluster.address={address}", f"hydra.run.dir={out}"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert time.perf_counter() - start < 60  # it must not hang (the probe gives up after 10 s)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: no Dask scheduler answers"), proc.stderr
    assert address in lines[0]
    assert left_behind(out) == []


@pytest.mark.parametrize(
    "address, message",
    [
        ("foo", r"cluster\.address=foo: missing port number .* give it as tcp://HOST:PORT"),
        ("tcp://127.0.0.1", r"cluster\.address=tcp://127\.0\.0\.1: missing port number"),
        ("tcp://127.0.0.1:{port}", r"at cluster\.address=tcp://127\.0\.0\.1:\d+ \(ConnectionRefusedError"),
    ],
)
def test_a_malformed_or_refusing_address_is_named_at_once(address, message):
    from pipeline.cluster import probe_scheduler

    with pytest.raises(ClusterError, match=message):
        # the rpc would retry a refused connection for the whole timeout and then name no cause
        probe_scheduler(address.format(port=free_port()), timeout=20)


def test_an_address_that_accepts_but_is_no_scheduler_fails_and_creates_nothing(tmp_path):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    accepted = []
    stop = threading.Event()

    def accept():  # accept and stay silent, as a web server waiting for a request would
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                accepted.append(server.accept()[0])
            except OSError:
                pass

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
        app = app_for(["+sweep=noise", *TINY, "cluster=address", f"cluster.address={address}"], tmp_path)
        with pytest.raises(ClusterError, match="no Dask scheduler answers"):
            run(app, progress=False)
        assert accepted, "the probe must have connected"
    finally:
        stop.set()
        thread.join()
        for conn in accepted:
            conn.close()
        server.close()
    assert left_behind(tmp_path) == []


def test_a_scheduler_without_workers_is_reported_and_given_up_on(tmp_path, caplog):
    from distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as cluster:
        app = app_for(
            [
                "+sweep=noise",
                *TINY,
                "cluster=address",
                f"cluster.address={cluster.scheduler_address}",
                "cluster.worker_timeout=2",
            ],
            tmp_path,
        )
        with (
            caplog.at_level(logging.WARNING, logger="pipeline.cluster"),
            pytest.raises(ClusterError, match=r"no worker joined .* within cluster.worker_timeout=2 s"),
        ):
            run(app, progress=False)
    assert any(
        f"waiting for workers at {cluster.scheduler_address}" in r.getMessage() for r in caplog.records
    )
    assert left_behind(tmp_path) == []


def test_worker_timeout_is_checked(tmp_path):
    from pipeline.config import ConfigError

    with pytest.raises(ConfigError, match=r"cluster\.worker_timeout .* got -1"):
        app_for(["+sweep=noise", "cluster.worker_timeout=-1"], tmp_path)


@pytest.mark.slow
def test_ctrl_c_exits_in_one_line_and_the_rerun_resumes(tmp_path):
    out = tmp_path / "out"
    args = [
        *CLI[:4],
        # few runs, each long enough (about 0.2 s) that the sweep is still running well after its
        # first block is stored, also when the kernels load from the disk cache in no time
        "sweep.seeds=4",
        "de.generations=2500",
        "data.n_samples=600",
        "de.pop_size=10",
        "cluster=local",
        f"hydra.run.dir={out}",
    ]
    proc = subprocess.Popen(
        args,
        cwd=REPO,
        start_new_session=True,
        # a shell that starts pytest in the background hands it Ctrl-C ignored, and an ignored signal
        # stays ignored in a child: give the command the terminal's default back
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    digests = out / "results.zarr" / "digest"
    deadline = time.time() + 180
    while time.time() < deadline and proc.poll() is None:
        if digests.exists() and [p for p in digests.iterdir() if not p.name.startswith(".")]:
            break  # a first block is stored
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole process group
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err[-2000:]
    assert "Traceback" not in err
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip() and "run/s" not in ln]
    assert len(lines) == 1 and lines[0].startswith("error: interrupted: ") and "resume" in lines[0], err
    status = ResultsStore(out / "results.zarr", mode="r").status()[0]
    n_before = int(np.isin(status, FINISHED).sum())
    assert 0 < n_before < status.size, "Ctrl-C must land mid-sweep"
    again = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    log = again.stdout + again.stderr
    assert f"resuming {out / 'results.zarr'}: {n_before} of {status.size} runs already done" in log
    assert f"{status.size - n_before} runs in" in log
    assert np.isin(ResultsStore(out / "results.zarr", mode="r").status()[0], FINISHED).all()
