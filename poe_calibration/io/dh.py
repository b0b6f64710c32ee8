"""The DH table file format (DH.yaml): reading and writing :class:`DHTable`.

The geometry (a DH / modified-DH table ↔ a POE model, the conventions and the handling
of nearly parallel axes) is :mod:`poe_calibration.core.model.dh`; its table, model builders
and constants are re-exported here, so ``poe_calibration.io`` names them as before.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from poe_calibration.core.model.dh import (
    CONVENTIONS,
    PARALLEL_TOLERANCE,
    Array,
    Convention,
    DHTable,
    link_transform,
    model_from_dh,
    model_to_dh,
)
from poe_calibration.core.model.model import LENGTH_UNITS
from poe_calibration.errors import ModelError
from poe_calibration.io.atomic import write_atomic

__all__ = [
    "CONVENTIONS",
    "PARALLEL_TOLERANCE",
    "Convention",
    "DHTable",
    "dh_from_dict",
    "dh_to_dict",
    "link_transform",
    "load_dh",
    "model_from_dh",
    "model_to_dh",
    "save_dh",
]


# ---------------------------------------------------------------- DH.yaml files


def _fail(source: str, field: str, message: str) -> ModelError:
    return ModelError(f"field {field}: {message}", source=source)


def _transform(raw: Any, field: str, source: str) -> Array:
    """``{position: [x,y,z], rpy: [r,p,y]}`` or ``{position, quaternion: [qx,qy,qz,qw]}``."""
    from scipy.spatial.transform import Rotation

    if raw is None:
        return np.eye(4)
    if not isinstance(raw, dict):
        raise _fail(source, field, "expected a mapping {position, rpy | quaternion}")
    unknown = set(raw) - {"position", "rpy", "quaternion"}
    if unknown:
        raise _fail(source, field, f"unknown keys {sorted(unknown)}")

    def vec(key: str, size: int, default: list[float]) -> Array:
        value = raw.get(key, default)
        if not isinstance(value, list) or len(value) != size:
            raise _fail(source, f"{field}.{key}", f"expected a list of {size} numbers, got "
                        f"{value!r}")
        try:
            out = np.array([float(v) for v in value])
        except (TypeError, ValueError) as err:
            raise _fail(source, f"{field}.{key}", f"expected numbers, got {value!r}") from err
        if not np.all(np.isfinite(out)):
            raise _fail(source, f"{field}.{key}", f"expected finite numbers, got {value!r}")
        return out

    g = np.eye(4)
    g[:3, 3] = vec("position", 3, [0.0, 0.0, 0.0])
    if "quaternion" in raw and "rpy" in raw:
        raise _fail(source, field, "give rpy or quaternion, not both")
    if "quaternion" in raw:
        q = vec("quaternion", 4, [0.0, 0.0, 0.0, 1.0])
        if abs(np.linalg.norm(q) - 1) > 1e-6:
            raise _fail(source, f"{field}.quaternion", "expected a unit quaternion [qx, qy, "
                        "qz, qw]")
        g[:3, :3] = Rotation.from_quat(q).as_matrix()
    else:
        g[:3, :3] = Rotation.from_euler("xyz", vec("rpy", 3, [0.0, 0.0, 0.0])).as_matrix()
    return g


def dh_from_dict(raw: Any, source: str = "<dh>") -> DHTable:
    """A DHTable from parsed DH.yaml::

        name: franka_fr3
        convention: mdh              # dh | mdh
        units: {length: m}           # m | mm; angles in rad
        joints:
          - {name: joint_1, type: revolute, d: 0.333, theta: 0, a: 0, alpha: 0,
             limits: [-2.74, 2.74]}
        base: {position: [0, 0, 0], rpy: [0, 0, 0]}      # optional
        tool: {position: [0, 0, 0.107], quaternion: [0, 0, 0, 1]}  # optional
    """
    if not isinstance(raw, dict):
        raise _fail(source, "(top level)", "expected a mapping")
    unknown = set(raw) - {"name", "convention", "units", "joints", "base", "tool",
                          "description"}
    if unknown:
        raise _fail(source, "(top level)", f"unknown keys {sorted(unknown)}")
    conv = raw.get("convention")
    if conv not in CONVENTIONS:
        raise _fail(source, "convention", f"expected one of {', '.join(CONVENTIONS)}, got "
                    f"{conv!r}")
    units = raw.get("units", {"length": "m"})
    unit = units.get("length", "m") if isinstance(units, dict) else None
    if unit not in LENGTH_UNITS:
        raise _fail(source, "units.length", f"expected one of {', '.join(LENGTH_UNITS)}, "
                    f"got {unit!r}")
    joints = raw.get("joints")
    if not isinstance(joints, list) or not joints:
        raise _fail(source, "joints", "expected a non-empty list of rows")
    rows, types, names, lims = [], [], [], []
    for i, item in enumerate(joints):
        field = f"joints[{i}]"
        if not isinstance(item, dict):
            raise _fail(source, field, "expected a mapping {name, type, d, theta, a, alpha}")
        extra = set(item) - {"name", "type", "d", "theta", "a", "alpha", "limits"}
        if extra:
            raise _fail(source, field, f"unknown keys {sorted(extra)}")
        row = []
        for key in ("d", "theta", "a", "alpha"):
            v = item.get(key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise _fail(source, f"{field}.{key}", f"expected a finite number, got {v!r}")
            row.append(float(v))
        rows.append(row)
        jtype = item.get("type", "revolute")
        if jtype not in ("revolute", "prismatic"):
            raise _fail(source, f"{field}.type", f"expected revolute or prismatic, got "
                        f"{jtype!r}")
        types.append(jtype)
        name = item.get("name", f"joint_{i + 1}")
        if not isinstance(name, str) or not name:
            raise _fail(source, f"{field}.name", "expected a non-empty string")
        names.append(name)
        lim = item.get("limits")
        if lim is not None:
            ok = (isinstance(lim, list) and len(lim) == 2
                  and all(isinstance(v, int | float) and math.isfinite(v) for v in lim)
                  and lim[0] < lim[1])
            if not ok:
                raise _fail(source, f"{field}.limits", f"expected [low, high] with low < high, "
                            f"got {lim!r}")
            lim = (float(lim[0]), float(lim[1]))
        lims.append(lim)
    if len(set(names)) != len(names):
        raise _fail(source, "joints", f"joint names must be unique, got {names}")
    return DHTable(convention=conv, rows=np.array(rows), joint_types=tuple(types),
                   base=_transform(raw.get("base"), "base", source),
                   tool=_transform(raw.get("tool"), "tool", source), length_unit=unit,
                   joint_names=tuple(names), limits=tuple(lims),
                   name=str(raw.get("name", Path(source).stem)))


def load_dh(path: str | Path) -> DHTable:
    """Read a DH.yaml (see :func:`dh_from_dict`); ModelError names the file and field."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ModelError(f"cannot read the DH file: {exc.strerror}", source=str(path)) from exc
    except yaml.YAMLError as exc:
        raise ModelError(f"not valid YAML: {exc}", source=str(path)) from exc
    return dh_from_dict(raw, str(path))


def dh_to_dict(table: DHTable) -> dict[str, Any]:
    """The DH.yaml mapping of a table (full float precision)."""
    from scipy.spatial.transform import Rotation

    def pose(g: Array) -> dict[str, list[float]]:
        q = Rotation.from_matrix(g[:3, :3]).as_quat(canonical=True)
        return {"position": [float(x) for x in g[:3, 3]], "quaternion": [float(x) for x in q]}

    joints = []
    for i, (d, th, a, al) in enumerate(table.rows):
        item: dict[str, Any] = {
            "name": table.joint_names[i] if table.joint_names else f"joint_{i + 1}",
            "type": table.joint_types[i], "d": float(d), "theta": float(th), "a": float(a),
            "alpha": float(al)}
        limits = table.limits[i] if table.limits else None
        if limits is not None:
            item["limits"] = [float(v) for v in limits]
        joints.append(item)
    return {"name": table.name, "convention": table.convention,
            "units": {"length": table.length_unit}, "joints": joints,
            "base": pose(table.base), "tool": pose(table.tool)}


def save_dh(path: str | Path, table: DHTable) -> None:
    """Write a DH.yaml that :func:`load_dh` reads back exactly."""
    write_atomic(path, yaml.safe_dump(dh_to_dict(table), sort_keys=False,
                                      default_flow_style=None, width=100))
