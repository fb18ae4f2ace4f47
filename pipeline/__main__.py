"""Command line: ``pipeline [sweep=NAME] [KEY=VALUE ...]``, the same as ``python -m pipeline ...``
(Hydra), and the subcommands ``pipeline report|loaders|surrogate|bench ...``.

Thin on purpose: compose the config, turn it into plain dataclasses, make one library call. Every
refusal is one line ``error: KEY...`` on stderr with exit code 2, and leaves the output folder as it
was: Hydra writes nothing there (``hydra.output_subdir: null``, a delayed log file), the app writes
``.hydra/`` once the command is accepted, and a folder Hydra made for a refused command is removed.
"""

import importlib
import os
import sys
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from pipeline.config import CONF_DIR, ConfigError, describe, from_hydra, is_config_error, normalise_overrides

#: ``pipeline NAME ARGS``: the module whose ``main(argv, prog=...)`` runs it
SUBCOMMANDS = {
    "report": "pipeline.report",
    "loaders": "pipeline.loaders",
    "surrogate": "pipeline.surrogate",
    "bench": "pipeline.bench",
}

_STARTED = time.time()


def _refuse(message: str, output_dir: Path | None = None) -> None:
    print(f"error: {message}", file=sys.stderr)
    if output_dir is not None:
        _remove_if_made(output_dir)
    sys.exit(2)


def _remove_if_made(folder: Path) -> None:
    """Remove ``folder`` if it is empty and was made by this process (Hydra makes the output folder
    before the task runs; ``rmdir`` refuses a folder that is not empty)."""
    try:
        if folder.stat().st_ctime >= _STARTED:
            folder.rmdir()
    except OSError:
        pass


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def _task(cfg: DictConfig) -> None:
    from pipeline.app import UserError, run_app

    hc = HydraConfig.get()
    output_dir = Path(hc.runtime.output_dir)
    overrides = list(hc.overrides.task)
    try:
        app = from_hydra(cfg, output_dir=output_dir, overrides=overrides)
        run_app(app, overrides=overrides)
    except (ConfigError, UserError) as err:
        _refuse(str(err), output_dir)


def main(argv: list[str] | None = None) -> int:
    """The ``pipeline`` console script and ``python -m pipeline``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in SUBCOMMANDS:
        module = importlib.import_module(SUBCOMMANDS[argv[0]])
        return module.main(argv[1:], prog=f"pipeline {argv[0]}") or 0
    sys.argv = [sys.argv[0], *normalise_overrides(argv)]
    # Hydra then re-raises its composition errors instead of printing them with a traceback hint,
    # and each becomes one line here
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        _task()
    except Exception as err:
        if is_config_error(err):
            _refuse(describe(err, sys.argv[1:]))
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())
