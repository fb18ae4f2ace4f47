"""Sim-to-real gap diagnosis (issues 5 and 11): where a nominal model misses, which unmodelled effect
causes it (chosen on the training experiments only), and how far the gap on a held-out experiment
shrinks once the effect is added.

Plain functions with plain keyword settings (no Hydra, no Dask, no storage): every DE fit goes
through a :data:`~pipeline.diagnose.fitting.FitFn` the caller provides.

- :func:`diagnose` (:mod:`.core`) -> the ``diagnosis.json`` dict of DESIGN.md;
- :mod:`.fitting`: :class:`FitJob`, :class:`FitResult`, :data:`FitFn`, :func:`fit_local`, :func:`run_fit`;
- :mod:`.where`, :mod:`.which`, :mod:`.gap`: the residual maps and tests, the score tests and
  refit starts, the noise floor and other preconditions;
- :mod:`.priors`: the effects' search boxes and score-test grids from the data's motion scales;
- :mod:`.blind`: withheld-effect datasets and their scoring; :mod:`.report`: ``report.md``.
"""

from pipeline.diagnose.core import NOMINAL_BOUNDS, diagnose
from pipeline.diagnose.fitting import FitFn, FitJob, FitResult, fit_local, job_seed, run_fit

__all__ = [
    "NOMINAL_BOUNDS",
    "FitFn",
    "FitJob",
    "FitResult",
    "diagnose",
    "fit_local",
    "job_seed",
    "run_fit",
]
