"""MODEL.yaml and RESULT.yaml: reading with field-named errors, writing exactly.

A model file (lengths in ``units.length``: m or mm; angles in rad)::

    name: paper_6dof_nominal
    units: {length: mm}
    joints:
      - name: joint_1
        type: revolute            # revolute | prismatic | helical
        twist: [0, 0, 0, 0, 0, 1] # [v; ω] at the zero configuration, measurement frame
        ratio: 1.0                # optional: motion = ratio · θ (eq. 33)
        limits: [-3.14, 3.14]     # optional: range of θ, for simulation and planning
        screw_axis: joint_3       # helical only: prismatic joint carrying the screw (eq. 46)
    tool:
      twist: [850, 0, 1170, 0, 0, 0]   # exp coordinates Γ, or
      # pose: {position: [x, y, z], quaternion: [qx, qy, qz, qw]}
    calibrate: {ratios: [joint_1]}     # or ratios: all
    constraints:
      - {type: perpendicular, joints: [joint_1, joint_2]}
    measurement:                       # noise used to whiten (optional)
      sigma_position: 0.02             # length unit; or per axis [sx, sy, sz]
      sigma_orientation: 0.0002        # rad; or per axis (not needed with targets)
      noise_frame: measurement         # measurement (tracker) | tool (wrist camera)
    targets:                           # laser-tracker reflectors, tool frame (optional)
      - {name: T1, position: [0, 0, 50]}
    joint_limits:                      # optional, SI: rad/s or m/s, N m or N (kept from
      joint_1: {velocity: 3.14, effort: 150}  # a URDF, written back into one)

A RESULT.yaml is the same plus a ``calibration`` section; it loads as a model.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from poe_calibration.core.measurement.noise import NOISE_FRAMES
from poe_calibration.core.model.model import (
    CONSTRAINT_KINDS,
    JOINT_TYPES,
    LENGTH_UNITS,
    Constraint,
    Joint,
    Measurement,
    Model,
    Target,
)
from poe_calibration.core.spatial import se3
from poe_calibration.errors import ModelError
from poe_calibration.io.atomic import write_atomic

AXIS_TOLERANCE = 1e-4  # |ω| (or |v| of a prismatic joint) may differ from 1 by this
_KNOWN_KEYS = {"name", "units", "joints", "tool", "calibrate", "constraints", "measurement",
               "targets", "calibration", "description", "compliance", "joint_limits"}


class _Fields:
    """Reads typed fields of a YAML mapping, naming file and field in every error."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field: str, message: str) -> ModelError:
        return ModelError(f"field {field}: {message}", source=self.source)

    def mapping(self, value: Any, field: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(field, f"expected a mapping, got {type(value).__name__}")
        return value

    def vector(self, value: Any, field: str, size: int) -> np.ndarray:
        if not isinstance(value, list | tuple) or len(value) != size:
            raise self.fail(field, f"expected a list of {size} numbers, got {value!r}")
        try:
            out = np.array([float(x) for x in value])
        except (TypeError, ValueError) as err:
            raise self.fail(field, f"expected {size} numbers, got {value!r}") from err
        if not np.all(np.isfinite(out)):
            raise self.fail(field, f"expected finite numbers, got {value!r}")
        return out

    def number(self, value: Any, field: str, *, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, f"expected a number, got {value!r}")
        if not math.isfinite(value) or (positive and value <= 0):
            raise self.fail(field, f"expected a {'positive ' if positive else ''}finite "
                            f"number, got {value!r}")
        return float(value)


def _joint(f: _Fields, raw: Any, i: int, unit: str) -> Joint:
    field = f"joints[{i}]"
    raw = f.mapping(raw, field)
    name = raw.get("name")
    if not isinstance(name, str) or not name:
        raise f.fail(f"{field}.name", "expected a non-empty string")
    jtype = raw.get("type", "revolute")
    if jtype not in JOINT_TYPES:
        raise f.fail(f"{field}.type", f"expected one of {', '.join(JOINT_TYPES)}, got {jtype!r}")
    twist = f.vector(raw.get("twist"), f"{field}.twist", 6)
    v, w = twist[:3], twist[3:]
    where = f"{field}.twist ({name})"
    if jtype == "prismatic":
        if np.linalg.norm(w) > AXIS_TOLERANCE:
            raise f.fail(where, f"a prismatic twist has ω = 0, got ω = {w.tolist()}")
        norm = np.linalg.norm(v)
        if abs(norm - 1) > AXIS_TOLERANCE:
            raise f.fail(where, f"a prismatic axis v must be a unit vector, |v| = {norm:.6g}")
        twist = np.r_[v / norm, 0.0, 0.0, 0.0]
    else:
        norm = np.linalg.norm(w)
        if abs(norm - 1) > AXIS_TOLERANCE:
            raise f.fail(where, f"the axis ω must be a unit vector, |ω| = {norm:.6g}")
        twist = twist / norm
        pitch = float(twist[:3] @ twist[3:])
        scale = max(1.0, float(np.linalg.norm(twist[:3])))
        if jtype == "revolute":
            if abs(pitch) > AXIS_TOLERANCE * scale:
                raise f.fail(where, f"a revolute twist has zero pitch (v·ω = 0), got v·ω = "
                             f"{pitch:.6g} {unit}/rad; use type: helical for a screw joint")
            twist[:3] -= pitch * twist[3:]  # remove the round-off pitch exactly
    ratio = f.number(raw.get("ratio", 1.0), f"{field}.ratio")
    if ratio == 0:
        raise f.fail(f"{field}.ratio", "a reduction ratio cannot be 0")
    limits = None
    if raw.get("limits") is not None:
        lo, hi = f.vector(raw["limits"], f"{field}.limits", 2)
        if not lo < hi:
            raise f.fail(f"{field}.limits", f"expected [low, high] with low < high, got {[lo, hi]}")
        limits = (float(lo), float(hi))
    screw = raw.get("screw_axis")
    if screw is not None and jtype != "helical":
        raise f.fail(f"{field}.screw_axis", "only a helical joint has a screw axis")
    unknown = set(raw) - {"name", "type", "twist", "ratio", "limits", "screw_axis"}
    if unknown:
        raise f.fail(field, f"unknown keys {sorted(unknown)}")
    return Joint(name=name, type=jtype, twist=twist, ratio=ratio, limits=limits,
                 screw_axis=screw)


def _tool(f: _Fields, raw: Any) -> np.ndarray:
    raw = f.mapping(raw, "tool")
    if "twist" in raw:
        return se3.exp(f.vector(raw["twist"], "tool.twist", 6))
    if "pose" in raw:
        pose = f.mapping(raw["pose"], "tool.pose")
        pos = f.vector(pose.get("position"), "tool.pose.position", 3)
        quat = f.vector(pose.get("quaternion"), "tool.pose.quaternion", 4)
        if abs(np.linalg.norm(quat) - 1) > 1e-6:
            raise f.fail("tool.pose.quaternion", f"expected a unit quaternion [qx, qy, qz, qw], "
                         f"|q| = {np.linalg.norm(quat):.9g}")
        return se3.from_pose(pos, quat / np.linalg.norm(quat))
    raise f.fail("tool", "expected `twist: [v; ω]` or `pose: {position, quaternion}`")


def _constraints(f: _Fields, raw: Any, names: tuple[str, ...]) -> tuple[Constraint, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise f.fail("constraints", "expected a list of {type, joints}")
    out = []
    for i, item in enumerate(raw):
        field = f"constraints[{i}]"
        item = f.mapping(item, field)
        kind = item.get("type")
        if kind not in CONSTRAINT_KINDS:
            raise f.fail(f"{field}.type", f"expected one of {', '.join(CONSTRAINT_KINDS)}, "
                         f"got {kind!r}")
        joints = item.get("joints")
        if not isinstance(joints, list) or len(joints) < 2:
            raise f.fail(f"{field}.joints", f"expected a list of two or more joint names, got "
                         f"{joints!r}")
        for j in joints:
            if j not in names:
                raise f.fail(f"{field}.joints", f"unknown joint {j!r}; the model's joints are "
                             f"{', '.join(names)}")
        out.append(Constraint(kind=kind, joints=tuple(joints)))
    return tuple(out)


def _targets(f: _Fields, raw: Any) -> tuple[Target, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise f.fail("targets", "expected a list of {name, position}")
    out = []
    for i, item in enumerate(raw):
        item = f.mapping(item, f"targets[{i}]")
        name = item.get("name", f"T{i}")
        if not isinstance(name, str):
            raise f.fail(f"targets[{i}].name", f"expected a string, got {name!r}")
        out.append(Target(name, f.vector(item.get("position"), f"targets[{i}].position", 3)))
    names = [t.name for t in out]
    if len(set(names)) != len(names):
        raise f.fail("targets", f"target names must be unique, got {names}")
    return tuple(out)


def _sigmas(f: _Fields, value: Any,
            field: str) -> tuple[float, tuple[float, float, float] | None]:
    """A σ given as one positive number or three (per axis): (RMS, axes or None)."""
    if isinstance(value, list | tuple):
        axes = f.vector(value, field, 3)
        if np.any(axes <= 0):
            raise f.fail(field, f"expected three positive numbers, got {value!r}")
        x, y, z = (float(a) for a in axes)
        return float(np.sqrt(np.mean(axes ** 2))), (x, y, z)
    return f.number(value, field, positive=True), None


DEFAULT_SIGMA_ORIENTATION = 2e-4  # rad: the paper's tracker, where no orientation is seen


def _measurement(f: _Fields, raw: Any, targets: bool) -> Measurement | None:
    """The ``measurement`` section; ``sigma_orientation`` may be left out of a model
    with ``targets`` (position-only data has no orientation to weight)."""
    if raw is None:
        return None
    meas = f.mapping(raw, "measurement")
    unknown = set(meas) - {"sigma_position", "sigma_orientation", "noise_frame"}
    if unknown:
        raise f.fail("measurement", f"unknown keys {sorted(unknown)}; expected "
                     "sigma_position, sigma_orientation, noise_frame")
    pos, pos_axes = _sigmas(f, meas.get("sigma_position"), "measurement.sigma_position")
    orientation = meas.get("sigma_orientation")
    if orientation is None and not targets:
        raise f.fail("measurement.sigma_orientation", "missing: the orientation noise "
                     "(rad) of the measured poses; only a model with targets (position-only "
                     "data) may leave it out")
    ori, ori_axes = _sigmas(f, DEFAULT_SIGMA_ORIENTATION if orientation is None
                            else orientation, "measurement.sigma_orientation")
    frame = meas.get("noise_frame")
    if frame is not None and frame not in NOISE_FRAMES:
        raise f.fail("measurement.noise_frame", f"expected one of {', '.join(NOISE_FRAMES)}, "
                     f"got {frame!r}")
    return Measurement(pos, ori, frame, pos_axes, ori_axes)


def model_from_dict(raw: Any, source: str = "<model>") -> Model:
    """Validate and build a Model from parsed YAML."""
    f = _Fields(source)
    raw = f.mapping(raw, "(top level)")
    unknown = set(raw) - _KNOWN_KEYS
    if unknown:
        raise f.fail("(top level)", f"unknown keys {sorted(unknown)}; expected "
                     f"{sorted(_KNOWN_KEYS)}")
    units = f.mapping(raw.get("units", {"length": "m"}), "units")
    unit = units.get("length", "m")
    if unit not in LENGTH_UNITS:
        raise f.fail("units.length", f"expected one of {', '.join(LENGTH_UNITS)}, got {unit!r}")
    joints_raw = raw.get("joints")
    if not isinstance(joints_raw, list) or not joints_raw:
        raise f.fail("joints", "expected a non-empty list of joints")
    joints = tuple(_joint(f, j, i, unit) for i, j in enumerate(joints_raw))
    names = tuple(j.name for j in joints)
    if len(set(names)) != len(names):
        raise f.fail("joints", f"joint names must be unique, got {list(names)}")
    for i, j in enumerate(joints):
        if j.screw_axis is not None:
            if j.screw_axis not in names or joints[names.index(j.screw_axis)].type != "prismatic":
                raise f.fail(f"joints[{i}].screw_axis", f"expected the name of a prismatic "
                             f"joint, got {j.screw_axis!r}")
    if "tool" not in raw:
        raise f.fail("tool", "missing: the tool frame at the zero configuration")
    calibrate = f.mapping(raw.get("calibrate", {}) or {}, "calibrate")
    ratios = calibrate.get("ratios", [])
    if ratios == "all":
        ratios = list(names)
    if not isinstance(ratios, list) or any(r not in names for r in ratios):
        raise f.fail("calibrate.ratios", f"expected 'all' or a list of joint names from "
                     f"{', '.join(names)}, got {ratios!r}")
    measurement = _measurement(f, raw.get("measurement"), bool(raw.get("targets")))
    extra = {k: raw[k] for k in ("description", "calibration") if k in raw}
    if "joint_limits" in raw:
        extra["joint_limits"] = _rate_limits(f, raw["joint_limits"], names)
    model = Model(name=str(raw.get("name", Path(source).stem)), joints=joints,
                  tool=_tool(f, raw["tool"]), length_unit=unit,
                  constraints=_constraints(f, raw.get("constraints"), names),
                  calibrate_ratios=frozenset(ratios), measurement=measurement,
                  targets=_targets(f, raw.get("targets")), extra=extra)
    from poe_calibration.io.compliance_yaml import read_compliance

    return read_compliance(raw.get("compliance"), model, source)


def _rate_limits(f: _Fields, raw: Any, names: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """``joint_limits``: per joint name, positive ``velocity`` and ``effort`` (SI)."""
    table = f.mapping(raw, "joint_limits")
    out: dict[str, dict[str, float]] = {}
    for name, values in table.items():
        if name not in names:
            raise f.fail(f"joint_limits.{name}", f"not a joint of the model "
                         f"({', '.join(names)})")
        values = f.mapping(values, f"joint_limits.{name}")
        entry = {}
        for key, value in values.items():
            if key not in ("velocity", "effort") or isinstance(value, bool) or not isinstance(
                    value, int | float) or not value > 0:
                raise f.fail(f"joint_limits.{name}.{key}", "expected velocity or effort, a "
                             f"positive number (SI), got {key}: {value!r}")
            entry[key] = float(value)
        out[str(name)] = entry
    return out


def load_model(path: str | Path) -> Model:
    """Read a MODEL.yaml (or RESULT.yaml); ModelError names the file and field."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ModelError(f"cannot read the model file: {exc.strerror}", source=str(path)) from exc
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark else str(path)
        raise ModelError(f"not valid YAML: {getattr(exc, 'problem', exc)}", source=where) from exc
    return model_from_dict(raw, str(path))


def _floats(a: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(a).ravel()]


def model_to_dict(model: Model, calibration: dict[str, Any] | None = None) -> dict[str, Any]:
    """The YAML mapping of a model; floats at full precision, so reloading is exact."""
    joints = []
    for j in model.joints:
        item: dict[str, Any] = {"name": j.name, "type": j.type, "twist": _floats(j.twist)}
        if j.ratio != 1.0 or j.name in model.calibrate_ratios:
            item["ratio"] = float(j.ratio)
        if j.limits is not None:
            item["limits"] = [float(j.limits[0]), float(j.limits[1])]
        if j.screw_axis is not None:
            item["screw_axis"] = j.screw_axis
        joints.append(item)
    pos, quat = se3.to_pose(model.tool)
    out: dict[str, Any] = {"name": model.name}
    if "description" in model.extra:
        out["description"] = model.extra["description"]
    out |= {"units": {"length": model.length_unit, "angle": "rad"}, "joints": joints,
            "tool": {"pose": {"position": _floats(pos), "quaternion": _floats(quat)}}}
    if "joint_limits" in model.extra:  # a URDF's velocity and effort limits, kept
        out["joint_limits"] = model.extra["joint_limits"]
    if model.calibrate_ratios:
        out["calibrate"] = {"ratios": [n for n in model.joint_names
                                       if n in model.calibrate_ratios]}
    if model.constraints:
        out["constraints"] = [{"type": c.kind, "joints": list(c.joints)}
                              for c in model.constraints]
    if model.measurement is not None:
        meas = model.measurement
        out["measurement"] = {
            "sigma_position": (list(meas.position_axes) if meas.position_axes
                               else meas.sigma_position),
            "sigma_orientation": (list(meas.orientation_axes) if meas.orientation_axes
                                  else meas.sigma_orientation)}
        if model.targets and out["measurement"]["sigma_orientation"] == (
                DEFAULT_SIGMA_ORIENTATION):  # position-only: what leaving it out reads as
            del out["measurement"]["sigma_orientation"]
        if meas.noise_frame is not None:
            out["measurement"]["noise_frame"] = meas.noise_frame
    if model.targets:
        out["targets"] = [{"name": t.name, "position": _floats(t.position)}
                          for t in model.targets]
    from poe_calibration.io.compliance_yaml import compliance_to_dict

    section = compliance_to_dict(model)
    if section is not None:
        out["compliance"] = section
    if calibration is not None:
        out["calibration"] = calibration
    return out


def save_model(path: str | Path, model: Model, calibration: dict[str, Any] | None = None,
               header: str = "") -> None:
    """Write a MODEL.yaml / RESULT.yaml, with a comment header stating the units (whole
    or not at all: :mod:`.atomic`)."""
    unit = model.length_unit
    text = (f"# poe_calibration model. Lengths in {unit}, angles in rad; twists are [v; ω]"
            f" at the zero configuration in the measurement frame.\n")
    if header:
        text += "".join(f"# {line}\n" for line in header.splitlines())
    text += yaml.safe_dump(model_to_dict(model, calibration), sort_keys=False,
                           default_flow_style=None, width=100)
    write_atomic(path, text)
