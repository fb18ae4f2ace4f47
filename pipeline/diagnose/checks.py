"""What a dataset must satisfy before a diagnosis starts: refused before any fit, one line naming
the experiment and the reason.

:func:`check_diagnosable` runs, in order,

1. the diagnosis's own rules on the labels: the held-out label is an experiment, and at least one
   other experiment is left to fit;
2. the nominal family's kinds (a force-driven family on a base-excited record is refused);
3. :func:`pipeline.data.check_identifiable`, the rules of every fit of a measured record (a varying
   input and output, magnitudes within :data:`pipeline.data.MAX_MAGNITUDE`, an output spread above
   :data:`pipeline.data.MIN_SPREAD`): an all-zero input, values near 1e300;
4. the nominal model's own length rule (:attr:`pipeline.models.base.Model.min_samples`, through
   :meth:`~pipeline.models.base.Model.check_data`);
5. the length the diagnosis's tools need, :data:`MIN_SAMPLES` per experiment: the noise floor and
   the band maps read Welch spectra whose shortest segment is :data:`WELCH_MIN_SEGMENT` samples
   (:func:`pipeline.diagnose.gap.welch`), and the residual tests correlate at lags
   ``-LAGS..LAGS`` (:data:`pipeline.diagnose.where.LAGS`), which need more than ``2 LAGS + 1``
   samples; an experiment of 3 samples beside one of 3000 is refused here.
6. sample weights on the held-out experiment only: the held-out one is scored on its weighted
   samples (a score window after a stretch simulated from the record's start, a mask), but every
   choice reads whole training residuals (their spectra, lags and effective length), so a
   weighted training experiment is refused; the held-out's weighted samples must number
   :data:`MIN_SAMPLES` at least.

Each problem raises a ``ValueError`` (the command line turns it into ``error: ...``, exit code 2).
"""

from __future__ import annotations

import xarray as xr

from pipeline.data import check_identifiable, describe
from pipeline.data import records as data_records
from pipeline.diagnose.where import LAGS
from pipeline.models import effects, get_model

#: the shortest Welch segment of :func:`pipeline.diagnose.gap.welch` (its ``nperseg`` floor)
WELCH_MIN_SEGMENT = 64
#: the shortest experiment a diagnosis takes: one Welch segment, and more samples than the
#: ``2 LAGS + 1`` lags of the input-residual cross-correlation
MIN_SAMPLES = max(WELCH_MIN_SEGMENT, 2 * LAGS + 2)


def check_diagnosable(dataset: xr.Dataset, nominal: str, heldout: str) -> None:
    """Refuse a dataset the diagnosis of ``nominal`` with ``heldout`` held out cannot run on.

    Parameters
    ----------
    dataset : a validated dataset in the layout of :mod:`pipeline.data`.
    nominal : the nominal model, a family of :data:`pipeline.models.effects.FAMILIES`.
    heldout : the label of the held-out experiment.

    Raises
    ------
    ValueError
        one line naming the experiment (or the setting) and the rule it breaks (module docstring).
    """
    if nominal not in effects.FAMILIES:
        raise ValueError(
            f"nominal model {nominal!r} has no effect library; known: {', '.join(effects.FAMILIES)}"
        )
    labels = [str(lab) for lab in dataset["experiment"].values]
    if heldout not in labels:
        raise ValueError(f"diagnose.heldout={heldout!r} is not an experiment; the dataset has {labels}")
    if len(labels) < 2:
        raise ValueError(
            "a diagnosis needs at least two experiments, one to fit and one held out; "
            f"the dataset has {labels}"
        )
    fam = effects.FAMILIES[nominal]
    kinds = (dataset.attrs.get("input_kind"), dataset.attrs.get("output_kind"))
    if kinds[0] not in fam.input_kinds or kinds[1] != fam.output_kind:
        raise ValueError(
            f"model {nominal!r} takes {' or '.join(fam.input_kinds)} in and {fam.output_kind} out; the "
            f"dataset has input_kind={kinds[0]!r}, output_kind={kinds[1]!r}"
        )
    check_identifiable(dataset)
    info = describe(dataset)
    get_model(nominal).check_data(**info)
    for lab, n in info["lengths"].items():
        if n < MIN_SAMPLES:
            raise ValueError(
                f"experiment {lab!r} has {n} samples; a diagnosis needs at least {MIN_SAMPLES} per "
                f"experiment (a Welch segment of {WELCH_MIN_SEGMENT} for the noise floor, and more than "
                f"the {2 * LAGS + 1} lags of the residual tests)"
            )
    for rec in data_records(dataset):
        if rec.weight is None:
            continue
        if rec.label != heldout:
            raise ValueError(
                f"training experiment {rec.label!r} has sample weights (a mask or a score window); the "
                "diagnosis chooses on whole training records: hold it out (diagnose.heldout="
                f"{rec.label}) or fit a copy without weights"
            )
        scored = int((rec.weight > 0).sum())
        if scored < MIN_SAMPLES:
            raise ValueError(
                f"held-out experiment {rec.label!r} has {scored} weighted samples; a diagnosis scores "
                f"at least {MIN_SAMPLES}"
            )
