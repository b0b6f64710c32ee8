"""Samples measured once but listed twice: a file concatenated with itself, a session
log resumed into a copy.

A repeated row is no new measurement: kept, it doubles its weight in the fit, counts
twice in the degrees of freedom the noise is estimated with, and sits on both sides of
a held-out fold, where it predicts itself. Two real measurements never agree in every
digit (the instrument's noise), so a duplicate is a sample whose joint values and
measurement (pose, or target and position) equal an earlier one's exactly; its stamp
and covariance are not compared (a copied log may carry either or not).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import SampleError
from poe_calibration.core.measurement.samples import Samples

MODES: tuple[str, ...] = ("drop", "refuse")  # fit each distinct measurement once, or refuse


@dataclass(frozen=True)
class Duplicate:
    """Sample ``index`` repeats sample ``first`` (0-based indices of the samples given)."""

    index: int
    first: int

    @property
    def reason(self) -> str:
        return f"sample {self.index + 1} repeats sample {self.first + 1} exactly"


def find_duplicates(samples: Samples) -> list[Duplicate]:
    """Every sample that repeats an earlier one exactly, in order."""
    if len(samples) < 2:
        return []
    measured = (np.column_stack([samples.positions, samples.target_index])
                if samples.position_only else samples.poses[:, :3, :].reshape(len(samples), 12))
    rows = np.ascontiguousarray(np.column_stack([samples.theta, measured]))
    keys = rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    origin = first[inverse.ravel()]
    repeats = np.flatnonzero(origin != np.arange(len(samples)))
    return [Duplicate(int(i), int(origin[i])) for i in repeats]


def distinct(samples: Samples, mode: str = "drop"
             ) -> tuple[Samples, list[Duplicate], NDArray[np.int_]]:
    """The samples with each distinct measurement once, the duplicates left out and the
    indices kept; ``mode`` ``refuse`` raises a SampleError naming the repeated rows."""
    if mode not in MODES:
        from poe_calibration.core.errors import ConfigError

        raise ConfigError(f"unknown duplicates mode {mode!r}; expected one of "
                          f"{', '.join(MODES)}")
    found = find_duplicates(samples)
    keep = np.setdiff1d(np.arange(len(samples)), [d.index for d in found])
    if found and mode == "refuse":
        listed = "; ".join(d.reason for d in found[:10])
        more = f" and {len(found) - 10} more" if len(found) > 10 else ""
        raise SampleError(f"{len(found)} samples repeat earlier ones exactly ({listed}{more}): "
                          "a file concatenated or a log copied into itself? remove them, or "
                          "let the fit drop them (duplicates: drop)")
    return (samples.subset(keep) if found else samples), found, keep
