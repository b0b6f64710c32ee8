"""POSES.csv: joint values to drive the robot to, one pose a row (``poe-calibrate plan``).

A header with the model's joint names, then one row per pose: rad for revolute and
helical joints, the model's length unit for prismatic ones (the joint coordinates θ of
eq. 1). ``sim_robot`` follows such a file (parameter ``poses``); on a real robot it is
the list of poses to move to, in order, while the calibration node captures a sample
at each dwell.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import NDArray

from poe_calibration.errors import SampleError

Array = NDArray[np.float64]


def write_poses_csv(stream: IO[str], joint_names: Sequence[str], theta: Array) -> None:
    """Write the header and one row per pose of ``theta`` (m, n), 12 significant digits."""
    writer = csv.writer(stream, lineterminator="\n")
    writer.writerow(joint_names)
    writer.writerows([[f"{v:.12g}" for v in row] for row in theta])


def read_poses_csv(path: str | Path, joint_names: Sequence[str]) -> Array:
    """The poses (m, n) of ``path`` in the order of ``joint_names`` (the header may list
    them in any order; extra columns are an error). SampleError naming the file, line
    and column for a missing joint, a bad number or an empty file."""
    src = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise SampleError(f"{src}: cannot read: {exc.strerror}") from exc
    # (file line number, text) of the lines that are neither blank nor comments
    lines = [(number, line) for number, line in enumerate(text.splitlines(), start=1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise SampleError(f"{src}: empty; expected a header of joint names and pose rows")
    header = [c.strip() for c in lines[0][1].split(",")]
    missing = [n for n in joint_names if n not in header]
    extra = [c for c in header if c not in joint_names]
    if missing or extra:
        raise SampleError(f"{src}: header {header}: expected the joints {list(joint_names)}"
                          + (f"; missing {missing}" if missing else "")
                          + (f"; unknown {extra}" if extra else ""))
    order = [header.index(n) for n in joint_names]
    rows = []
    for number, line in lines[1:]:
        fields = line.split(",")
        if len(fields) != len(header):
            raise SampleError(f"{src}: line {number}: {len(fields)} fields, expected "
                              f"{len(header)}")
        try:
            values = [float(fields[i]) for i in order]
        except ValueError as err:
            raise SampleError(f"{src}: line {number}: expected numbers, got {line!r}") from err
        if not np.all(np.isfinite(values)):
            raise SampleError(f"{src}: line {number}: not finite: {line!r}")
        rows.append(values)
    if not rows:
        raise SampleError(f"{src}: no pose rows after the header")
    return np.array(rows, dtype=float)
