"""The command line as a user meets it, through real subprocesses: one-line refusals with exit code 2
that leave the output folder as it was, ``sweep=NAME`` with or without ``+``, our ``--help``, the
subcommands and the console script."""

import importlib
import os
import shutil
import subprocess
import sys
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from pipeline.config import ConfigError, compose_app
from pipeline.store import writer_lock

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}
TINY = ["sweep.seeds=1", "de.generations=3", "de.pop_size=8", "data.n_samples=200", "cluster=sync"]


def cli(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args],
        cwd=cwd,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )


#: (overrides, the exact line on stderr): issue 12 item 8, then one of each other way to fail
#: (Hydra's parser, a missing config, a key below a null node, a check after composition, the data)
CLI_REFUSALS = [
    (["de.F=abc"], "error: de.F='abc' is not a number"),
    (["sweep=noise", "sweep.seeds=abc"], "error: sweep.seeds='abc' is not an integer"),
    (["cluster.n_workers=abc"], "error: cluster.n_workers='abc' is not an integer"),
    (["model.params.A.upper=abc"], "error: model.params.A.upper='abc' is not a number"),
    (
        ["sweep=noise", "sweep.studies.noise.levels=[1,abc]"],
        "error: sweep.studies.noise.levels[1]='abc' is not a number",
    ),
    (["+de.popsize=30"], "error: de.popsize is not a setting; did you mean de.pop_size?"),
    (["de.penalty=maybe"], "error: de.penalty='maybe' is not a boolean (true or false)"),
    (
        ["sweep=noise", "sweep.studies.noise.levels=[1,1.0]"],
        "error: sweep.studies.noise.levels repeats 1.0: each value may appear once",
    ),
    (["de.F=["], None),  # Hydra's own parser: its message, on one line
    (
        ["sweep=nosuch"],
        "error: sweep=nosuch: no such config; known: blind, boucwen_benchmark, de_settings, diagnose, "
        "duffing_beam, equation_noise, experimental, identify, mr_damper_dyke, mr_damper_dyke_constant, "
        "mr_damper_keio, mr_damper_labcontrol, noise, paper, ranges, rc_column, silverbox",
    ),
    (["sweep.seeds=3"], "error: sweep.seeds: no sweep is chosen; add sweep=NAME"),
    (
        ["sweep=ranges", "sweep.seeds=1"],
        "error: sweep.seeds=1: the range reduction (eq. 13) needs at least 2 runs",
    ),
    (["data.path=no/such/file.zarr"], "error: data.path='no/such/file.zarr' does not exist"),
    (
        [
            "sweep=diagnose",
            "data.path=pyproject.toml",
            "model=linear",
            "diagnose.heldout=x",
            "data.input_hold=spline",
        ],
        "error: data.input_hold='spline' is not one of zoh, linear, bandlimited, auto",
    ),
]

#: the same, checked in-process through compose_app (what python -m pipeline composes and validates)
REFUSALS = [
    (["de.penalty=1"], "de.penalty=1 is not a boolean (true or false)"),
    (["de.penalty=yes"], "de.penalty='yes' is not a boolean (true or false)"),
    (["model.params.m.free=on"], "model.params.m.free='on' is not a boolean (true or false)"),
    (["de.popsize=30"], "de.popsize is not a setting; did you mean de.pop_size?"),
    (
        ["+foo=1"],
        "foo is not a setting; the config has model, data, de, cluster, store, seed, sweep, diagnose",
    ),
    (["seed=1.5"], "seed=1.5 is not an integer"),
    (["de.F=inf"], "de.F must be a finite number; got inf"),
    (["de.F=3"], "de.F must lie in (0, 2]; got 3.0"),
    (["sweep=noise", "sweep.seeds=0"], "sweep.seeds must be >= 1; got 0"),
    (
        ["sweep=noise", "sweep.studies.noise.levels=[-1]"],
        "sweep.studies.noise.levels: NSR must be >= 0; got -1.0",
    ),
    (
        ["sweep=noise", "sweep.studies.noise.noise_kinds=[output,bad]"],
        "sweep.studies.noise.noise_kinds='bad' is not one of output, force_disturbance, input_noise",
    ),
    (
        ["sweep=noise", "sweep.studies.noise.noise_kinds=[output,output]"],
        "sweep.studies.noise.noise_kinds repeats 'output': each value may appear once",
    ),
    (["diagnose.seeds=3"], "diagnose.seeds: only sweep=diagnose and sweep=blind have diagnose settings"),
    (["sweep=blind", "diagnose.seeds=0"], "diagnose.seeds must be >= 1; got 0"),
    (["sweep=blind", "diagnose.blind_none_fraction=2"], "diagnose.blind_none_fraction must be <= 1; got 2.0"),
    (["sweep=blind", "diagnose.candidates=[nope]"], None),
    (["sweep=blind", "diagnose.candidates=3"], "diagnose.candidates=3 is not a list ([A, B, ...])"),
    (["model.params.zz.lower=1"], "model.params.zz is not a setting"),
    (["+model.params.zz.lower=1"], "model.params.zz.lower is not a setting"),
    (["model.params.m.lower=20"], None),  # lower above upper: objective.check_bounds says so
    (["model=nosuch"], None),
    (["cluster=address"], "cluster=address needs cluster.address=tcp://HOST:PORT"),
    (["cluster.n_workers=0"], "cluster.n_workers must be >= 1; got 0"),
    (["cluster.n_workers=null"], "cluster=local needs cluster.n_workers=W (at least 1)"),
    (["data.fs=0"], "data.fs must be > 0; got 0.0"),
    (["data.input_hold=cubic"], None),
    (["data=file"], "data=file needs data.path=FILE"),
    (
        ["sweep=diagnose", "data.path=pyproject.toml", "model=linear"],
        "sweep=diagnose needs diagnose.heldout=LABEL (the experiment kept out of every fit)",
    ),
    (["de=nosuch"], None),
    (["de.strategy=best2bin"], None),
]


@pytest.fixture(scope="module")
def refusals(tmp_path_factory) -> list[tuple[list[str], str | None, Path, subprocess.CompletedProcess]]:
    root = tmp_path_factory.mktemp("refused")
    cases = [(args, line, root / f"case{i}" / "out") for i, (args, line) in enumerate(CLI_REFUSALS)]
    with ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(lambda c: cli(*c[0], f"hydra.run.dir={c[2]}"), cases))
    return [(*case, run) for case, run in zip(cases, runs, strict=True)]


@pytest.mark.parametrize("index", range(len(CLI_REFUSALS)), ids=[" ".join(a) for a, _ in CLI_REFUSALS])
def test_a_refusal_is_one_line_with_exit_code_2_and_writes_nothing(refusals, index):
    _, line, out, run = refusals[index]
    assert run.returncode == 2, run.stderr
    assert "Traceback" not in run.stderr and run.stdout == ""
    assert len(run.stderr.splitlines()) == 1, run.stderr
    assert run.stderr.strip() == line if line else run.stderr.startswith("error: ")
    assert not out.exists(), sorted(out.rglob("*"))  # Hydra made it for a late refusal: taken away


@pytest.mark.parametrize("args, line", REFUSALS, ids=[" ".join(a) for a, _ in REFUSALS])
def test_a_bad_setting_is_refused_in_one_line_naming_it(tmp_path, args, line):
    with pytest.raises(ConfigError) as err:
        compose_app(args, tmp_path)
    message = str(err.value)
    assert "\n" not in message
    if line:
        assert message == line
    else:  # a message from a check below this layer: it names the key or the value given
        key, _, value = args[-1].lstrip("+").partition("=")
        assert key in message or value in message, message


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """An output folder of a finished tiny sweep, chosen without the ``+``."""
    out = tmp_path_factory.mktemp("finished") / "out"
    run = cli("sweep=noise", "sweep.studies.noise.levels=[1]", *TINY, f"hydra.run.dir={out}")
    assert run.returncode == 0, run.stderr
    return out


def test_an_accepted_sweep_writes_its_provenance_and_pipeline_log(finished):
    hydra = finished / ".hydra"
    assert sorted(p.name for p in hydra.iterdir()) == ["config.yaml", "overrides.yaml"]
    assert "sweep=noise" in (hydra / "overrides.yaml").read_text()
    assert "levels:\n      - 1.0" in (hydra / "config.yaml").read_text()
    assert (finished / "pipeline.log").exists() and not (finished / "__main__.log").exists()
    assert (finished / "results.zarr").is_dir() and (finished / "tables").is_dir()


def test_a_refused_sweep_into_a_busy_folder_leaves_it_byte_for_byte(finished):
    before = snapshot(finished)
    with writer_lock(finished / "results.zarr"):
        lock = (finished / "results.zarr.lock").read_bytes()
        # the same settings: only the lock can refuse it
        run = cli("sweep=noise", "sweep.studies.noise.levels=[1]", *TINY, f"hydra.run.dir={finished}")
        assert (finished / "results.zarr.lock").read_bytes() == lock
    assert run.returncode == 2 and "is being written by" in run.stderr
    assert len(run.stderr.splitlines()) == 1
    after = snapshot(finished)
    after.pop("results.zarr.lock"), before.pop("results.zarr.lock")  # our own lock wrote its pid
    assert after == before


def test_a_sweep_refused_by_the_store_leaves_provenance_and_log_alone(finished):
    before = snapshot(finished)
    # two seeds: a different sweep than the store holds
    args = ["sweep=noise", "sweep.studies.noise.levels=[1]", *TINY, "sweep.seeds=2"]
    run = cli(*args, f"hydra.run.dir={finished}")
    assert run.returncode == 2 and len(run.stderr.splitlines()) == 1, run.stderr
    assert "sweep.studies.noise.seeds = 1 there, 2 now" in run.stderr, run.stderr
    # refused before the lock is taken: every file, the lock included, is untouched
    assert snapshot(finished) == before


def test_plus_sweep_and_sweep_compose_the_same_config():
    plain = cli("sweep=noise", "--cfg", "job")
    plus = cli("+sweep=noise", "--cfg", "job")
    assert plain.returncode == plus.returncode == 0, plain.stderr + plus.stderr
    assert plain.stdout == plus.stdout and "levels:" in plain.stdout


def test_every_sweep_file_is_global_and_composes(tmp_path):
    sweeps = sorted((REPO / "pipeline" / "conf" / "sweep").glob("*.yaml"))
    assert sweeps
    for path in sweeps:
        assert path.read_text().splitlines()[0] == "# @package _global_", path.name
    data = tmp_path / "d.csv"
    data.write_text("experiment,time,input,output\n")  # only its existence is checked here
    # the measured-data sweeps name files that only a loader writes: any existing file passes here
    measured = ("identify", "silverbox", "boucwen_benchmark", "mr_damper_keio", "mr_damper_dyke")
    measured += ("mr_damper_dyke_constant", "mr_damper_labcontrol", "rc_column", "duffing_beam")
    extra = {name: [f"data.path={data}"] for name in measured}
    extra["diagnose"] = [f"data.path={data}", "diagnose.heldout=a"]
    for path in sweeps:
        app = compose_app([f"sweep={path.stem}", *extra.get(path.stem, [])], tmp_path)
        assert app.sweep.name == path.stem


def test_sweep_seeds_sets_the_seeds_of_the_diagnosis_and_the_blind_study(tmp_path):
    data = tmp_path / "d.csv"
    data.write_text("experiment,time,input,output\n")
    blind = compose_app(["sweep=blind", "sweep.seeds=2"], tmp_path)
    diag = compose_app(
        ["sweep=diagnose", f"data.path={data}", "diagnose.heldout=a", "sweep.seeds=3"], tmp_path
    )
    assert (blind.diagnose.seeds, diag.diagnose.seeds) == (2, 3)
    assert compose_app(["sweep=blind"], tmp_path).diagnose.seeds == 4  # conf/sweep/blind.yaml


def test_help_is_ours():
    run = cli("--help")
    assert run.returncode == 0
    for text in ("differential", "Sweeps", "sweep.seeds=K", "Examples", "--multirun", "pipeline report DIR"):
        assert text in run.stdout
    assert "sweep: blind, boucwen_benchmark" in run.stdout  # the groups, listed from conf/
    assert "Powered by Hydra" not in run.stdout


@pytest.mark.parametrize("name", ["report", "loaders", "surrogate", "bench"])
def test_subcommands_name_their_command_in_the_usage_line(name, capsys):
    from pipeline.__main__ import SUBCOMMANDS, main

    module = importlib.import_module(SUBCOMMANDS[name])
    for call, usage in (
        (lambda: main([name, "--help"]), f"pipeline {name}"),
        (lambda: module.main(["--help"]), f"python -m pipeline.{name}"),
    ):
        with pytest.raises(SystemExit) as done:
            call()
        assert done.value.code == 0
        assert capsys.readouterr().out.startswith(f"usage: {usage} ")


def test_report_subcommand_rebuilds_a_folder(finished):
    run = cli("report", str(finished), "--quiet")
    assert run.returncode == 0, run.stderr
    assert "wrote" in run.stdout and str(finished) in run.stdout
    missing = cli("report", str(finished / "nothing"))
    assert missing.returncode == 2 and missing.stderr.startswith("error: ")


def test_multirun_runs_one_job_per_value(tmp_path):
    run = cli(
        "--multirun",
        "sweep=noise",
        "sweep.studies.noise.levels=[1]",
        *TINY,
        "de.F=0.5,0.9",
        f"hydra.sweep.dir={tmp_path}",
    )
    assert run.returncode == 0, run.stderr
    for job, F in ((0, "0.5"), (1, "0.9")):
        assert f"de.F={F}" in (tmp_path / str(job) / ".hydra" / "overrides.yaml").read_text()
        assert (tmp_path / str(job) / "results.zarr").is_dir()


def test_the_console_script_is_declared_and_runs_main():
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"pipeline": "pipeline.__main__:main"}
    script = shutil.which("pipeline")
    if script is None:
        pytest.skip("no console script on PATH (pip install . makes one)")
    run = subprocess.run([script, "de.F=abc"], cwd=REPO, env=ENV, capture_output=True, text=True)
    assert (run.returncode, run.stderr.strip()) == (2, "error: de.F='abc' is not a number")
