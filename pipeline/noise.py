"""Measurement and equation noise at a noise-to-signal ratio, each from an explicit generator.

The NSR is eq. 16, :math:`\\mathrm{NSR} = 100\\, \\sigma(v) / \\sigma(s)` in percent, so the noise
standard deviation is :math:`\\sigma(v) = \\mathrm{NSR}\\, \\sigma(s) / 100` (eq. 17) for the signal
``s`` it is scaled against: the clean output for output noise, the force for noise in the equations.
With output noise at ratio :math:`r = \\mathrm{NSR}/100` and the MSE normalised by the noisy
variance, the best any model can do is the floor :math:`100\\, r^2 / (1 + r^2)` percent.
"""

import numpy as np


def scaled_noise(signal: np.ndarray, nsr: float, rng: np.random.Generator) -> np.ndarray:
    """White Gaussian noise whose standard deviation is ``nsr`` percent of ``signal``'s (eq. 17)."""
    if not (np.isfinite(nsr) and nsr >= 0):
        raise ValueError(f"NSR must be a finite percentage >= 0; got {nsr}")
    return rng.standard_normal(np.shape(signal)) * (nsr / 100.0) * float(np.std(signal))


def mse_floor(nsr: float) -> float:
    """Lowest expected eq. 8 MSE (percent) under output noise at ``nsr`` percent: 100 r^2 / (1 + r^2)."""
    r = nsr / 100.0
    return 100.0 * r * r / (1.0 + r * r)
