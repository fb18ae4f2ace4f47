"""Plain settings dataclasses: what a run, a sweep and a cluster need, with no Hydra or OmegaConf.

Workers import these (through :mod:`pipeline.runner`); only :mod:`pipeline.config` and
:mod:`pipeline.__main__` touch Hydra. :func:`pipeline.config.from_hydra` builds them from the composed
config and validates them.
"""

from dataclasses import MISSING, dataclass, field
from pathlib import Path
from typing import Any

CLUSTER_KINDS = ("local", "address", "slurm", "pbs", "sync")
NOISE_KINDS = ("output", "force_disturbance", "input_noise")
STUDY_KINDS = ("noise", "ranges", "fits")
DATA_KINDS = ("simulated", "file", "valve_surrogate")
#: the diagnosis's training-only criteria (pipeline.diagnose.core, step 2c); the first is the default
DIAGNOSIS_CRITERIA = ("fpe", "cv")


class ConfigError(ValueError):
    """A configuration value that cannot be run; the message names the key and the value."""


def checked(
    default: Any = MISSING,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    one_of: tuple | None = None,
    what: str | None = None,
) -> Any:
    """A dataclass field whose value :func:`pipeline.config.from_hydra` checks, naming the key.

    Every field is type-checked from its annotation; ``checked`` adds bounds (``ge``: >=, ``gt``: >,
    ``le``: <=) or a set of allowed values (``one_of``). On a tuple field each element is checked.
    ``what`` names the quantity in the message (e.g. "NSR" gives "NSR must be >= 0").
    """
    return field(default=default, metadata={"ge": ge, "gt": gt, "le": le, "one_of": one_of, "what": what})


@dataclass(frozen=True)
class ParamConfig:
    """One parameter of ``conf/model/NAME.yaml`` (``model.params.NAME``). :class:`ModelConfig` holds one
    tuple per field of this class, over the model's parameters in order."""

    reference: float
    lower: float
    upper: float
    free: bool = True
    #: the coordinate DE searches: the parameter itself, or ln|p| (pipeline/search.py)
    scale: str = checked("linear", one_of=("linear", "log"))


@dataclass(frozen=True)
class ModelConfig:
    """The model and its search box. ``free[i]`` False fixes parameter ``i`` at ``reference[i]``;
    ``scale[i]`` is ``"linear"`` or ``"log"`` (DE searches ln|p|, :mod:`pipeline.search`).

    ``reference`` to ``scale`` are the columns of the :class:`ParamConfig` fields, one entry per
    parameter."""

    name: str
    param_names: tuple[str, ...]
    reference: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    free: tuple[bool, ...]
    #: per parameter "linear" or "log"; empty: all linear
    scale: tuple[str, ...] = ()
    #: the module that defines a family outside the package ("" for the package's own)
    module: str = ""
    #: per parameter, whether the user set its box (``model.params.NAME.lower`` or ``.upper`` on the
    #: command line or in a sweep file); empty: none. The others take the data box
    #: (:mod:`pipeline.databox`) when a measured record is fitted and ``data.box=auto``
    user_bounds: tuple[bool, ...] = ()
    #: per parameter, where its box came from: "data", "user" or "model" (:func:`pipeline.databox.resolve`);
    #: empty: not resolved (the model file's box, or the user's)
    box_source: tuple[str, ...] = ()


@dataclass(frozen=True)
class DataConfig:
    kind: str = checked("simulated", one_of=DATA_KINDS)
    path: str | None = None
    #: the simulated record's length, rate and force RMS (a file brings its own)
    n_samples: int = checked(2500, ge=10)
    fs: float = checked(250.0, gt=0)
    force_rms: float = checked(9.92, gt=0)
    seed: int = 0
    substeps: int = checked(1, ge=1)
    #: the input between samples: "zoh" (held), "linear" (interpolated) or "bandlimited"
    input_hold: str = "zoh"
    #: the record's kinds (a dataset file carries its own; None: the model's defaults)
    input_kind: str | None = None
    output_kind: str | None = None
    #: the CSV columns that are extra input channels (a CSV cannot name them; Zarr and NetCDF do)
    input_channels: tuple[str, ...] | None = None
    #: periods simulated for an experiment marked periodic; it is scored on the last
    periods: int = checked(3, ge=1)
    #: samples at the start of every simulated record left out of the cost and the scores
    warmup: int = checked(0, ge=0)
    #: the search box of a fit of a measured record (data.kind=file): "auto" derives it from the
    #: record (pipeline/databox.py) for every parameter whose bounds the user did not set; "model"
    #: keeps conf/model/NAME.yaml's (and the sweep file's) box
    box: str = checked("auto", one_of=("auto", "model"))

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
    polish_max_nfev: int = checked(200, ge=1)


@dataclass(frozen=True)
class ClusterConfig:
    kind: str = checked("local", one_of=CLUSTER_KINDS)
    n_workers: int | None = checked(2, ge=1)
    threads_per_worker: int = checked(1, ge=1)
    address: str | None = None
    queue: str | None = None
    account: str | None = None
    memory: str = "2GiB"
    walltime: str = "01:00:00"
    job_extra_directives: tuple[str, ...] = ()
    #: seconds to wait for the first worker to join before giving up
    worker_timeout: float = checked(60.0, gt=0)


@dataclass(frozen=True)
class StudyConfig:
    """One study of a sweep: ``noise`` (levels x noise kinds x seeds), ``ranges`` (stages of eq. 13
    range reduction) or ``fits`` (fits of a measured dataset, each over seeds; ``model`` overrides the
    sweep's model for this study)."""

    name: str
    kind: str = checked(one_of=STUDY_KINDS)
    seeds: int = checked(ge=1)
    de: DEConfig
    noise_kinds: tuple[str, ...] = checked(("output",), one_of=NOISE_KINDS)
    #: noise-to-signal ratios in percent
    levels: tuple[float, ...] = checked((0.0,), ge=0, what="NSR")
    stages: int = checked(1, ge=1)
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
    seeds: int = checked(4, ge=1)
    generations: int = checked(150, ge=1)
    refit_generations: int = checked(80, ge=1)
    where_generations: int = checked(40, ge=1)
    top_k: int = checked(3, ge=1)
    max_effects: int = checked(2, ge=0)
    criterion: str = checked(DIAGNOSIS_CRITERIA[0], one_of=DIAGNOSIS_CRITERIA)
    candidates: tuple[str, ...] | None = None
    datasets: int = checked(40, ge=1)
    blind_samples: int = checked(1500, ge=10)
    blind_nsr: float = checked(2.0, ge=0, what="NSR")
    blind_none_fraction: float = checked(0.2, ge=0, le=1)
    #: the nominals the blind study runs, each in its own folder (None: ``model``'s alone)
    blind_nominals: tuple[str, ...] | None = None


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
