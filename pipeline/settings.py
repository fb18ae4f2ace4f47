"""Plain settings dataclasses: what a run, a sweep and a cluster need, with no Hydra or OmegaConf.

Workers import these (through :mod:`pipeline.runner`); only :mod:`pipeline.config` and
:mod:`pipeline.__main__` touch Hydra. :func:`pipeline.config.from_hydra` builds them from the composed
config and validates them.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A configuration value that cannot be run; the message names the key and the value."""


@dataclass(frozen=True)
class ModelConfig:
    """The model and its search box. ``free[i]`` False fixes parameter ``i`` at ``reference[i]``;
    ``scale[i]`` is ``"linear"`` or ``"log"`` (DE searches ln|p|, :mod:`pipeline.search`); empty: all
    linear."""

    name: str
    param_names: tuple[str, ...]
    reference: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    free: tuple[bool, ...]
    scale: tuple[str, ...] = ()


@dataclass(frozen=True)
class DataConfig:
    kind: str = "simulated"
    path: str | None = None
    n_samples: int = 2500
    fs: float = 250.0
    force_rms: float = 9.92
    seed: int = 0
    substeps: int = 1
    #: how the model integrates between input samples: "zoh" (held) or "linear" (interpolated)
    input_hold: str = "zoh"
    input_kind: str = "force"
    output_kind: str = "displacement"

    @property
    def dt(self) -> float:
        return 1.0 / self.fs


@dataclass(frozen=True)
class DEConfig:
    pop_size: int = 30
    generations: int = 200
    F: float = 0.5
    CR: float = 0.9
    strategy: str = "rand1bin"
    penalty: bool = True
    #: refine DE's best by bounded least squares on the same objective (pipeline/polish.py)
    polish: bool = False
    #: the refinement's budget of residual evaluations (Jacobians not counted)
    polish_max_nfev: int = 200


@dataclass(frozen=True)
class ClusterConfig:
    kind: str = "local"
    n_workers: int | None = 2
    threads_per_worker: int = 1
    address: str | None = None
    queue: str | None = None
    account: str | None = None
    memory: str = "2GiB"
    walltime: str = "01:00:00"
    job_extra_directives: tuple[str, ...] = ()
    #: seconds to wait for the first worker to join before giving up
    worker_timeout: float = 60.0


@dataclass(frozen=True)
class StudyConfig:
    """One study of a sweep: ``noise`` (levels x noise kinds x seeds), ``ranges`` (stages of eq. 13
    range reduction) or ``fits`` (fits of a measured dataset, each over seeds; ``model`` overrides the
    sweep's model for this study)."""

    name: str
    kind: str
    seeds: int
    de: DEConfig
    noise_kinds: tuple[str, ...] = ("output",)
    levels: tuple[float, ...] = (0.0,)
    stages: int = 1
    model: "ModelConfig | None" = None
    fits: tuple["FitConfig", ...] = ()
    leave_one_out: bool = False
    #: named DE settings compared by the study (each over every level and seed); empty: ``de`` only
    settings: tuple[tuple[str, DEConfig], ...] = ()


@dataclass(frozen=True)
class FitConfig:
    """One fit of a ``fits`` study (``experiments:`` in YAML): DE on the experiments ``on``
    (``("all",)`` for every one), and
    optionally started from the final population of the fit named ``init`` with the same seed (the
    two-step method of section 8)."""

    name: str
    on: tuple[str, ...] = ("all",)
    init: str | None = None


@dataclass(frozen=True)
class SweepConfig:
    name: str
    studies: tuple[StudyConfig, ...]


@dataclass(frozen=True)
class DiagnoseConfig:
    """Settings of ``+sweep=diagnose`` and ``+sweep=blind`` (keywords of
    :func:`pipeline.diagnose.core.diagnose`; ``datasets`` and ``blind_*`` for the blind study)."""

    heldout: str | None = None
    seeds: int = 4
    generations: int = 150
    refit_generations: int = 80
    where_generations: int = 40
    top_k: int = 3
    max_effects: int = 2
    candidates: tuple[str, ...] | None = None
    datasets: int = 40
    blind_samples: int = 1500
    blind_nsr: float = 2.0
    blind_none_fraction: float = 0.2


@dataclass(frozen=True)
class AppConfig:
    model: ModelConfig
    data: DataConfig
    de: DEConfig
    cluster: ClusterConfig
    store_name: str = "results.zarr"
    seed: int = 0
    sweep: SweepConfig | None = None
    diagnose: DiagnoseConfig | None = None
    output_dir: Path = Path(".")
    resolved: dict[str, Any] = field(default_factory=dict)
