"""Configuration schemas: the only module besides ``__main__`` that touches Hydra or OmegaConf.

``from_hydra`` turns the composed ``DictConfig`` into plain frozen dataclasses and validates them,
so that every bad value is refused, named, before any work is dispatched. Library functions below
this layer take these dataclasses or plain keywords, never a ``DictConfig``.
"""

from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from pipeline.de import check_settings
from pipeline.models import get_model, model_names
from pipeline.models.base import HOLDS
from pipeline.search import SCALES, SearchBox
from pipeline.settings import (
    AppConfig,
    ClusterConfig,
    ConfigError,
    DataConfig,
    DEConfig,
    DiagnoseConfig,
    FitConfig,
    ModelConfig,
    StudyConfig,
    SweepConfig,
)

CLUSTER_KINDS = ("local", "address", "slurm", "pbs", "sync")
NOISE_KINDS = ("output", "force_disturbance", "input_noise")
STUDY_KINDS = ("noise", "ranges", "fits")
DATA_KINDS = ("simulated", "file", "valve_surrogate")
CONF_DIR = Path(__file__).resolve().parent / "conf"


def _model_config(node: DictConfig) -> ModelConfig:
    name = node.get("name")
    try:
        model = get_model(name)
    except KeyError:
        raise ConfigError(f"model={name!r} is not a known model; known: {', '.join(model_names())}") from None
    params = node.get("params") or {}
    unknown = set(params) - set(model.param_names)
    if unknown:
        raise ConfigError(
            f"model.params has unknown parameters {sorted(unknown)} for model {name!r}; "
            f"its parameters are {list(model.param_names)}"
        )
    missing = [p for p in model.param_names if p not in params]
    if missing:
        raise ConfigError(f"model.params is missing {missing} for model {name!r}")
    rows = []
    for p in model.param_names:
        entry = params[p]
        for key in ("reference", "lower", "upper"):
            value = entry.get(key)
            if value is None or not np.isfinite(float(value)):
                raise ConfigError(f"model.params.{p}.{key} must be a finite number; got {value!r}")
        if not isinstance(entry.get("free", True), bool):
            raise ConfigError(f"model.params.{p}.free must be true or false; got {entry.get('free')!r}")
        scale = entry.get("scale", "linear")
        if scale not in SCALES:
            raise ConfigError(f"model.params.{p}.scale must be one of {', '.join(SCALES)}; got {scale!r}")
        rows.append(
            (
                float(entry.reference),
                float(entry.lower),
                float(entry.upper),
                bool(entry.get("free", True)),
                str(scale),
            )
        )
    ref, lo, hi, free, scales = (tuple(col) for col in zip(*rows, strict=True))
    try:
        SearchBox.from_scales(
            np.array(lo), np.array(hi), scales, [f"model.params.{p}" for p in model.param_names]
        )
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if not any(free):
        raise ConfigError(f"model {name!r}: every parameter is fixed (free: false); nothing to identify")
    return ModelConfig(name, model.param_names, ref, lo, hi, free, scales)


def _de_config(node: Any) -> DEConfig:
    unknown = set(node) - set(DEConfig.__dataclass_fields__)
    if unknown:
        raise ConfigError(f"de has unknown keys {sorted(unknown)}")
    de = DEConfig(**{k: node[k] for k in node})
    for key in ("penalty", "polish"):
        if not isinstance(getattr(de, key), bool):
            raise ConfigError(f"de.{key} must be true or false; got {getattr(de, key)!r}")
    if isinstance(de.polish_max_nfev, bool) or not (
        isinstance(de.polish_max_nfev, int) and de.polish_max_nfev >= 1
    ):
        raise ConfigError(f"de.polish_max_nfev must be a positive integer; got {de.polish_max_nfev!r}")
    try:
        check_settings(de.pop_size, de.generations, de.F, de.CR, de.strategy)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    return de


def _data_config(node: DictConfig) -> DataConfig:
    values = {k: node[k] for k in node}
    if values.get("path") is not None and values.get("kind") == "simulated":
        values["kind"] = "file"  # `data.path=FILE` alone is enough
    if values["kind"] == "file":
        defaults = DataConfig()
        values = {k: (defaults.__dict__[k] if v is None else v) for k, v in values.items()}
    data = DataConfig(**values)
    if data.kind not in DATA_KINDS:
        raise ConfigError(f"data.kind={data.kind!r} is not one of {', '.join(DATA_KINDS)}")
    if data.kind == "file" and not Path(str(data.path)).exists():
        raise ConfigError(f"data.path={data.path!r} does not exist")
    if data.kind == "simulated":
        if int(data.n_samples) != data.n_samples or data.n_samples < 10:
            raise ConfigError(f"data.n_samples must be an integer of at least 10; got {data.n_samples}")
        for key in ("fs", "force_rms"):
            if not float(getattr(data, key)) > 0:
                raise ConfigError(f"data.{key} must be positive; got {getattr(data, key)}")
    if data.input_hold not in HOLDS:
        raise ConfigError(f"data.input_hold={data.input_hold!r} is not one of {', '.join(HOLDS)}")
    if int(data.substeps) != data.substeps or data.substeps < 1:
        raise ConfigError(f"data.substeps must be a positive integer; got {data.substeps}")
    return data


def _cluster_config(node: DictConfig) -> ClusterConfig:
    values = {k: node[k] for k in node}
    if "job_extra_directives" in values:
        values["job_extra_directives"] = tuple(values["job_extra_directives"] or ())
    cluster = ClusterConfig(**values)
    if cluster.kind not in CLUSTER_KINDS:
        raise ConfigError(f"cluster.kind={cluster.kind!r} is not one of {', '.join(CLUSTER_KINDS)}")
    if cluster.kind == "address" and not cluster.address:
        raise ConfigError("cluster=address needs cluster.address=tcp://HOST:PORT")
    if cluster.kind in ("local", "slurm", "pbs") and not (cluster.n_workers and cluster.n_workers >= 1):
        raise ConfigError(f"cluster.n_workers must be at least 1; got {cluster.n_workers}")
    timeout = cluster.worker_timeout
    if isinstance(timeout, bool) or not (isinstance(timeout, int | float) and timeout > 0):
        raise ConfigError(f"cluster.worker_timeout must be a positive number of seconds; got {timeout!r}")
    return cluster


def _study_configs(
    node: DictConfig, base_de: DEConfig, de_from_command_line: bool
) -> tuple[StudyConfig, ...]:
    studies = node.get("studies") or {}
    if not studies:
        raise ConfigError(f"sweep {node.get('name')!r} defines no studies")
    out = []
    for name, s in studies.items():
        kind = s.get("kind")
        if kind not in STUDY_KINDS:
            raise ConfigError(f"sweep.studies.{name}.kind={kind!r} is not one of {', '.join(STUDY_KINDS)}")
        seeds = node.get("seeds") if node.get("seeds") is not None else s.get("seeds")
        if seeds is None or int(seeds) != seeds or seeds < 1:
            raise ConfigError(f"sweep.seeds must be a positive integer; got {seeds!r}")
        de = base_de
        # a study's own DE settings give way to DE settings given on the command line
        if s.get("de") and not de_from_command_line:
            de = _de_config({**base_de.__dict__, **OmegaConf.to_container(s.de)})
        noise_kinds = tuple(s.get("noise_kinds") or ("output",))
        for nk in noise_kinds:
            if nk not in NOISE_KINDS:
                raise ConfigError(
                    f"sweep.studies.{name}.noise_kinds has {nk!r}; known: {', '.join(NOISE_KINDS)}"
                )
        levels = tuple(float(v) for v in (s.get("levels") or (0.0,)))
        for v in levels:
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"sweep.studies.{name}.levels: NSR must be >= 0; got {v}")
        stages = int(s.get("stages") or 1)
        if stages < 1:
            raise ConfigError(f"sweep.studies.{name}.stages must be at least 1; got {stages}")
        if kind == "ranges" and seeds < 2:
            raise ConfigError(
                f"sweep {name!r}: the range reduction (eq. 13) needs at least 2 runs; got {seeds}"
            )
        settings = tuple(
            (str(k), _de_config({**base_de.__dict__, **OmegaConf.to_container(v)}))
            for k, v in (s.get("settings") or {}).items()
        )
        model = _model_config(_model_node(s.model)) if s.get("model") else None
        fits = _fit_configs(name, s.get("fits") or [])
        if kind == "fits" and not fits and not s.get("leave_one_out"):
            raise ConfigError(f"sweep.studies.{name} defines no fits")
        out.append(
            StudyConfig(
                str(name),
                kind,
                int(seeds),
                de,
                noise_kinds,
                levels,
                stages,
                model,
                fits,
                bool(s.get("leave_one_out", False)),
                settings,
            )
        )
    return tuple(out)


DIAGNOSIS_SWEEPS = ("diagnose", "blind")


def _diagnose_config(node, sweep: str) -> DiagnoseConfig:
    values = dict(OmegaConf.to_container(node, resolve=True)) if isinstance(node, DictConfig) else dict(node)
    unknown = set(values) - set(DiagnoseConfig.__dataclass_fields__)
    if unknown:
        raise ConfigError(f"diagnose has unknown keys {sorted(unknown)}")
    if values.get("candidates") is not None:
        from pipeline.models.effects import EFFECTS

        values["candidates"] = tuple(values["candidates"])
        bad = [e for e in values["candidates"] if e not in EFFECTS]
        if bad:
            raise ConfigError(f"diagnose.candidates has unknown effects {bad}; known: {', '.join(EFFECTS)}")
    d = DiagnoseConfig(**values)
    if sweep == "diagnose" and not d.heldout:
        raise ConfigError(
            "+sweep=diagnose needs diagnose.heldout=LABEL (the experiment kept out of every fit)"
        )
    for key in ("seeds", "generations", "refit_generations", "where_generations", "top_k", "datasets"):
        if int(getattr(d, key)) < 1:
            raise ConfigError(f"diagnose.{key} must be at least 1; got {getattr(d, key)}")
    return d


def _model_node(name: str) -> DictConfig:
    """A study's own model: ``conf/model/NAME.yaml``, as ``model=NAME`` would compose it."""
    path = CONF_DIR / "model" / f"{name}.yaml"
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in (CONF_DIR / "model").glob("*.yaml")))
        raise ConfigError(f"model {name!r} has no config conf/model/{name}.yaml; known: {known}")
    return OmegaConf.load(path)


def _fit_configs(study: str, nodes) -> tuple[FitConfig, ...]:
    fits = []
    for node in nodes:
        # not "on": YAML 1.1 reads that key as the boolean true
        on = node.get("experiments", ["all"])
        on = (on,) if isinstance(on, str) else tuple(on)
        fits.append(FitConfig(str(node["name"]), tuple(str(e) for e in on), node.get("init")))
    names = [f.name for f in fits]
    for f in fits:
        if names.count(f.name) > 1:
            raise ConfigError(f"sweep.studies.{study}: two fits are named {f.name!r}")
        if f.init is not None and f.init not in names:
            raise ConfigError(
                f"sweep.studies.{study}.fits.{f.name}.init={f.init!r} names no fit of the study"
            )
    return tuple(fits)


def from_hydra(
    cfg: DictConfig, *, output_dir: Path, overrides: list[str] | tuple[str, ...] = ()
) -> AppConfig:
    """Validate the composed config and turn it into an :class:`AppConfig`.

    Parameters
    ----------
    cfg : the composed Hydra config.
    output_dir : the run's output folder (Hydra's ``runtime.output_dir``).
    overrides : the command-line overrides, to tell settings the user chose from defaults.

    Raises
    ------
    ConfigError
        naming the key and the value, for anything that cannot run.
    """
    de = _de_config(cfg.de)
    de_from_command_line = any(o.lstrip("+~").split("=")[0].split(".")[0] == "de" for o in overrides)
    sweep = None
    diagnose = None
    if cfg.get("sweep") is not None and cfg.sweep.name in DIAGNOSIS_SWEEPS:
        sweep = SweepConfig(str(cfg.sweep.name), ())
        diagnose = _diagnose_config(cfg.get("diagnose") or {}, str(cfg.sweep.name))
    elif cfg.get("sweep") is not None:
        sweep = SweepConfig(str(cfg.sweep.name), _study_configs(cfg.sweep, de, de_from_command_line))
    return AppConfig(
        model=_model_config(cfg.model),
        data=_data_config(cfg.data),
        de=de,
        cluster=_cluster_config(cfg.cluster),
        store_name=str(cfg.store.name),
        seed=int(cfg.seed),
        sweep=sweep,
        diagnose=diagnose,
        output_dir=Path(output_dir),
        resolved=OmegaConf.to_container(cfg, resolve=True),
    )


def compose_app(overrides: list[str] | tuple[str, ...], output_dir: Path) -> AppConfig:
    """Compose ``conf/`` with command-line style ``overrides`` outside a Hydra run (tests, benchmarks,
    notebooks): the same :class:`AppConfig` that ``python -m pipeline OVERRIDES`` would build."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=list(overrides))
    return from_hydra(cfg, output_dir=Path(output_dir), overrides=list(overrides))
