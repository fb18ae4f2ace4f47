"""Command line: ``python -m pipeline [+sweep=NAME] [overrides]`` (Hydra).

Thin on purpose: compose the config, turn it into plain dataclasses, make one library call.
"""

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from pipeline.config import ConfigError, from_hydra

CONF_DIR = str(Path(__file__).resolve().parent / "conf")


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def main(cfg: DictConfig) -> None:
    from pipeline.app import UserError, run_app

    hc = HydraConfig.get()
    try:
        app = from_hydra(cfg, output_dir=Path(hc.runtime.output_dir), overrides=list(hc.overrides.task))
        run_app(app)
    except (ConfigError, UserError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
