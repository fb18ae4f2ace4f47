"""Simulators. ``get_model(name)`` returns a :class:`~pipeline.models.base.Model` by registry name."""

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
    """The model registered as ``name``; a ``KeyError`` naming the known ones otherwise."""
    models = _registry()
    if name not in models:
        raise KeyError(f"unknown model {name!r}; known models: {', '.join(sorted(models))}")
    return models[name]
