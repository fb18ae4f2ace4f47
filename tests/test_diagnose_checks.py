"""Degenerate input is refused before any fit, by name (issue 11, item 9): through
:func:`pipeline.diagnose.diagnose` and through ``python -m pipeline +sweep=diagnose``."""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.data import make_dataset, save
from pipeline.diagnose import diagnose
from pipeline.diagnose.checks import MIN_SAMPLES, check_diagnosable
from pipeline.diagnose.fitting import fit_local
from pipeline.diagnose.report import write_report
from pipeline.models import get_model

ROOT = Path(__file__).resolve().parents[1]
P_REF = np.array([1.0, 20.0, 6680.0])


def _record(n: int, seed: int, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = 9.92 * rng.standard_normal(n)
    y = get_model("linear").simulate(P_REF, u, 0.004)
    return scale * u, scale * (y + 0.01 * np.std(y) * rng.standard_normal(n))


def _dataset(low: tuple[np.ndarray, np.ndarray], high_n: int = 300):
    u2, y2 = _record(high_n, 2)
    return make_dataset(
        {"low": low[0], "high": u2}, {"low": low[1], "high": y2}, 250.0, "force", "displacement"
    )


def _never(jobs):
    raise AssertionError(f"a fit was started: {jobs[0].key}")


def _zero_input():
    u, y = _record(300, 1)
    return _dataset((np.zeros_like(u), y))


def _huge():
    u, y = _record(300, 1)
    return _dataset((u * 1e297, y * 1e297))


def _short():
    u, y = _record(3, 1)
    return _dataset((u, y + np.array([0.0, 1e-4, -1e-4])), high_n=3000)


# (dataset, the message naming the experiment and the reason); each of these crashed the
# diagnosis before (ZeroDivisionError, LinAlgError, a matmul shape error)
CASES = {
    "zero_input": (_zero_input, r"input of experiment 'low' is zero everywhere"),
    "near_1e300": (_huge, r"input of experiment 'low' reaches \d\.\d+e\+29[78]"),
    "3_samples": (_short, rf"experiment 'low' has 3 samples; a diagnosis needs at least {MIN_SAMPLES}"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_diagnose_refuses_degenerate_input_before_any_fit(case):
    make, message = CASES[case]
    ds = make()
    with pytest.raises(ValueError, match=message):
        diagnose(ds, "linear", "high", fit=_never)
    with pytest.raises(ValueError, match=message):
        check_diagnosable(ds, "linear", "high")


def test_checks_refuse_labels_and_kinds():
    ds = _dataset(_record(300, 1))
    with pytest.raises(ValueError, match=r"diagnose\.heldout='nope' is not an experiment"):
        check_diagnosable(ds, "linear", "nope")
    with pytest.raises(ValueError, match=r"model 'valve_linear' takes base_acceleration in"):
        check_diagnosable(ds, "valve_linear", "high")
    with pytest.raises(ValueError, match=r"nominal model 'dahl' has no effect library"):
        check_diagnosable(ds, "dahl", "high")
    one = make_dataset(
        {"high": _record(300, 1)[0]}, {"high": _record(300, 1)[1]}, 250.0, "force", "displacement"
    )
    with pytest.raises(ValueError, match=r"at least two experiments.*\['high'\]"):
        check_diagnosable(one, "linear", "high")
    check_diagnosable(ds, "linear", "high")  # a sound dataset passes


def test_checks_take_weights_on_the_heldout_experiment_only():
    """The held-out experiment may be a score window; a weighted training experiment is refused
    (every choice reads whole training residuals), and so is a window too short to judge."""
    (u1, y1), (u2, y2) = _record(300, 1), _record(300, 2)
    w = np.r_[np.zeros(150), np.ones(150)]

    def weighted(label, weight):
        return make_dataset(
            {"low": u1, "high": u2}, {"low": y1, "high": y2}, 250.0, "force", "displacement",
            weights={label: weight},
        )  # fmt: skip

    check_diagnosable(weighted("high", w), "linear", "high")
    with pytest.raises(ValueError, match=r"training experiment 'low' has sample weights .*heldout=low"):
        check_diagnosable(weighted("low", w), "linear", "high")
    with pytest.raises(ValueError, match=r"training experiment 'low' has sample weights"):
        diagnose(weighted("low", w), "linear", "high", fit=_never)
    short = np.r_[np.zeros(300 - MIN_SAMPLES + 1), np.ones(MIN_SAMPLES - 1)]
    with pytest.raises(ValueError, match=rf"'high' has {MIN_SAMPLES - 1} weighted samples"):
        check_diagnosable(weighted("high", short), "linear", "high")


def test_the_shortest_accepted_experiment_runs_through(tmp_path):
    """An experiment of exactly MIN_SAMPLES is accepted and the diagnosis completes (no crash in the
    spectra or the residual tests); one sample fewer is refused."""
    ds = _dataset(_record(MIN_SAMPLES, 1))
    out = diagnose(
        ds, "linear", "high", fit=fit_local(ds), seeds=2, pop_size=10, generations=8,
        refit_generations=4, where_generations=4, top_k=1, max_effects=1,
    )  # fmt: skip
    assert out["effect"] in ("none", "unknown") or out["effect"] in out["effects"]
    assert out["settings"]["search_box"]["source"] == {"m": "data", "c": "data", "k": "data"}
    lo, hi = out["settings"]["search_box"]["bounds"]["k"]
    assert lo < P_REF[2] < hi
    text = write_report(out, tmp_path, ds).read_text()
    assert f"search box of the nominal: m [{out['settings']['search_box']['bounds']['m'][0]:.3g}," in text
    assert f"k [{lo:.3g}, {hi:.3g}] (data)" in text
    u, y = _record(MIN_SAMPLES - 1, 1)
    with pytest.raises(ValueError, match=rf"'low' has {MIN_SAMPLES - 1} samples"):
        check_diagnosable(_dataset((u, y)), "linear", "high")


@pytest.mark.parametrize("case", list(CASES))
def test_the_command_line_refuses_degenerate_input_with_exit_code_2(case, tmp_path):
    make, message = CASES[case]
    data = save(make(), tmp_path / "data.nc")
    run_dir = tmp_path / "run"
    proc = subprocess.run(
        [
            sys.executable, "-m", "pipeline", "+sweep=diagnose", f"data.path={data}", "model=linear",
            "diagnose.heldout=high", "cluster=sync", f"hydra.run.dir={run_dir}",
        ],
        capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
        timeout=300,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines[-1].startswith("error: "), proc.stderr
    assert re.search(message, lines[-1]), lines[-1]
    assert "Traceback" not in proc.stderr
    assert not run_dir.exists() or not any(run_dir.iterdir())
