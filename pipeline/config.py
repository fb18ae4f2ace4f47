"""Configuration schemas and validation: the only module besides ``__main__`` that touches Hydra.

The plain frozen dataclasses of :mod:`pipeline.settings` are the single source of every setting. From
each one this module derives a Hydra structured-config schema (:func:`schema_of`: same fields, same
defaults, OmegaConf-typed), registers the whole tree in Hydra's ConfigStore as ``schema`` (the first
entry of ``conf/config.yaml``'s defaults list), so OmegaConf type-checks every YAML file and every
command-line override as it is composed and refuses unknown keys. :func:`from_hydra` then builds the
dataclasses back from the composed config and checks their values (the bounds and choices declared
with :func:`pipeline.settings.checked`, finiteness of every float, and the rules below that span
several keys). Every refusal is a :class:`ConfigError` whose one-line message names the key and the
value; :func:`describe` turns Hydra's and OmegaConf's own errors into the same form.

Adding a setting: a typed field with a default on the dataclass in ``pipeline/settings.py``
(``checked(default, ge=..., one_of=...)`` for value bounds) and its default in the YAML of
``pipeline/conf/``; nothing here. A parameter attribute (``model.params.NAME.X``): a field ``X`` on
:class:`~pipeline.settings.ParamConfig` and a tuple field ``X`` on :class:`~pipeline.settings.ModelConfig`.
"""

import difflib
import math
import re
import types
import typing
from collections.abc import Sequence
from dataclasses import MISSING, Field, dataclass, field, fields, is_dataclass, make_dataclass, replace
from pathlib import Path
from typing import Any, Union

from hydra.core.config_store import ConfigStore
from hydra.errors import MissingConfigException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import (
    ConfigKeyError,
    MissingMandatoryValue,
    OmegaConfBaseException,
    ValidationError,
)
from omegaconf.nodes import BooleanNode

from pipeline.data import AUTO_HOLD
from pipeline.de import check_settings
from pipeline.models import get_model, model_names
from pipeline.models.base import HOLDS
from pipeline.search import SearchBox
from pipeline.settings import (
    CLUSTER_KINDS,
    DATA_KINDS,
    NOISE_KINDS,
    STUDY_KINDS,
    AppConfig,
    ClusterConfig,
    ConfigError,
    DataConfig,
    DEConfig,
    DiagnoseConfig,
    FitConfig,
    ModelConfig,
    ParamConfig,
    StudyConfig,
    SweepConfig,
)

__all__ = [
    "CLUSTER_KINDS",
    "DATA_KINDS",
    "NOISE_KINDS",
    "STUDY_KINDS",
    "AppConfig",
    "ConfigError",
    "FitConfig",
    "StudyConfig",
    "compose_app",
    "describe",
    "from_hydra",
    "is_config_error",
    "normalise_overrides",
    "schema_of",
]

CONF_DIR = Path(__file__).resolve().parent / "conf"
DIAGNOSIS_SWEEPS = ("diagnose", "blind")


# ---------------------------------------------------------------------------------------------------
# Schemas, derived from pipeline.settings


def _omega_type(tp: Any) -> Any:
    """The annotation OmegaConf understands for the settings annotation ``tp``: tuples become lists,
    ``X | None`` stays, a settings dataclass becomes its schema."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        if len(rest) != 1:
            raise TypeError(f"only X | None unions can be configured; got {tp}")
        return _omega_type(rest[0]) | None
    if origin in (tuple, list):
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            raise TypeError(f"only tuple[X, ...] can be configured; got {tp}")
        return list[_omega_type(args[0])]
    if origin is dict:
        return dict[args[0], _omega_type(args[1])]
    if is_dataclass(tp):
        return schema_of(tp)
    return tp


def _schema_field(f: Field, tp: Any, partial: bool) -> tuple[str, Any, Any]:
    optional = typing.get_origin(tp) in (Union, types.UnionType) and type(None) in typing.get_args(tp)
    if partial:
        return f.name, tp | None, field(default=None)
    if f.default is not MISSING:
        default = f.default
    elif f.default_factory is not MISSING:
        default = f.default_factory()
    else:  # OmegaConf's MISSING: must be set, unless the schema makes it optional
        return f.name, tp, field(default=None if optional else "???")
    if typing.get_origin(tp) is dict:  # a tuple of pairs in settings, a mapping in YAML
        return f.name, tp, field(default_factory=lambda d=default: dict(d))
    if isinstance(default, tuple):
        return f.name, tp, field(default_factory=lambda d=default: list(d))
    if is_dataclass(default):
        return f.name, tp, field(default_factory=lambda d=default: d)
    return f.name, tp, field(default=default)


_SCHEMAS: dict[tuple, type] = {}


def schema_of(
    cls: type, *, partial: bool = False, annotations: dict[str, Any] | None = None, drop: tuple[str, ...] = ()
) -> type:
    """The structured-config schema of the settings dataclass ``cls``: a mutable dataclass with the
    same fields and defaults, annotated for OmegaConf. A field without a default is ``???`` (must be
    set).

    Parameters
    ----------
    partial : every field optional and ``None`` by default (settings that patch others, e.g. a
        study's ``de:``).
    annotations : annotations that replace those of ``cls`` (where the YAML shape differs).
    drop : fields the YAML does not carry.
    """
    annotations = annotations or {}
    key = (cls, partial, tuple(sorted(annotations.items(), key=str)), drop)
    if key not in _SCHEMAS:
        hints = typing.get_type_hints(cls)
        specs = [
            _schema_field(f, annotations.get(f.name) or _omega_type(hints[f.name]), partial)
            for f in fields(cls)
            if f.name not in drop
        ]
        name = f"{cls.__name__}{'Patch' if partial else ''}Schema"
        _SCHEMAS[key] = make_dataclass(name, specs)
        _SCHEMAS[key].__module__ = __name__
    return _SCHEMAS[key]


DESchema = schema_of(DEConfig)
DEPatchSchema = schema_of(DEConfig, partial=True)
ParamSchema = schema_of(ParamConfig)
FitSchema = schema_of(
    FitConfig,
    # "on" would be read as the boolean true by YAML 1.1: the key is "experiments"
    drop=("on",),
    annotations={"init": str | None},
)
FitSchema = make_dataclass(
    "FitSchema",
    [("experiments", list[str], field(default_factory=lambda: ["all"]))],
    bases=(FitSchema,),
)
StudySchema = schema_of(
    StudyConfig,
    drop=("name",),  # the key of the study in sweep.studies
    annotations={
        "seeds": int | None,  # sweep.seeds may set it instead
        "de": DEPatchSchema | None,  # the study's changes to the sweep's DE
        "model": str | None,  # a name in conf/model/
        "fits": list[FitSchema],
        "settings": dict[str, DEPatchSchema],
    },
)


@dataclass
class ModelSchema:
    name: str = "???"
    #: the module that defines a family outside the package (empty: the package's own)
    module: str = ""
    params: dict[str, ParamSchema] = field(default_factory=dict)


@dataclass
class SweepSchema:
    name: str = "???"
    #: seeds of every study (and of the diagnosis); None: each study's own
    seeds: int | None = None
    studies: dict[str, StudySchema] = field(default_factory=dict)


@dataclass
class StoreSchema:
    name: str = "results.zarr"


@dataclass
class Schema:
    """The composed config: ``conf/config.yaml``'s groups, each typed by its schema."""

    model: ModelSchema = field(default_factory=ModelSchema)
    data: schema_of(DataConfig) = field(default_factory=schema_of(DataConfig))
    de: DESchema = field(default_factory=DESchema)
    cluster: schema_of(ClusterConfig) = field(default_factory=schema_of(ClusterConfig))
    store: StoreSchema = field(default_factory=StoreSchema)
    seed: int = 0
    sweep: SweepSchema | None = None
    diagnose: schema_of(DiagnoseConfig) | None = None


ConfigStore.instance().store(name="schema", node=Schema)


# ---------------------------------------------------------------------------------------------------
# One line per error


_TYPE_WORDS = {"Integer": "an integer", "Float": "a number", "String": "a string", "Bool": "a boolean"}


def _known_keys(err: BaseException) -> list[str]:
    cls = getattr(err, "object_type", None)
    return [f.name for f in fields(cls)] if isinstance(cls, type) and is_dataclass(cls) else []


def _not_a_setting(key: str, known: list[str]) -> str:
    parent, _, leaf = key.rpartition(".")
    close = difflib.get_close_matches(leaf, known, n=1)
    if close:
        return f"{key} is not a setting; did you mean {parent + '.' if parent else ''}{close[0]}?"
    return f"{key} is not a setting" + (f"; {parent or 'the config'} has {', '.join(known)}" if known else "")


def describe(err: BaseException, overrides: list[str] | tuple[str, ...] = ()) -> str:
    """One line for a Hydra or OmegaConf error, naming the key and the value (``overrides``: the
    command line, to name the override that failed where the error does not)."""
    chain, e = [], err
    while e is not None and e not in chain:
        chain.append(e)
        e = e.__cause__ or e.__context__
    m = re.match(r"Error merging override (\S+)", str(err))
    override = m.group(1) if m else ""
    if isinstance(err, AssertionError) and "Unexpected type for root" in str(err):
        # OmegaConf.update below a null node (sweep or diagnose when none is chosen)
        for o in overrides:
            top = o.lstrip("+~").split("=")[0].split(".")
            if len(top) > 1 and top[0] in ("sweep", "diagnose"):
                key = o.split("=")[0].lstrip("+~")
                if top[0] == "sweep":
                    return f"{key}: no sweep is chosen; add sweep=NAME"
                return f"{key}: only sweep=diagnose and sweep=blind have diagnose settings"
    for e in chain:
        if isinstance(e, MissingConfigException) and e.missing_cfg_file:
            group, _, name = e.missing_cfg_file.rpartition("/")
            known = f"; known: {', '.join(e.options)}" if e.options else ""
            return f"{group or name}={name}: no such config{known}" if group else str(e).splitlines()[0]
        if not isinstance(e, OmegaConfBaseException) or not getattr(e, "full_key", None):
            continue
        key, msg = e.full_key, str(getattr(e, "msg", e)).splitlines()[0]
        if isinstance(e, MissingMandatoryValue):
            return f"{key} must be set ({key}=VALUE)"
        if isinstance(e, ConfigKeyError) or "not in struct" in msg or re.match(r"Key '.*' not in", msg):
            return _not_a_setting(key, _known_keys(e))
        if "is not a subclass of" in msg and override:
            return f"{override.split('=')[0].lstrip('+~')} is not a setting"
        if isinstance(e, ValidationError):
            value = getattr(e, "value", None)
            m = re.search(r"converted to (\w+)", msg)
            if m and m.group(1) in _TYPE_WORDS:
                return f"{key}={value!r} is not {_TYPE_WORDS[m.group(1)]}"
            if "is not a valid bool" in msg:
                return f"{key}={value!r} is not a boolean (true or false)"
            if "is not a ListConfig, list or tuple" in msg:
                return f"{key}={value!r} is not a list ([A, B, ...])"
            if "Non optional field cannot be assigned None" in msg or "is not Optional" in msg:
                return f"{key}=null: this setting cannot be null"
            return f"{key}={value!r}: {msg}"
        return f"{key}: {msg}"
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    return "; ".join(lines[:2]) if lines else type(err).__name__


def normalise_overrides(overrides: list[str] | tuple[str, ...]) -> list[str]:
    """``+sweep=NAME`` as ``sweep=NAME``: the ``sweep`` group is in the defaults list (none by
    default), where Hydra would refuse the ``+``; both spellings work."""
    return [o[1:] if o.startswith("+sweep=") else o for o in overrides]


def _check_boolean_overrides(cfg: DictConfig, overrides: list[str]) -> None:
    """Booleans are strict: ``true`` or ``false`` (OmegaConf alone takes ``yes``, ``on``, ``1``)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    for o in OverridesParser.create().parse_overrides(overrides):
        if o.is_delete() or o.is_sweep_override() or o.package:
            continue
        key = o.key_or_group
        parent, _, leaf = key.rpartition(".")
        node = OmegaConf.select(cfg, parent) if parent else cfg
        if isinstance(node, DictConfig) and isinstance(node._get_node(leaf), BooleanNode):
            value = o.value()
            if not isinstance(value, bool):
                raise ConfigError(f"{key}={value!r} is not a boolean (true or false)")


# ---------------------------------------------------------------------------------------------------
# Dataclasses from the composed tree, and their values checked


def _convert(tp: Any, value: Any, key: str) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if value is None:
        return None
    if origin in (Union, types.UnionType):
        return _convert(next(a for a in args if a is not type(None)), value, key)
    if origin is tuple and isinstance(value, list):
        return tuple(_convert(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
    if is_dataclass(tp) and isinstance(value, dict):
        return build(tp, value, key)
    return value


def _check_value(f: Field, value: Any, key: str) -> None:
    meta = f.metadata
    what = f"{key}: {meta['what']}" if meta.get("what") else key
    for v in value if isinstance(value, tuple) else (value,):
        if v is None or isinstance(v, bool):
            continue
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(f"{what} must be a finite number; got {v}")
        if meta.get("one_of") is not None and v not in meta["one_of"]:
            raise ConfigError(f"{key}={v!r} is not one of {', '.join(map(str, meta['one_of']))}")
        if meta.get("ge") is not None and not v >= meta["ge"]:
            raise ConfigError(f"{what} must be >= {meta['ge']}; got {v!r}")
        if meta.get("gt") is not None and not v > meta["gt"]:
            raise ConfigError(f"{what} must be > {meta['gt']}; got {v!r}")
        if meta.get("le") is not None and not v <= meta["le"]:
            raise ConfigError(f"{what} must be <= {meta['le']}; got {v!r}")


def build(cls: type, values: dict[str, Any], key: str) -> Any:
    """``cls(**values)`` with lists made tuples and nested dataclasses built, every value checked
    (:func:`pipeline.settings.checked`, finite floats); ``key`` prefixes the names in messages."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in fields(cls)]
    unknown = [k for k in values if k not in names]
    if unknown:  # `+KEY=VALUE` adds keys past the schema
        raise ConfigError(_not_a_setting(f"{key}.{unknown[0]}" if key else unknown[0], names))
    kwargs = {}
    for f in fields(cls):
        if f.name not in values:
            continue
        sub = f"{key}.{f.name}" if key else f.name
        kwargs[f.name] = _convert(hints[f.name], values[f.name], sub)
        _check_value(f, kwargs[f.name], sub)
    return cls(**kwargs)


def _model_config(tree: dict, key: str = "model") -> ModelConfig:
    name = tree["name"]
    module = tree.get("module") or ""
    try:
        model = get_model(name, module=module or None)
    except KeyError as err:
        if module:
            raise ConfigError(f"model={name!r} (module {module!r}): {err.args[0]}") from None
        raise ConfigError(f"model={name!r} is not a known model; known: {', '.join(model_names())}") from None
    params = tree.get("params") or {}
    unknown = [p for p in params if p not in model.param_names]
    if unknown:
        raise ConfigError(
            f"{key}.params.{unknown[0]} is not a parameter of model {name!r}; "
            f"its parameters are {', '.join(model.param_names)}"
        )
    missing = [p for p in model.param_names if p not in params]
    if missing:
        raise ConfigError(f"{key}.params is missing {', '.join(missing)} for model {name!r}")
    rows = [build(ParamConfig, params[p], f"{key}.params.{p}") for p in model.param_names]
    columns = {f.name: tuple(getattr(r, f.name) for r in rows) for f in fields(ParamConfig)}
    try:  # the box, and for a log-scaled parameter a box of one sign without zero
        SearchBox.from_scales(
            columns["lower"],
            columns["upper"],
            columns["scale"],
            [f"{key}.params.{p}" for p in model.param_names],
        )
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if not any(columns["free"]):
        raise ConfigError(f"model {name!r}: every parameter is fixed (free: false); nothing to identify")
    return ModelConfig(name=name, param_names=tuple(model.param_names), module=str(module), **columns)


def model_config(name: str) -> ModelConfig:
    """The model ``conf/model/NAME.yaml`` describes, as ``model=NAME`` would compose it (no overrides)."""
    return _model_config(_model_file(name))


def _user_bounds(tree: dict, model: ModelConfig, overrides: list[str]) -> tuple[bool, ...]:
    """Per parameter, whether the user set its box: a ``model.params.NAME`` override (``.lower``,
    ``.upper`` or the whole entry) on the command line, or bounds other than those of
    ``conf/model/NAME.yaml`` (a sweep file's). A model without a file: every box is the user's."""
    named = set()
    for o in overrides:
        parts = o.lstrip("+~").split("=")[0].split(".")
        if (
            len(parts) >= 3
            and parts[:2] == ["model", "params"]
            and (len(parts) == 3 or parts[3] in ("lower", "upper"))
        ):
            named.add(parts[2])
    path = CONF_DIR / "model" / f"{model.name}.yaml"
    if model.module or not path.exists():
        return (True,) * len(model.param_names)
    file_params = _model_file(model.name)["params"]
    out = []
    for p, lo, hi in zip(model.param_names, model.lower, model.upper, strict=True):
        f = file_params.get(p, {})
        out.append(p in named or (float(f.get("lower", lo)), float(f.get("upper", hi))) != (lo, hi))
    return tuple(out)


def _de_config(values: dict, key: str = "de") -> DEConfig:
    de = build(DEConfig, values, key)
    try:
        check_settings(de.pop_size, de.generations, de.F, de.CR, de.strategy)
    except ValueError as err:
        raise ConfigError(str(err).replace("de.", f"{key}.", 1) if key != "de" else str(err)) from None
    return de


def _data_config(values: dict) -> DataConfig:
    values = dict(values)
    if values.get("path") is not None and values.get("kind") == "simulated":
        values["kind"] = "file"  # `data.path=FILE` alone is enough
    data = build(DataConfig, values, "data")
    if data.kind == "file" and not data.path:
        raise ConfigError("data=file needs data.path=FILE")
    if data.kind == "file" and not Path(str(data.path)).exists():
        raise ConfigError(f"data.path={data.path!r} does not exist")
    if data.kind == "simulated" and data.input_hold == AUTO_HOLD:
        data = replace(data, input_hold="zoh")  # the simulated records are generated held
    if data.input_hold not in (*HOLDS, AUTO_HOLD):
        raise ConfigError(
            f"data.input_hold={data.input_hold!r} is not one of {', '.join((*HOLDS, AUTO_HOLD))}"
        )
    return data


def _cluster_config(values: dict) -> ClusterConfig:
    cluster = build(ClusterConfig, values, "cluster")
    if cluster.kind == "address" and not cluster.address:
        raise ConfigError("cluster=address needs cluster.address=tcp://HOST:PORT")
    if cluster.kind in ("local", "slurm", "pbs") and cluster.n_workers is None:
        raise ConfigError(f"cluster={cluster.kind} needs cluster.n_workers=W (at least 1)")
    return cluster


def _repeats(values: tuple) -> list:
    return sorted({v for i, v in enumerate(values) if v in values[:i]}, key=str)


def _study_configs(
    sweep: dict, base_de: DEConfig, de_on_command_line: frozenset[str] | None
) -> tuple[StudyConfig, ...]:
    studies = sweep.get("studies") or {}
    if not studies:
        raise ConfigError(f"sweep {sweep['name']!r} defines no studies")
    out = []
    for name, s in studies.items():
        key = f"sweep.studies.{name}"
        seeds_key = "sweep.seeds" if sweep.get("seeds") is not None else f"{key}.seeds"
        seeds = sweep["seeds"] if sweep.get("seeds") is not None else s.get("seeds")
        if seeds is None:
            raise ConfigError(f"{key}.seeds must be set (or sweep.seeds=K)")
        if seeds < 1:
            raise ConfigError(f"{seeds_key} must be >= 1; got {seeds}")
        de = base_de
        # a study's own DE settings give way to the command line's, key by key (`de.polish=true`
        # keeps the study's population and generations); a whole preset (`de=paper`) replaces them all
        named = de_on_command_line
        patch = {} if named is None else {k: v for k, v in (s.get("de") or {}).items() if k not in named}
        if patch:
            de = _de_config(_patched(base_de, patch), f"{key}.de")
        settings = tuple(
            (str(k), _de_config(_patched(base_de, v), f"{key}.settings.{k}"))
            for k, v in (s.get("settings") or {}).items()
        )
        model = _model_config(_model_file(s["model"]), f"{key}.model") if s.get("model") else None
        fits = _fit_configs(key, s.get("fits") or [])
        built = {
            "name": str(name),
            "seeds": seeds,
            "de": de,
            "settings": settings,
            "model": model,
            "fits": fits,
        }
        study = build(StudyConfig, {**s, **built}, key)
        for axis in ("levels", "noise_kinds"):
            repeated = _repeats(getattr(study, axis))
            if repeated:
                raise ConfigError(
                    f"{key}.{axis} repeats {', '.join(map(repr, repeated))}: each value may appear once"
                )
        if study.kind == "ranges" and study.seeds < 2:
            raise ConfigError(
                f"{seeds_key}={study.seeds}: the range reduction (eq. 13) needs at least 2 runs"
            )
        if study.kind == "fits" and not fits and not study.leave_one_out:
            raise ConfigError(f"{key} defines no fits")
        out.append(study)
    return tuple(out)


def _de_keys_on_command_line(overrides: Sequence[str]) -> frozenset[str] | None:
    """The DE keys the command line sets (``de.KEY=V``); None when it picks a preset (``de=NAME``)."""
    keys = [o.lstrip("+~").split("=")[0] for o in overrides]
    if "de" in keys:
        return None
    return frozenset(k.split(".", 1)[1] for k in keys if k.startswith("de."))


def _patched(base: DEConfig, patch: dict) -> dict:
    return {**base.__dict__, **{k: v for k, v in patch.items() if v is not None}}


def _model_file(name: str) -> dict:
    """A study's own model: ``conf/model/NAME.yaml``, typed as ``model=NAME`` would compose it."""
    path = CONF_DIR / "model" / f"{name}.yaml"
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in (CONF_DIR / "model").glob("*.yaml")))
        raise ConfigError(f"model {name!r} has no config conf/model/{name}.yaml; known: {known}")
    try:
        node = OmegaConf.merge(OmegaConf.structured(ModelSchema), OmegaConf.load(path))
    except OmegaConfBaseException as err:
        raise ConfigError(f"conf/model/{name}.yaml: {describe(err)}") from None
    return OmegaConf.to_container(node, resolve=True)


def _fit_configs(key: str, nodes: list[dict]) -> tuple[FitConfig, ...]:
    fits = tuple(FitConfig(str(n["name"]), tuple(n["experiments"]), n.get("init")) for n in nodes)
    names = [f.name for f in fits]
    for f in fits:
        if names.count(f.name) > 1:
            raise ConfigError(f"{key}: two fits are named {f.name!r}")
        if f.init is not None and f.init not in names:
            raise ConfigError(f"{key}.fits.{f.name}.init={f.init!r} names no fit of the study")
    return fits


def _diagnose_config(values: dict, sweep: dict) -> DiagnoseConfig:
    values = dict(values)
    if sweep.get("seeds") is not None:
        values["seeds"] = sweep["seeds"]  # every sweep honours sweep.seeds: here the seeds of each fit
    d = build(DiagnoseConfig, values, "diagnose")
    if d.candidates is not None:
        from pipeline.models.effects import EFFECTS

        bad = [e for e in d.candidates if e not in EFFECTS]
        if bad:
            raise ConfigError(f"diagnose.candidates has unknown effects {bad}; known: {', '.join(EFFECTS)}")
    if sweep["name"] == "diagnose" and not d.heldout:
        raise ConfigError(
            "sweep=diagnose needs diagnose.heldout=LABEL (the experiment kept out of every fit)"
        )
    return d


def from_hydra(
    cfg: DictConfig, *, output_dir: Path, overrides: list[str] | tuple[str, ...] = ()
) -> AppConfig:
    """Validate the composed config and turn it into an :class:`AppConfig`.

    Parameters
    ----------
    cfg : the composed Hydra config (typed by :class:`Schema`).
    output_dir : the run's output folder (Hydra's ``runtime.output_dir``).
    overrides : the command-line overrides, to tell settings the user chose from defaults.

    Raises
    ------
    ConfigError
        naming the key and the value, for anything that cannot run.
    """
    overrides = list(overrides)
    try:
        missing = sorted(OmegaConf.missing_keys(cfg))
        if missing:
            raise ConfigError(f"{missing[0]} must be set ({missing[0]}=VALUE)")
        tree = OmegaConf.to_container(cfg, resolve=True)
        _check_boolean_overrides(cfg, overrides)
        known = [f.name for f in fields(Schema)]
        unknown = [k for k in tree if k not in known]
        if unknown:
            raise ConfigError(_not_a_setting(unknown[0], known))
    except OmegaConfBaseException as err:
        raise ConfigError(describe(err)) from None
    de = _de_config(tree["de"])
    de_on_command_line = _de_keys_on_command_line(overrides)
    sweep = diagnose = None
    if tree.get("sweep") is not None and tree["sweep"]["name"] in DIAGNOSIS_SWEEPS:
        sweep = SweepConfig(tree["sweep"]["name"], ())
        diagnose = _diagnose_config(tree.get("diagnose") or {}, tree["sweep"])
    elif tree.get("sweep") is not None:
        sweep = SweepConfig(tree["sweep"]["name"], _study_configs(tree["sweep"], de, de_on_command_line))
    model = _model_config(tree["model"])
    model = replace(model, user_bounds=_user_bounds(tree["model"], model, overrides))
    return AppConfig(
        model=model,
        data=_data_config(tree["data"]),
        de=de,
        cluster=_cluster_config(tree["cluster"]),
        store_name=str(tree["store"]["name"]),
        seed=int(tree["seed"]),
        sweep=sweep,
        diagnose=diagnose,
        output_dir=Path(output_dir),
        resolved=tree,
    )


def compose(overrides: list[str] | tuple[str, ...]) -> DictConfig:
    """Compose ``conf/`` with command-line style ``overrides``, as ``python -m pipeline`` would;
    refusals as :class:`ConfigError` with :func:`describe`'s one line."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    overrides = normalise_overrides(overrides)
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return hydra_compose("config", overrides=overrides)
    except Exception as err:
        if is_config_error(err):
            raise ConfigError(describe(err, overrides)) from None
        raise


def is_config_error(err: BaseException) -> bool:
    """Whether ``err`` was raised by Hydra or OmegaConf while composing (a refusal, not a bug)."""
    if isinstance(err, ConfigError) or type(err).__module__.split(".")[0] in ("hydra", "omegaconf"):
        return True
    tb = err.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return tb is not None and tb.tb_frame.f_globals.get("__name__", "").startswith("omegaconf")


def compose_app(overrides: list[str] | tuple[str, ...], output_dir: Path) -> AppConfig:
    """The :class:`AppConfig` that ``python -m pipeline OVERRIDES`` would build (tests, benchmarks,
    notebooks)."""
    overrides = normalise_overrides(overrides)
    return from_hydra(compose(overrides), output_dir=Path(output_dir), overrides=overrides)
