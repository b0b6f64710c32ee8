"""Check targets: targets declared in the model that no calibration sample sees.

A laser-tracker user often keeps a reflector (or a test point) aside to check the
calibration on. Its position cannot be identified, but it is carried through the fit:
with target positions the tool frame is absorbed by the targets (``bases``), so what a
fit changes about the tool is the motion of the measured targets in the tool frame. Its
rigid part, the rotation and translation that best move the measured targets' nominal
positions onto their fitted ones (Kabsch, ``Rotation.align_vectors``), is applied to
every check target; what is left (each measured target's own offset) is unknown for a
target never measured. With one measured target the rigid part is its translation, with
two (or all on one line) the shortest rotation between the lines joining them and the
translation of their centroid: the turn about that line is not determined.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import Model

Array = NDArray[np.float64]


def measured_only(model: Model, samples: Samples) -> tuple[Model, Samples, NDArray[np.int_]]:
    """The model with only the targets the samples see, the samples renumbered to it,
    and the indices of the targets seen (into ``model.targets``)."""
    seen = np.unique(samples.target_index)
    index = np.full(len(model.targets), -1)
    index[seen] = np.arange(seen.size)
    sub = replace(model, targets=tuple(model.targets[i] for i in seen))
    return sub, replace(samples, markers=index[samples.markers]), seen


def rigid_change(before: Array, after: Array) -> tuple[Array, Array]:
    """(R, d) with after ≈ R before + d, least squares over the points (k, 3)."""
    from scipy.spatial.transform import Rotation  # scipy.spatial: only with check targets

    cb, ca = before.mean(axis=0), after.mean(axis=0)
    spread = np.linalg.svd(before - cb, compute_uv=False) if len(before) > 1 else np.zeros(1)
    if spread[0] <= 1e-12 * max(float(np.abs(before).max()), 1e-300):
        rot = np.eye(3)  # one point (or all at one place): a translation only
    elif len(spread) < 2 or spread[1] <= 1e-9 * spread[0]:  # on one line
        axis = np.linalg.svd(before - cb)[2][0]
        ends = np.argsort((before - cb) @ axis)[[0, -1]]
        rot = _shortest_rotation(before[ends[1]] - before[ends[0]],
                                 after[ends[1]] - after[ends[0]])
    else:
        rot = Rotation.align_vectors(after - ca, before - cb)[0].as_matrix()
    return rot, ca - rot @ cb


def _shortest_rotation(a: Array, b: Array) -> Array:
    """The smallest rotation turning the direction of a into that of b."""
    from scipy.spatial.transform import Rotation

    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(a @ b)
    if s < 1e-15 * max(np.linalg.norm(a) * np.linalg.norm(b), 1e-300):
        return np.eye(3)
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix()


def carry(model: Model, fitted: Model, seen: NDArray[np.int_]) -> Model:
    """``fitted`` (identified with the targets ``seen`` of ``model`` only) with every
    target of ``model``: the measured ones as fitted, the others moved by the rigid part
    of the measured ones' change."""
    before = np.array([model.targets[i].position for i in seen], dtype=float)
    after = np.array([t.position for t in fitted.targets], dtype=float)
    rot, d = rigid_change(before, after)
    fit_of = {int(i): k for k, i in enumerate(seen)}
    targets = tuple(fitted.targets[fit_of[i]] if i in fit_of
                    else replace(t, position=rot @ np.asarray(t.position, float) + d)
                    for i, t in enumerate(model.targets))
    return replace(fitted, targets=targets)
