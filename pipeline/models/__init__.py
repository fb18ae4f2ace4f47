"""Simulators. ``get_model(name)`` returns a :class:`~pipeline.models.base.Model` by registry name.

The registry. A model family is one module and one ``conf/model/NAME.yaml``: the module declares
the family (:func:`pipeline.models.base.family`) and exports it as ``MODEL`` (or several as a
tuple ``MODELS``); nothing else in the package names families. Every module of this package that
exports ``MODEL`` or ``MODELS`` is registered on first use. A family outside the package registers
by naming its module: ``get_model("NAME", module="my.models")``, or the one string
``"my.models:NAME"`` (:func:`model_ref` gives it), which is what a run spec carries so that a
worker imports the module before it looks the name up; in a yaml, a ``module:`` key beside
``name:``. The module must be importable where the runs execute (on ``PYTHONPATH``).

Besides the registered models, ``get_model`` resolves augmented names ``"nominal+effect[+...]"``
(for instance ``"linear+cubic_stiffness"``, see :mod:`pipeline.models.effects`), built on first
use and cached, so that a model can be sent to a worker by name.
"""

import importlib
import pkgutil
from types import ModuleType

from pipeline.models.base import Model

#: modules of the package that are machinery, not families (imported by the families anyway)
_MACHINERY = ("base", "effects", "inputs", "integrate")
_MODELS: dict[str, Model] = {}
#: the module each registered name came from
_MODULES: dict[str, str] = {}
_SCANNED = False


def _exports(module: ModuleType) -> tuple[Model, ...]:
    found = []
    if isinstance(getattr(module, "MODEL", None), Model):
        found.append(module.MODEL)
    many = getattr(module, "MODELS", ())
    if isinstance(many, Model):
        many = (many,)
    found.extend(m for m in many if isinstance(m, Model) and m not in found)
    return tuple(found)


def register_module(module: str | ModuleType) -> tuple[Model, ...]:
    """Import ``module`` (a dotted name or a module) and register the models it exports.

    Returns
    -------
    The models registered from it.

    Raises
    ------
    ValueError
        it exports none, or a name another module registered already.
    """
    mod = importlib.import_module(module) if isinstance(module, str) else module
    models = _exports(mod)
    if not models:
        raise ValueError(f"module {mod.__name__!r} exports no MODEL or MODELS")
    for m in models:
        known = _MODULES.get(m.name)
        if known is not None and known != mod.__name__:
            raise ValueError(
                f"model {m.name!r} of module {mod.__name__!r} is registered already by {known!r}"
            )
        _MODELS[m.name] = m
        _MODULES[m.name] = mod.__name__
    return models


def _scan() -> None:
    global _SCANNED
    if _SCANNED:
        return
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith("_") or info.name in _MACHINERY:
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if _exports(mod):
            register_module(mod)
    _SCANNED = True


def model_names() -> list[str]:
    """Every registered name (augmented names of :mod:`pipeline.models.effects` aside)."""
    _scan()
    return sorted(_MODELS)


def models() -> list[Model]:
    """Every registered model, by name."""
    _scan()
    return [_MODELS[n] for n in sorted(_MODELS)]


def kinds() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The input and output kinds some registered model takes: the dataset layout's vocabulary."""
    ins: dict[str, None] = {}
    outs: dict[str, None] = {}
    for m in models():
        ins.update(dict.fromkeys(m.input_kinds))
        outs.update(dict.fromkeys(m.output_kinds))
    return tuple(ins), tuple(outs)


def model_ref(name: str) -> str:
    """``"module:name"`` for a model registered from outside this package, else ``name``: the
    string :func:`get_model` resolves in a fresh process."""
    base = name.split("+", 1)[0]
    module = _MODULES.get(base)
    if module is None or module.startswith(f"{__name__}."):
        return name
    return f"{module}:{name}"


def get_model(name: str, module: str | None = None) -> Model:
    """The model registered as ``name``, or the augmented model ``"nominal+effect[+...]"``.

    Parameters
    ----------
    name : a registered name, ``"module:name"``, or an augmented name.
    module : a module to import and register first (a family outside the package).

    Raises
    ------
    KeyError
        naming the known models (or the bad nominal or effect).
    """
    if ":" in name:
        module, name = name.split(":", 1)
    _scan()
    if module:
        try:
            register_module(module)
        except (ImportError, ValueError) as err:
            raise KeyError(f"model {name!r}: cannot register module {module!r}: {err}") from None
    if "+" in name:
        from pipeline.models.effects import get_augmented

        return get_augmented(name)
    if name not in _MODELS:
        raise KeyError(f"unknown model {name!r}; known models: {', '.join(sorted(_MODELS))}")
    return _MODELS[name]
