"""Excitation records, each drawn from an explicit ``numpy.random.Generator``."""

import numpy as np


def gaussian_force(n_samples: int, rms: float, rng: np.random.Generator) -> np.ndarray:
    """Zero-mean Gaussian white force scaled to an RMS of exactly ``rms`` (section 6.1: 9.92 N).

    Parameters
    ----------
    n_samples : record length N.
    rms : target root-mean-square value.
    rng : the generator that fixes the record.
    """
    if n_samples < 2:
        raise ValueError(f"n_samples must be at least 2; got {n_samples}")
    if not rms > 0:
        raise ValueError(f"rms must be positive; got {rms}")
    f = rng.standard_normal(n_samples)
    return f * (rms / np.sqrt(np.mean(f**2)))
