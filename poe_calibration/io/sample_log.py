"""The crash-safe session log: one durable sample CSV row per captured sample.

:class:`SampleLog` writes the format of :mod:`poe_calibration.io.samples_csv`, appending
one row per captured sample (``fsync`` after each), and resumes or rotates an existing
log without ever deleting one.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.errors import SampleError
from poe_calibration.io.atomic import fsync_folder
from poe_calibration.io.samples_csv import (
    PathLike,
    _check_unit,
    _rows,
    _split_lines,
    comment_line,
    header_columns,
    read_samples_csv,
)

ROTATION_TOLERANCE = 1e-6


class SampleLog:
    """An append-only, crash-safe sample CSV log.

    Each :meth:`append` writes one complete row to an unbuffered, append-only file
    descriptor and then ``fsync``s it, so a crash, power cut after return, or SIGKILL
    loses no appended row. A write that fails (a full disk, a file-size limit, an I/O
    error) is undone: the file is truncated back to its last whole row and the
    :class:`OSError` raised, so the log never holds half a row and a later append (once
    there is room again) continues it.
    Opening an existing log with the same header resumes it (rows are appended); a log
    with another header or length unit raises :class:`SampleError`. :meth:`rotate`
    moves the current file to a numbered name and starts a fresh one; no log is ever
    deleted or truncated.

    With ``target_names`` the log holds target points (``stamp,joints...,marker,x,y,z``,
    the marker written by name): :meth:`append` then takes ``marker=`` (the target's
    index) and :meth:`load` gives position-only samples.
    """

    def __init__(self, path: PathLike, joint_names: Sequence[str], length_unit: str, *,
                 target_names: Sequence[str] | None = None) -> None:
        self.path = Path(path)
        self.joint_names = tuple(joint_names)
        self.length_unit = length_unit
        self.target_names = None if target_names is None else tuple(target_names)
        self._columns = header_columns(self.joint_names, stamp=True,
                                       points=self.target_names is not None)
        self._fd: int | None = None
        self._open()

    # -- public API -------------------------------------------------------------------

    def append(self, theta: ArrayLike, pose: ArrayLike, stamp: float = float("nan"), *,
               marker: int | None = None) -> None:
        """Durably append one sample: joint coordinates (n,), tool pose 4x4 (a target
        point: its translation), stamp (s), and for a points log the target ``marker``."""
        theta_arr, pose_arr = self._checked_row(theta, pose)
        if self.target_names is not None:
            if marker is None or not 0 <= int(marker) < len(self.target_names):
                raise SampleError(f"marker {marker!r} is not a target index (0 to "
                                  f"{len(self.target_names) - 1})", source=str(self.path))
            fields = ([f"{float(stamp):.17g}"] + [f"{v:.17g}" for v in theta_arr]
                      + [self.target_names[int(marker)]]
                      + [f"{v:.17g}" for v in pose_arr[:3, 3]])
            self._write(",".join(fields) + "\n")
            return
        if marker is not None:
            raise SampleError("a pose log takes no marker", source=str(self.path))
        row = _rows(theta_arr[None, :], pose_arr[None, :, :], np.array([float(stamp)]))[0]
        line = ",".join(f"{value:.17g}" for value in row) + "\n"
        self._write(line)

    def flush(self) -> None:
        """fsync (every append already does; harmless to call)."""
        if self._fd is not None:
            os.fsync(self._fd)

    def load(self) -> Samples:
        """The samples in the current file (possibly none)."""
        self.flush()
        return read_samples_csv(self.path, self.joint_names, length_unit=self.length_unit,
                                allow_empty=True, target_names=self.target_names or ())

    def rotate(self) -> Path:
        """Move the current log to ``<stem>.<N><suffix>`` and start a new, empty one.

        N is the smallest positive number not in use. Returns the archived file's path.
        """
        self.close()
        while True:
            target = self._free_numbered_name()
            try:
                os.link(self.path, target)  # never overwrites: fails if target exists
                os.unlink(self.path)
                break
            except FileExistsError:  # another process took the name: try the next one
                continue
            except OSError:  # no hard links on this filesystem: rename to the free name
                os.rename(self.path, target)
                break
        fsync_folder(self.path.parent)
        self._open()
        return target

    def close(self) -> None:
        """Close the file; appending again needs a new :class:`SampleLog`."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            try:
                os.fsync(fd)
            finally:
                os.close(fd)

    def __enter__(self) -> SampleLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- helpers ------------------------------------------------------------------------

    def _open(self) -> None:
        """Create the file with comment and header, or check an existing one's header."""
        exists = self.path.exists() and self.path.stat().st_size > 0
        if exists:
            self._check_existing()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        if not exists:
            self._write(comment_line(self.length_unit) + "\n" + ",".join(self._columns) + "\n")
            fsync_folder(self.path.parent)

    def _check_existing(self) -> None:
        """Raise unless the existing file has this log's header, unit and whole lines."""
        text = self.path.read_text(encoding="utf-8")
        source = str(self.path)
        comments, header, _ = _split_lines(text)
        if header is None:
            raise SampleError("existing log has no header row", source=source)
        _check_unit(comments, self.length_unit, source)
        line, columns = header
        if columns != self._columns:
            raise SampleError(f"existing log header {','.join(columns)} differs from "
                              f"{','.join(self._columns)}; use another file or rotate it",
                              source=f"{source}:{line}")
        if not text.endswith("\n"):
            raise SampleError("existing log ends in an incomplete line (interrupted write); "
                              "repair or move the file before resuming",
                              source=f"{source}:{text.count(chr(10)) + 1}")

    def _write(self, text: str) -> None:
        """Append ``text`` whole and fsync it, or leave the file as it was and raise."""
        fd = self._fd
        if fd is None:
            raise SampleError("sample log is closed", source=str(self.path))
        data = memoryview(text.encode("utf-8"))
        size = os.fstat(fd).st_size
        try:
            while data:
                data = data[os.write(fd, data):]
            os.fsync(fd)
        except OSError as exc:
            try:
                os.ftruncate(fd, size)  # no half row: the next append starts a line
            except OSError:
                pass
            if exc.filename is None:
                exc.filename = str(self.path)
            raise

    def _checked_row(self, theta: ArrayLike,
                     pose: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        source = str(self.path)
        theta_arr = np.asarray(theta, dtype=float)
        pose_arr = np.asarray(pose, dtype=float)
        if theta_arr.shape != (len(self.joint_names),):
            raise SampleError(f"theta must have shape ({len(self.joint_names)},), "
                              f"got {theta_arr.shape}", source=source)
        if pose_arr.shape != (4, 4):
            raise SampleError(f"pose must be 4x4, got {pose_arr.shape}", source=source)
        if not (np.isfinite(theta_arr).all() and np.isfinite(pose_arr).all()):
            raise SampleError("sample contains NaN or inf", source=source)
        rot = pose_arr[:3, :3]
        if (np.abs(rot.T @ rot - np.eye(3)).max() > ROTATION_TOLERANCE
                or np.linalg.det(rot) <= 0):
            raise SampleError("pose rotation is not a rotation matrix", source=source)
        return theta_arr, pose_arr

    def _free_numbered_name(self) -> Path:
        number = 1
        while True:
            candidate = self.path.with_name(f"{self.path.stem}.{number}{self.path.suffix}")
            if not candidate.exists():
                return candidate
            number += 1
