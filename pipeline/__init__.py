"""Identification of hysteretic (Bouc-Wen) oscillators by differential evolution, at scale, with a
diagnosis of the sim-to-real gap. Command line: ``pipeline`` or ``python -m pipeline``."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("pipeline")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
