"""Simulators. ``get_model(name)`` returns a :class:`~pipeline.models.base.Model` by registry name.

Besides the registered models, ``get_model`` resolves augmented names ``"nominal+effect[+...]"``
(for instance ``"linear+cubic_stiffness"``, see :mod:`pipeline.models.effects`), built on first
use and cached, so that a model can be sent to a worker by name.
"""

from pipeline.models.base import Model


def _registry() -> dict[str, Model]:
    from pipeline.models import boucwen, boucwen_general, linear, valve

    return {
        m.name: m for m in (boucwen.MODEL, linear.MODEL, valve.LINEAR, valve.BOUCWEN, boucwen_general.MODEL)
    }


def model_names() -> list[str]:
    """Every name ``get_model`` accepts."""
    return sorted(_registry())


def get_model(name: str) -> Model:
    """The model registered as ``name``, or the augmented model ``"nominal+effect[+...]"``.

    A ``KeyError`` naming the known models (or the bad nominal or effect) otherwise.
    """
    if "+" in name:
        from pipeline.models.effects import get_augmented

        return get_augmented(name)
    models = _registry()
    if name not in models:
        raise KeyError(f"unknown model {name!r}; known models: {', '.join(sorted(models))}")
    return models[name]
