"""Sanity of the samples against the model before fitting: units and frames.

Identification linearises at the model (eq. 5), so it needs the samples in the model's
length unit and frame, near its predictions. Two mistakes pass silently otherwise and
give a confident, wrong model:

- a unit mistake (positions in m against a model in mm, or the reverse): the spread of
  the measured positions about their centroid, which does not depend on the frames, is
  then about 1000 (or 0.001) times the spread the model predicts;
- samples far from the model's frame (positions in another datum, or in other units
  where the spreads cannot tell): the model's residual is then far larger than the whole
  workspace (FAR times its diameter). A tracker metres and tens of degrees from the
  robot's base is not refused: identification converges from there, and
  ``core.measurement.frames`` gives it a closer start.

Three more mistakes are caught here, each named with its likely fix:

- joint values that cannot be radians for this model (:func:`check_joints`): a revolute
  joint beyond its limits (±2π without limits) by more than ``JOINT_FACTOR``, and
  usually by the factor 180/π that degrees explain;
- quaternions whose component order is swapped (:func:`check_orientation`): the
  rotation angle of Rᵢᵀ Rⱼ Rₖᵀ Rₗ over four measured orientations does not depend on
  the base or tool frame (Rᵢ = X rᵢ Y gives Yᵀ rᵢᵀ rⱼ rₖᵀ rₗ Y), so it must match the
  model's to within its calibration error; when it does not, and the same quaternions
  read in w,x,y,z order do, the columns are swapped. (The angle between two
  orientations cannot tell: a permutation of the components keeps inner products of
  quaternions; being odd, it maps rᵢ to A rᵢᵀ B, which reverses products.)
- too few samples for the fit to check itself (:func:`minimum_samples`).

:func:`check_samples` runs them all, the one entry the CLI (``calibrate``,
``evaluate``, ``replay``) and the node's ``~/identify`` call.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.errors import InsufficientDataError, SampleError
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.constraints import chain_scale
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import LENGTH_UNITS, Model, identifiable_dimension
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]
SCALE_LIMIT = 3.0  # spreads differing by more than this factor are refused
# ... when the model predicts a spread of at least this fraction of its own size (a
# handful of samples at nearly one pose spread by their noise, not by the robot)
MIN_SPREAD = 1e-3
FAR = 10.0  # a residual this many workspace diameters is refused
OFF = "if the data are right, turn this check off (check_scale=False, --no-scale-check)"
# a revolute joint this many times beyond its limits (±2π without) cannot be in rad
JOINT_FACTOR = 3.0
# quaternion order: the RMS mismatch of relative rotation angles, as read, above this
# (rad) and above ORIENTATION_SIGMAS stated sigmas, while another order fits
# ORIENTATION_GAIN times better
ORIENTATION_FLOOR = 0.05
ORIENTATION_SIGMAS = 50.0
ORIENTATION_GAIN = 10.0
ORIENTATION_OFF = ("if the orientations are right, turn this check off "
                   "(check_orientation=False, --no-orientation-check)")
FEW_OFF = "to fit anyway, --allow-few-samples (node: a positive min_samples)"


def predicted_positions(model: Model, samples: Samples) -> Array:
    """Where the model puts what was measured (tool origins or targets), (m, 3)."""
    chain = Chain.from_model(model)
    if samples.position_only:
        return chain.points(samples.theta, samples.target_index)[0]
    return chain.forward(samples.theta)[:, :3, 3]


def _spread(x: Array) -> float:
    """RMS distance of points from their centroid."""
    return float(np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1))))


def scale_ratio(model: Model, samples: Samples) -> float:
    """Spread of the measured positions over the spread the model predicts (≈ 1), NaN
    when there are fewer than 3 samples or the predicted spread is too small to tell
    (below MIN_SPREAD of the model's size)."""
    if len(samples) < 3:
        return float("nan")
    predicted, measured = _spread(predicted_positions(model, samples)), _spread(
        samples.positions)
    if predicted <= MIN_SPREAD * chain_scale(Chain.from_model(model)) or measured <= 0:
        return float("nan")
    return measured / predicted


def unit_guess(model: Model, ratio: float) -> str:
    """The likely mistake behind a spread ratio, in words."""
    unit = model.length_unit
    for other, per in LENGTH_UNITS.items():
        factor = model.metres_per_unit / per  # measured numbers per model unit if in `other`
        if other != unit and abs(np.log10(ratio / factor)) < 0.3:
            return (f"the samples look like they are in {other} while the model is in "
                    f"{unit}: convert one to the other's unit")
    if abs(np.log10(ratio / 25.4)) < 0.2 or abs(np.log10(ratio * 25.4)) < 0.2:
        return "a factor near 25.4: inches against millimetres?"
    return "the samples and the model are not on the same scale (units, or another robot?)"


def check_scale(model: Model, samples: Samples, *, frames: bool = True) -> None:
    """Raise SampleError when the samples' scale (and, with ``frames``, their frame)
    cannot be the model's; see the module docstring."""
    if len(samples) < 3:
        return
    ratio = scale_ratio(model, samples)
    if np.isfinite(ratio) and not 1 / SCALE_LIMIT < ratio < SCALE_LIMIT:
        raise SampleError(
            f"the measured positions spread {ratio:.4g} times as far as the model "
            f"predicts ({_spread(samples.positions):.4g} vs "
            f"{_spread(predicted_positions(model, samples)):.4g} {model.length_unit} about "
            f"their centroids): {unit_guess(model, ratio)}; {OFF}")
    if not frames:
        return
    predicted = predicted_positions(model, samples)
    residual = float(np.sqrt(np.mean(np.sum((samples.positions - predicted) ** 2, axis=1))))
    size = max(2 * float(np.max(np.linalg.norm(predicted - predicted.mean(axis=0), axis=1))),
               chain_scale(Chain.from_model(model)))
    if residual > FAR * size:
        raise SampleError(
            f"the model's position residual ({residual:.4g} {model.length_unit} RMS) is "
            f"{residual / size:.3g} times the workspace ({size:.4g} {model.length_unit}): "
            "the samples are in another frame than the model (estimate the frames first: "
            "--estimate-frames, core.measurement.frames) or in other units; " + OFF)


def check_joints(model: Model, samples: Samples) -> None:
    """Raise SampleError when a revolute joint's values cannot be radians for this
    model: beyond its limits (±2π where it has none) by more than ``JOINT_FACTOR``;
    the message says "degrees?" when the values in degrees would be within them."""
    for k, joint in enumerate(model.joints):
        if joint.type != "revolute" or not len(samples):
            continue
        values = samples.theta[:, k]
        lo, hi = joint.limits if joint.limits is not None else (-2 * np.pi, 2 * np.pi)
        bound = max(abs(lo), abs(hi), 1e-9)
        peak = float(np.max(np.abs(values)))
        if peak <= JOINT_FACTOR * bound:
            continue
        row = int(np.argmax(np.abs(values)))
        radians = np.radians(values)
        within = bool(np.all((radians >= lo - 0.1 * bound) & (radians <= hi + 0.1 * bound)))
        limits = "±2π (no limits given)" if joint.limits is None else f"[{lo:.4g}, {hi:.4g}]"
        cause = ("degrees? the values in radians would lie within the limits: convert "
                 "the joint columns to rad" if within else
                 "these cannot be radians (another unit, or columns in the wrong order?)")
        raise SampleError(
            f"joint {joint.name} reaches {values[row]:.4g} at sample {row + 1}, "
            f"{peak / bound:.3g} times its limits {limits} rad: {cause}; {OFF}")


def _relative_angles(rot: Array, quads: Array) -> Array:
    """Rotation angle of Rᵢᵀ Rⱼ Rₖᵀ Rₗ for each row (i, j, k, l) of ``quads``:
    independent of the base and tool frames."""
    t = np.swapaxes(rot, 1, 2)
    a, b, c, d = quads
    return se3.rotation_angle(t[a] @ rot[b] @ t[c] @ rot[d])


def orientation_mismatch(model: Model, samples: Samples) -> tuple[float, float]:
    """RMS difference (rad) between the measured and the modelled rotation angles of
    Rᵢᵀ Rⱼ Rₖᵀ Rₗ over quadruples of samples: for the quaternions as read, and read
    with the scalar moved to the other end (w,x,y,z held under an x,y,z,w header; the
    reverse mistake gives the same angles, the two readings differing by an even
    permutation). NaNs for target positions or fewer than 3 samples."""
    m = len(samples)
    if samples.position_only or m < 3:
        return float("nan"), float("nan")
    index = np.arange(m)
    quads = np.array([index, (index + 1) % m, (index + m // 3) % m,
                      (index + 2 * m // 3 + 1) % m])  # spread over the sample order
    model_angles = _relative_angles(Chain.from_model(model).forward(samples.theta)[:, :3, :3],
                                    quads)
    quat = se3.quaternion_from_rotation(samples.poses[:, :3, :3])  # as read, x,y,z,w
    out = []
    for q in (quat, np.roll(quat, -1, axis=1)):
        rot = se3.rotation_from_quaternion(q)
        out.append(float(np.sqrt(np.mean((_relative_angles(rot, quads) - model_angles) ** 2))))
    return out[0], out[1]


def check_orientation(model: Model, samples: Samples, sigma_orientation: float) -> None:
    """Raise SampleError when the measured orientations evidently hold their quaternion
    components in another order (see the module docstring); ``sigma_orientation`` is
    the stated orientation noise (rad)."""
    read, swapped = orientation_mismatch(model, samples)
    if not read > max(ORIENTATION_FLOOR, ORIENTATION_SIGMAS * sigma_orientation):
        return
    if not swapped * ORIENTATION_GAIN < read:
        return
    raise SampleError(
        f"the measured orientations disagree with the model by {read:.3g} rad RMS "
        f"({read / sigma_orientation:.3g} times the stated noise {sigma_orientation:.3g} rad) "
        "in rotations between samples, which no base or tool frame changes; with the "
        f"quaternion's scalar moved to the other end they agree to {swapped:.3g} rad: "
        "w,x,y,z? the columns hold w,x,y,z (scalar first) under the qx,qy,qz,qw header "
        "(scalar last), or the reverse: rename or reorder the columns; "
        + ORIENTATION_OFF)


def minimum_samples(parameters: int, rows: int, joints: int) -> int:
    """Fewest samples a fit of ``parameters`` unknowns from ``rows`` equations a sample
    (6 a pose, 3 a target position) can check itself with: twice as many equations as
    unknowns, so that as many residual degrees of freedom are left over for the noise
    estimate and the fit's own tests (χ², outliers, covariance), and two samples per
    joint at least. Exactly as many equations as unknowns fit any data perfectly and
    say nothing of its quality."""
    return max(-(-2 * parameters // rows), 2 * joints)


def check_sample_count(model: Model, samples: Samples, parameters: int | None = None,
                       per_joint: bool = True) -> None:
    """Raise InsufficientDataError below :func:`minimum_samples` (``parameters``:
    the fit's unknowns, default the free basis, 4r + 2t + 6 or 4r + 2t + 3K for the K
    targets some sample sees; ``per_joint`` False: a fit of the frames and offsets,
    which needs no two samples a joint)."""
    rows = 3 if samples.position_only else 6
    p = parameters if parameters is not None else identifiable_dimension(
        model, points=samples.position_only)
    if parameters is None and samples.position_only:  # check targets are not fitted
        p -= 3 * (len(model.targets) - np.unique(samples.target_index).size)
    need = minimum_samples(p, rows, model.n if per_joint else 0)
    m = len(samples)
    if m >= need:
        return
    raise InsufficientDataError(
        f"{m} samples are too few to fit {p} parameters and check the fit: {m} x {rows} = "
        f"{m * rows} equations leave {m * rows - p} degrees of freedom; need at least "
        f"{need} samples ({need - m} more: twice as many equations as parameters, "
        f"so the residuals can estimate the noise and test the fit"
        + (", and 2 per joint); " if per_joint else "); ")
        + FEW_OFF, needed=need, have=m)


def check_samples(model: Model, samples: Samples, *,
                  sigma_orientation: float | tuple[float, ...] | None = None,
                  scale: bool = True, orientation: bool = True, count: bool = True,
                  frames: bool = True, parameters: int | None = None,
                  per_joint: bool = True) -> None:
    """Every check before a fit or an evaluation, each with its own switch: units,
    scale and frame of the positions and units of the joints (``scale``,
    :func:`check_scale`, :func:`check_joints`), the quaternion order
    (``orientation``; ``sigma_orientation`` default the model's stated noise) and
    the sample count (``count``, :func:`check_sample_count`); ``frames`` False skips
    the frame check of ``check_scale`` (for samples whose frames are estimated next).
    Raises SampleError or InsufficientDataError naming the mistake and the fix."""
    if scale:
        check_joints(model, samples)
        check_scale(model, samples, frames=frames)
    if orientation:
        sigma = (sigma_orientation if sigma_orientation is not None else
                 model.default_measurement().sigma_orientation)
        check_orientation(model, samples, float(np.sqrt(np.mean(np.square(sigma)))))
    if count:
        check_sample_count(model, samples, parameters, per_joint)
