"""A robot the rest of the suite was not tuned to: a UR5e written from its published DH
table (Universal Robots, "DH parameters for calculations of kinematics and dynamics"),
its true robot a seeded Adjoint perturbation of it, measured as ``core.planning.simulate`` does.

Used by the tests of the refusals and explanations (test_refusals.py, the node's and
the replay's) to make the everyday file mistakes on it.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.dh import model_from_dh
from poe_calibration.core.model.model import Measurement, Model, Target, random_theta
from poe_calibration.core.planning.simulate import measure, measure_points
from poe_calibration.core.spatial import se3
from poe_calibration.io.model_yaml import save_model
from poe_calibration.io.samples_csv import write_points_csv, write_samples_csv

Array = NDArray[np.float64]
PI = np.pi
# (d, theta offset, a, alpha), mm and rad: the published UR5e table
UR5E_DH = [(162.5, 0.0, 0.0, PI / 2), (0.0, 0.0, -425.0, 0.0), (0.0, 0.0, -392.2, 0.0),
           (133.3, 0.0, 0.0, PI / 2), (99.7, 0.0, 0.0, -PI / 2), (99.6, 0.0, 0.0, 0.0)]
SIGMA_P, SIGMA_O = 0.02, 2e-4  # mm, rad: a laser tracker, stated in the model


def nominal(targets: int = 0) -> Model:
    """The UR5e from its DH table, in mm, joint limits ±2π (as UR publishes), the
    tracker's noise stated; ``targets`` reflectors on the flange for target data."""
    model = model_from_dh(UR5E_DH, "dh", length_unit="mm", limits=[(-2 * PI, 2 * PI)] * 6,
                          joint_names=[f"joint_{i + 1}" for i in range(6)], name="ur5e")
    model = replace(model, measurement=Measurement(SIGMA_P, SIGMA_O))
    if targets:
        model = replace(model, targets=tuple(
            Target(f"T{i}", np.array([40.0 * i, -30.0 + 20 * i, 50.0 + 10 * i]))
            for i in range(targets)))
    return model


def truth(model: Model, seed: int = 3, position: float = 0.5,
          orientation: float = 1e-3) -> Model:
    """The 'real' robot: each twist and the tool moved by a small random rigid motion
    (eq. 8: ``position`` mm, ``orientation`` rad per component); targets moved too."""
    rng = np.random.default_rng(seed)
    joints = []
    for j in model.joints:
        eta = np.r_[rng.normal(0, position, 3), rng.normal(0, orientation, 3)]
        joints.append(replace(j, twist=se3.adjoint(se3.exp(eta)) @ j.twist))
    eta = np.r_[rng.normal(0, position, 3), rng.normal(0, orientation, 3)]
    targets = tuple(replace(t, position=np.asarray(t.position) + rng.normal(0, position, 3))
                    for t in model.targets)
    return replace(model, joints=tuple(joints), tool=se3.exp(eta) @ model.tool,
                   targets=targets)


def poses(model: Model, true: Model, m: int, seed: int) -> Samples:
    """``m`` noisy full-pose samples of ``true`` at random joints within the limits
    (limits ±π used for the draw, where UR arms mostly work)."""
    rng = np.random.default_rng(seed)
    theta = random_theta(replace(model, joints=tuple(
        replace(j, limits=(-PI, PI)) for j in model.joints)), m, rng)
    return Samples(model.joint_names, theta, measure(true, theta, SIGMA_P, SIGMA_O, rng))


def points(model: Model, true: Model, m: int, seed: int) -> Samples:
    """``m`` noisy target positions of ``true``, one target a pose in turn."""
    rng = np.random.default_rng(seed)
    theta = random_theta(model, m, rng)
    x, markers = measure_points(true, theta, SIGMA_P, rng)
    return Samples.of_points(model.joint_names, theta, x, markers)


def swap_quaternion_columns(path: Path) -> None:
    """Rewrite a samples CSV as a w,x,y,z exporter would under the x,y,z,w header: the
    values of qx,qy,qz,qw become w,x,y,z (header, comments, other columns untouched)."""
    lines = path.read_text().splitlines()
    out, columns = [], None
    for line in lines:
        if line.startswith("#") or not line.strip():
            out.append(line)
            continue
        fields = line.split(",")
        if columns is None:
            columns = [fields.index(c) for c in ("qx", "qy", "qz", "qw")]
            out.append(line)
            continue
        q = [fields[c] for c in columns]
        for c, value in zip(columns, [q[3], q[0], q[1], q[2]], strict=True):
            fields[c] = value
        out.append(",".join(fields))
    path.write_text("\n".join(out) + "\n")


def write_files(folder: Path, model: Model, samples: Samples, name: str) -> tuple[Path, Path]:
    """MODEL.yaml and SAMPLES.csv of ``model`` and ``samples`` in ``folder``."""
    model_path, csv = folder / f"{name}.yaml", folder / f"{name}.csv"
    save_model(model_path, model)
    if samples.position_only:
        write_points_csv(csv, samples, model.length_unit, [t.name for t in model.targets])
    else:
        write_samples_csv(csv, samples, model.length_unit)
    return model_path, csv
