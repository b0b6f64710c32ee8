"""A held-out check of an identification: refit without every k-th sample and score
the refit on the samples it never saw.

The calibration itself uses every sample (what the node and ``calibrate`` compute); this
second identification, with the same options, is how far the result can be trusted on
poses it was not fitted to. The HTML report renders it (``io.report``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.choice.identify import identify
from poe_calibration.core.choice.options import Options
from poe_calibration.core.choice.result import Result
from poe_calibration.core.errors import PoeCalibrationError
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import Model

HOLD_OUT_EVERY = 5  # samples 4, 9, 14, ... are held out


@dataclass(frozen=True)
class HeldOut:
    """``mask`` (m,) marks the held-out samples; ``result`` is the identification
    without them (None when there were too few or it failed, ``note`` says why)."""

    every: int
    mask: NDArray[np.bool_]
    result: Result | None
    note: str = ""


def hold_out(model: Model, samples: Samples, options: Options,
             every: int = HOLD_OUT_EVERY) -> HeldOut:
    """Identify ``model`` on ``samples`` less every ``every``-th one (indices every-1,
    2·every-1, ...), with ``options``."""
    mask = np.arange(len(samples)) % every == every - 1
    if not mask.any():
        return HeldOut(every, mask, None, "too few samples to hold any out")
    try:
        return HeldOut(every, mask, identify(model, samples.subset(~mask), options))
    except PoeCalibrationError as exc:
        return HeldOut(every, mask, None,
                       f"the identification without the held-out samples failed: {exc}")
