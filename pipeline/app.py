"""The one library call behind the command line: run the sweep, then tables and figures."""

import json
import logging
import time
from collections.abc import Sequence
from dataclasses import replace
from functools import partial
from pathlib import Path

import yaml

from pipeline.cluster import ClusterError
from pipeline.config import AppConfig
from pipeline.results import final_estimate, open_results
from pipeline.store import StoreError
from pipeline.sweep import SweepInterrupted, run

log = logging.getLogger(__name__)


class UserError(RuntimeError):
    """Something the user can fix, reported without a traceback."""


def _print_single(store_path, app: AppConfig, wall: float) -> None:
    all_runs = open_results(store_path)
    ds, fin = all_runs.isel(run=0), final_estimate(all_runs).isel(run=0)
    best = fin["final_params"].values
    ref = ds["true_params"].values
    print(f"{'param':>8} {'reference':>12} {'estimate':>14} {'error %':>10}")
    for name, r, b in zip(ds.param.values, ref, best, strict=True):
        print(f"{name:>8} {r:12.6g} {b:14.8g} {100 * (b - r) / abs(r):10.2e}")
    print(
        f"MSE (eq. 8): {float(fin.final_cost):.3e} %   "
        f"evaluations: {int(ds.n_evals)}   DE wall time: {float(ds.wall_time):.2f} s   total: {wall:.1f} s"
    )
    if bool(fin.polished):
        print(
            f"refined from DE's {float(fin.de_cost):.3e} % by {int(ds.polish_n_evals)} more evaluations "
            f"in {float(ds.polish_wall_time):.2f} s"
        )


def write_provenance(output_dir: Path, resolved: dict, overrides: Sequence[str]) -> None:
    """``.hydra/config.yaml`` (the resolved config) and ``.hydra/overrides.yaml`` of an accepted command,
    as Hydra would write them: written by the app, once nothing is left to refuse, so that a refused
    command never overwrites those of the command that made the folder."""
    folder = Path(output_dir) / ".hydra"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
    (folder / "overrides.yaml").write_text(yaml.safe_dump(list(overrides)))


def run_app(app: AppConfig, *, overrides: Sequence[str] = ()) -> None:
    """Run what ``app`` describes and report it; every run ends by printing the output folder.

    ``overrides`` (the command line) are written with the resolved config to ``.hydra/`` once the
    command is accepted (store locked, nothing refused), never before."""
    start = time.perf_counter()
    accept = partial(write_provenance, app.output_dir, app.resolved, overrides)
    if app.sweep is not None and app.sweep.name in ("diagnose", "blind"):
        from pipeline.diagnosis_sweep import run_blind_study, run_diagnose

        try:
            if app.sweep.name == "diagnose":
                result = run_diagnose(app, on_accept=accept)
                print(
                    json.dumps(
                        {k: result[k] for k in ("nominal_model", "heldout", "effect", "gap")},
                        indent=2,
                        default=float,
                    )
                )
            else:
                run_blind_study(app, on_accept=accept)
        except (StoreError, ClusterError, SweepInterrupted) as err:
            raise UserError(str(err)) from None
        except KeyboardInterrupt:
            raise UserError(
                f"interrupted: the fits stored so far are kept in {app.output_dir}; "
                "rerun the same command to resume"
            ) from None
        print(f"{app.sweep.name}: done in {time.perf_counter() - start:.1f} s")
        print(f"Output folder: {app.output_dir.resolve()}")
        return
    if app.sweep is None:
        # one run: starting a cluster would cost more than the run itself
        app = replace(app, cluster=replace(app.cluster, kind="sync"))
    try:
        store_path = run(app, progress=app.sweep is not None, on_accept=accept)
    except (StoreError, ClusterError, SweepInterrupted) as err:
        raise UserError(str(err)) from None
    if app.sweep is None:
        _print_single(store_path, app, time.perf_counter() - start)
    else:
        from pipeline.report import write_figures, write_tables
        from pipeline.tables import summarize

        # tables first: they are what the user waits for; the figures follow the timing line
        ds = open_results(store_path)
        summary = summarize(ds)
        write_tables(ds, app.output_dir, print_tables=True, summary=summary)
        print(f"{app.sweep.name}: tables in {time.perf_counter() - start:.1f} s", flush=True)
        write_figures(ds, app.output_dir, summary=summary)
        print(f"{app.sweep.name}: done in {time.perf_counter() - start:.1f} s")
    print(f"Output folder: {app.output_dir.resolve()}")
