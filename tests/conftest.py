"""Shared fixtures: the paper's excitation and search box, kept tiny."""

import numpy as np
import pytest


@pytest.fixture
def force() -> np.ndarray:
    """300 samples of Gaussian force scaled to the paper's RMS of 9.92 N, from a fixed Generator."""
    f = np.random.default_rng(2001).standard_normal(300)
    return f * (9.92 / np.sqrt(np.mean(f**2)))


@pytest.fixture
def box() -> tuple[np.ndarray, np.ndarray]:
    """One order of magnitude either side of the reference [1, 20, 1.5, -1.5, 6680] (section 6)."""
    return np.array([0.1, 2.0, 0.15, -15.0, 668.0]), np.array([10.0, 200.0, 15.0, -0.15, 66800.0])
