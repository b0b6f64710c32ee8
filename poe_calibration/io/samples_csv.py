"""The sample CSV file: one calibration sample per row.

Format::

    # poe_calibration samples; length unit: mm; joint coordinates: rad (prismatic: mm)
    stamp,joint_1,...,joint_n,x,y,z,qx,qy,qz,qw
    12.5,0.1,...,0.3,412.0,-3.5,250.0,0.0,0.0,0.0,1.0

* Lines whose first non-blank character is ``#`` are comments; blank lines are skipped.
* The first other line is the header: one column per model joint (any order), the measured
  tool pose ``x,y,z`` (model length unit) and ``qx,qy,qz,qw`` (unit quaternion, scalar
  last), and optionally a ``stamp`` column (seconds; ``nan`` means unknown).
* A comment stating ``length unit: <unit>`` is checked against the expected unit when the
  reader is given one.
* Position-only samples (a laser tracker seeing reflectors on the tool) have a ``marker``
  column (the target's name or index in the model's ``targets``) and ``x,y,z`` only::

      joint_1,...,joint_n,marker,x,y,z

* An instrument that reports its own noise may add the covariance of each sample: the
  upper triangle ``cov_<a>_<b>`` of the covariance of [x, y, z, rx, ry, rz] (poses: 21
  columns, cov_x_x, cov_x_y, ..., cov_rz_rz) or of [x, y, z] (target positions: 6
  columns), in the model's length unit squared and rad² (rx, ry, rz: a rotation vector),
  along the axes of the noise frame (``measurement.noise_frame``: the measurement
  frame, or the tool's for a wrist camera). Each must be symmetric positive definite.

:func:`read_samples_csv` and :func:`write_samples_csv` handle whole files; the durable
session log that appends one row per captured sample is
:class:`poe_calibration.io.sample_log.SampleLog`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.measurement.noise import validate_covariance
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.spatial import se3
from poe_calibration.errors import SampleError
from poe_calibration.io.atomic import atomic_file

POSE_COLUMNS: tuple[str, ...] = ("x", "y", "z", "qx", "qy", "qz", "qw")
POINT_COLUMNS: tuple[str, ...] = ("marker", "x", "y", "z")
STAMP_COLUMN = "stamp"
COVARIANCE_AXES: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")
COVARIANCE_PREFIX = "cov_"
QUATERNION_TOLERANCE = 1e-3
_UNIT_PATTERN = re.compile(r"length unit:\s*([^;\s]+)")

PathLike = str | os.PathLike[str]


def header_columns(joint_names: Sequence[str], *, stamp: bool,
                   points: bool = False) -> list[str]:
    """The column names a file for ``joint_names`` has, in the order this module writes
    (``points``: a position-only file, ``marker,x,y,z``)."""
    _check_joint_names(joint_names)
    return (([STAMP_COLUMN] if stamp else []) + list(joint_names)
            + list(POINT_COLUMNS if points else POSE_COLUMNS))


def covariance_columns(rows: int) -> list[str]:
    """``cov_<a>_<b>`` for the upper triangle of a (rows × rows) covariance."""
    names = COVARIANCE_AXES[:rows]
    return [f"{COVARIANCE_PREFIX}{names[i]}_{names[j]}" for i in range(rows)
            for j in range(i, rows)]


def covariance_comment(length_unit: str) -> str:
    """The comment stating the covariance columns' units and frame."""
    return (f"# cov_<a>_<b>: noise covariance of [x y z rx ry rz] ({length_unit}^2, rad^2; "
            "r: rotation vector) along the axes of the noise frame (measurement.noise_frame)")


def _covariance(values: NDArray[np.float64], columns: list[str], rows: int,
                lines: list[tuple[int, str]], source: str) -> NDArray[np.float64]:
    """The (m, rows, rows) covariances of the parsed rows, validated per file line."""
    cov = np.zeros((len(values), rows, rows))
    names = COVARIANCE_AXES[:rows]
    for i in range(rows):
        for j in range(i, rows):
            col = values[:, columns.index(f"{COVARIANCE_PREFIX}{names[i]}_{names[j]}")]
            cov[:, i, j] = cov[:, j, i] = col
    return validate_covariance(cov, np.array([n for n, _ in lines]), source)


def _covariance_columns(columns: list[str], rows: int, source: str) -> list[str]:
    """The covariance columns of a header: none, or all of them."""
    given = [c for c in columns if c.startswith(COVARIANCE_PREFIX)]
    if not given:
        return []
    wanted = covariance_columns(rows)
    missing = [c for c in wanted if c not in given]
    extra = [c for c in given if c not in wanted]
    if missing or extra:
        raise SampleError(f"covariance columns must be all of {','.join(wanted)} "
                          f"(missing {missing}, unknown {extra})", source=source)
    return wanted


def comment_line(length_unit: str) -> str:
    """The leading comment stating the units (without the newline)."""
    return (f"# poe_calibration samples; length unit: {length_unit}; "
            f"joint coordinates: rad (prismatic: {length_unit})")


def read_samples_csv(path: PathLike, joint_names: Sequence[str], *,
                     length_unit: str | None = None, allow_empty: bool = False,
                     target_names: Sequence[str] = ()) -> Samples:
    """Read a sample CSV file.

    Args:
        path: the file.
        joint_names: the model's joint names, in model order; the file's joint columns are
            matched by name and reordered to this order.
        length_unit: if given and the file states a length unit in a comment, they must agree.
        allow_empty: accept a file with a header and no rows (an empty log).
        target_names: the model's targets, for position-only files (``marker`` column).

    Raises:
        SampleError: naming ``path:line`` or the column for any malformed content.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SampleError(f"cannot read sample file: {exc.strerror}", source=str(path)) from exc
    comments, header, data = _split_lines(text)
    source = str(path)
    if header is None:
        raise SampleError("empty file: no header row, expected "
                          f"{','.join(header_columns(joint_names, stamp=False))}", source=source)
    _check_unit(comments, length_unit, source)
    header_line, columns = header
    if "marker" in columns:
        return _read_points(columns, data, joint_names, target_names, source,
                            f"{source}:{header_line}", allow_empty)
    cov_cols = _covariance_columns(columns, 6, f"{source}:{header_line}")
    order, stamp_index = _match_columns(columns, joint_names, f"{source}:{header_line}",
                                        (*POSE_COLUMNS, *cov_cols))
    if not data:
        if allow_empty:
            return _empty_samples(joint_names)
        raise SampleError("empty file: header but no sample rows", source=source)
    values = _parse_rows(data, len(columns), columns, source)
    _check_finite(values, data, columns, stamp_index, source)
    n = len(joint_names)
    theta = values[:, order[:n]]
    position = values[:, order[n:n + 3]]
    quat = _checked_quaternions(values[:, order[n + 3:n + 7]], data, source)
    poses = np.zeros((len(data), 4, 4))
    poses[:, :3, :3] = se3.rotation_from_quaternion(quat)
    poses[:, :3, 3] = position
    poses[:, 3, 3] = 1.0
    stamps = values[:, stamp_index] if stamp_index is not None else np.full(len(data), np.nan)
    cov = _covariance(values, columns, 6, data, source) if cov_cols else None
    return Samples(tuple(joint_names), theta, poses, stamps, covariance=cov)


def write_samples_csv(path: PathLike, samples: Samples, length_unit: str) -> None:
    """Write ``samples`` to ``path`` (overwriting), with the units comment and a header.

    The ``stamp`` column is written when any stamp is known. Values are written with 17
    significant digits, so a read gives back the same numbers (poses to rounding of the
    quaternion conversion, ~1e-16).
    """
    has_stamp = bool(np.isfinite(samples.stamps).any())
    columns = header_columns(samples.joint_names, stamp=has_stamp)
    rows = _rows(samples.theta, samples.poses, samples.stamps if has_stamp else None)
    if samples.covariance is not None:
        columns += covariance_columns(6)
        rows = np.hstack([rows, _triangle(samples.covariance)])
    with atomic_file(path) as stream:
        stream.write(comment_line(length_unit) + "\n")
        if samples.covariance is not None:
            stream.write(covariance_comment(length_unit) + "\n")
        stream.write(",".join(columns) + "\n")
        if len(rows):
            np.savetxt(stream, rows, fmt="%.17g", delimiter=",")


# -- parsing helpers ---------------------------------------------------------------------

def _check_joint_names(joint_names: Sequence[str]) -> None:
    reserved = {STAMP_COLUMN, *POSE_COLUMNS}
    clash = [name for name in joint_names if name in reserved]
    if clash:
        raise SampleError(f"joint names {clash} clash with the reserved columns "
                          f"{STAMP_COLUMN},{','.join(POSE_COLUMNS)}")
    if len(set(joint_names)) != len(joint_names):
        raise SampleError(f"joint names are not unique: {list(joint_names)}")


def _split_lines(text: str) -> tuple[list[str], tuple[int, list[str]] | None,
                                     list[tuple[int, str]]]:
    """Comments, the header (line number, column names) and the data lines with numbers."""
    comments: list[str] = []
    header: tuple[int, list[str]] | None = None
    data: list[tuple[int, str]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            comments.append(stripped)
        elif header is None:
            header = (number, [name.strip() for name in stripped.split(",")])
        else:
            data.append((number, stripped))
    return comments, header, data


def _check_unit(comments: list[str], expected: str | None, source: str) -> None:
    if expected is None:
        return
    for comment in comments:
        match = _UNIT_PATTERN.search(comment)
        if match and match.group(1) != expected:
            raise SampleError(f"file states length unit {match.group(1)!r}, "
                              f"expected {expected!r}", source=source)


def _read_points(columns: list[str], data: list[tuple[int, str]], joint_names: Sequence[str],
                 target_names: Sequence[str], source: str, header_source: str,
                 allow_empty: bool = False) -> Samples:
    """Position-only rows: joints, marker (name or index), x, y, z (and covariances)."""
    cov_cols = _covariance_columns(columns, 3, header_source)
    order, stamp_index = _match_columns(columns, joint_names, header_source,
                                        (*POINT_COLUMNS, *cov_cols))
    if not data and allow_empty:
        n = len(joint_names)
        return Samples.of_points(tuple(joint_names), np.zeros((0, n)), np.zeros((0, 3)),
                                 np.zeros(0, dtype=int), np.zeros(0))
    if not data:
        raise SampleError("empty file: header but no sample rows", source=source)
    col = columns.index("marker")
    lookup = {name: str(i) for i, name in enumerate(target_names)}
    lines = []
    for number, line in data:
        fields = line.split(",")
        if len(fields) == len(columns):
            key = fields[col].strip()
            index = lookup.get(key, key)
            if not index.isdigit() or int(index) >= len(target_names):
                raise SampleError(f"column marker: unknown target {key!r}; the model's targets "
                                  f"are {', '.join(target_names) or 'none'} (name or index)",
                                  source=f"{source}:{number}")
            fields[col] = index
        lines.append((number, ",".join(fields)))
    values = _parse_rows(lines, len(columns), columns, source)
    _check_finite(values, lines, columns, stamp_index, source)
    n = len(joint_names)
    stamps = values[:, stamp_index] if stamp_index is not None else None
    cov = _covariance(values, columns, 3, lines, source) if cov_cols else None
    return Samples.of_points(tuple(joint_names), values[:, order[:n]],
                             values[:, order[n + 1:n + 4]], values[:, order[n]].astype(int),
                             stamps, cov)


def write_points_csv(path: PathLike, samples: Samples, length_unit: str,
                     target_names: Sequence[str]) -> None:
    """Write position-only ``samples`` (markers written by target name)."""
    if samples.markers is None:
        raise SampleError("write_points_csv needs position-only samples (with markers)")
    has_stamp = bool(np.isfinite(samples.stamps).any())
    cov = None if samples.covariance is None else _triangle(samples.covariance)
    with atomic_file(path) as stream:
        stream.write(comment_line(length_unit) + "\n")
        if cov is not None:
            stream.write(covariance_comment(length_unit) + "\n")
        stream.write(",".join(([STAMP_COLUMN] if has_stamp else []) + list(samples.joint_names)
                              + list(POINT_COLUMNS)
                              + (covariance_columns(3) if cov is not None else [])) + "\n")
        for i in range(len(samples)):
            row = ([f"{samples.stamps[i]:.17g}"] if has_stamp else []) + [
                f"{v:.17g}" for v in samples.theta[i]] + [target_names[samples.markers[i]]] + [
                f"{v:.17g}" for v in samples.positions[i]] + (
                [] if cov is None else [f"{v:.17g}" for v in cov[i]])
            stream.write(",".join(row) + "\n")


def _match_columns(columns: list[str], joint_names: Sequence[str], source: str,
                   measured: Sequence[str] = POSE_COLUMNS) -> tuple[NDArray[np.intp], int | None]:
    """Column index of each joint then the measured columns (x..qw, or marker,x,y,z), and
    of the stamp column if present."""
    wanted = list(joint_names) + list(measured)
    expected = ",".join([*joint_names, *measured])
    duplicates = sorted({name for name in columns if columns.count(name) > 1})
    if duplicates:
        raise SampleError(f"duplicate columns {duplicates}", source=source)
    missing = [name for name in wanted if name not in columns]
    if missing:
        raise SampleError(f"missing columns {missing}; expected the columns {expected} "
                          "(any order, optional leading 'stamp')", source=source)
    extra = [name for name in columns if name not in wanted and name != STAMP_COLUMN]
    if extra:
        raise SampleError(f"unknown columns {extra}; expected only {expected} "
                          "and optionally 'stamp'", source=source)
    index = {name: i for i, name in enumerate(columns)}
    order = np.array([index[name] for name in wanted], dtype=np.intp)
    return order, index.get(STAMP_COLUMN)


def _parse_rows(data: list[tuple[int, str]], width: int, columns: list[str],
                source: str) -> NDArray[np.float64]:
    """All data rows as an (m, width) float array; on failure find the bad field."""
    lines = [line for _, line in data]
    try:
        values = np.loadtxt(lines, delimiter=",", dtype=float, ndmin=2, comments=None)
    except ValueError:
        values = None
    if values is None or values.shape != (len(data), width):
        _raise_first_bad_field(data, width, columns, source)
    return np.asarray(values, dtype=float)


def _raise_first_bad_field(data: list[tuple[int, str]], width: int, columns: list[str],
                           source: str) -> NoReturn:
    for number, line in data:
        fields = line.split(",")
        if len(fields) != width:
            raise SampleError(f"{len(fields)} fields, the header has {width}",
                              source=f"{source}:{number}")
        for column, field_text in zip(columns, fields, strict=True):
            try:
                float(field_text)
            except ValueError as err:
                raise SampleError(f"column {column!r}: {field_text.strip()!r} is not a number",
                                  source=f"{source}:{number}") from err
    raise SampleError("cannot parse the sample rows", source=source)


def _check_finite(values: NDArray[np.float64], data: list[tuple[int, str]],
                  columns: list[str], stamp_index: int | None, source: str) -> None:
    """Raise at the first NaN/inf (a NaN stamp means 'unknown' and is allowed)."""
    bad = ~np.isfinite(values)
    if stamp_index is not None:
        bad[:, stamp_index] = np.isinf(values[:, stamp_index])
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise SampleError(f"column {columns[col]!r}: value {values[row, col]} is not finite",
                          source=f"{source}:{data[row][0]}")


def _checked_quaternions(quat: NDArray[np.float64], data: list[tuple[int, str]],
                         source: str) -> NDArray[np.float64]:
    norm = np.linalg.norm(quat, axis=1)
    bad = np.abs(norm - 1.0) > QUATERNION_TOLERANCE
    if bad.any():
        row = int(np.argmax(bad))
        raise SampleError(f"quaternion (qx,qy,qz,qw) has norm {norm[row]:.6g}, must be 1 "
                          f"within {QUATERNION_TOLERANCE:g}", source=f"{source}:{data[row][0]}")
    return quat / norm[:, None]


def _rows(theta: NDArray[np.float64], poses: NDArray[np.float64],
          stamps: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """The (m, columns) numeric table in this module's column order."""
    quat = se3.quaternion_from_rotation(poses[:, :3, :3], canonical=False)
    parts = [theta, poses[:, :3, 3], quat]
    if stamps is not None:
        parts.insert(0, np.asarray(stamps, dtype=float)[:, None])
    return np.hstack(parts)


def _triangle(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """The upper triangles (m, d(d+1)/2) in ``covariance_columns`` order."""
    i, j = np.triu_indices(cov.shape[1])
    return cov[:, i, j]


def _empty_samples(joint_names: Sequence[str]) -> Samples:
    return Samples(tuple(joint_names), np.zeros((0, len(joint_names))), np.zeros((0, 4, 4)),
                   np.zeros(0))
