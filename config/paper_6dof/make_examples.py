"""Write the example files of the README's Quick start:
config/paper_6dof/samples_example.csv and held_out_example.csv (tool poses), and
reflectors.yaml with reflectors_example.csv (a laser tracker's reflectors).

The true robot is the strict 6-DoF model (strict.yaml), measured at poses drawn
uniformly within the nominal model's joint limits with the nominal model's tracker
noise (0.02 mm per coordinate, 0.0002 rad per rotation-vector component;
``core.planning.simulate``). samples_example.csv: 100 poses, the calibration set of the
paper's simulations; held_out_example.csv: 200 other poses for ``evaluate``. Seeded,
so a rerun writes the same numbers.

reflectors.yaml is the nominal model with three reflectors on the tool (``targets``,
tool frame) and the tracker's position noise alone; reflectors_example.csv holds 120
positions (``marker,x,y,z``, 0.02 mm noise) of the true robot's reflectors, each within
0.3 mm of its nominal place, one a pose in turn, seen by a tracker standing 2.5 m from
the robot's base and turned 30 deg about the vertical (TRACKER: the robot's base frame
in the tracker frame), as a tracker measures in its own frame.

Run: .venv/bin/python config/paper_6dof/make_examples.py
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from poe_calibration.core.measurement.frames import express_in
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import Measurement, Model, Target, random_theta
from poe_calibration.core.planning.simulate import Setup, measure_points, trial_samples
from poe_calibration.core.spatial import se3
from poe_calibration.io.model_yaml import DEFAULT_SIGMA_ORIENTATION, load_model, save_model
from poe_calibration.io.samples_csv import write_points_csv, write_samples_csv

HERE = Path(__file__).resolve().parent
SEED = 2024
FILES = {"samples_example.csv": (100, 0), "held_out_example.csv": (200, 1)}
REFLECTORS = (("T1", (0.0, 60.0, 40.0)), ("T2", (0.0, -60.0, 40.0)), ("T3", (80.0, 0.0, 20.0)))
TURN = np.radians(30.0)  # the tracker's turn about the vertical, and its 2.5 m distance
TRACKER = se3.exp(np.array([0.0, 0, 0, 0, 0, TURN]))
TRACKER[:3, 3] = 2500.0 * np.array([np.cos(np.radians(20.0)), np.sin(np.radians(20.0)), 0])


def reflector_model(nominal: Model) -> Model:
    """The nominal with the three reflectors and the tracker's position noise alone."""
    return replace(nominal, name="paper_6dof_reflectors",
                   targets=tuple(Target(name, np.array(p)) for name, p in REFLECTORS),
                   measurement=Measurement(0.02, DEFAULT_SIGMA_ORIENTATION),
                   extra={"description": "paper_6dof nominal with three reflectors on the "
                                         "tool (targets), measured by a laser tracker"})


def true_reflectors(truth: Model) -> Model:
    """The true robot with its reflectors, each within 0.3 mm of its nominal place, in
    the robot's base frame."""
    rng = np.random.default_rng([SEED, 7])
    return replace(truth, targets=tuple(Target(name, np.array(p) + rng.normal(0, 0.3, 3))
                                        for name, p in REFLECTORS))


def write_reflectors(nominal: Model, truth: Model) -> None:
    """reflectors.yaml and reflectors_example.csv (see the module docstring)."""
    model = reflector_model(nominal)
    save_model(HERE / "reflectors.yaml", model, header="Written by make_examples.py.")
    rng = np.random.default_rng([SEED, 8])
    theta = random_theta(model, 120, rng)
    seen = express_in(true_reflectors(truth), se3.inverse(TRACKER))  # in the tracker frame
    x, markers = measure_points(seen, theta, 0.02, rng)
    write_points_csv(HERE / "reflectors_example.csv", Samples.of_points(
        model.joint_names, theta, x, markers), "mm", [t.name for t in model.targets])
    print(f"wrote {HERE / 'reflectors.yaml'} and reflectors_example.csv: {len(theta)} "
          "reflector positions (mm) in the tracker frame")


def main() -> None:
    nominal, truth = load_model(HERE / "nominal.yaml"), load_model(HERE / "strict.yaml")
    for name, (count, trial) in FILES.items():
        setup = Setup(nominal, truth, calibration_poses=count)
        samples = trial_samples(setup, SEED, trial)
        write_samples_csv(HERE / name, samples, nominal.length_unit)
        print(f"wrote {HERE / name}: {len(samples)} samples ({nominal.length_unit}, rad)")
    write_reflectors(nominal, truth)


if __name__ == "__main__":
    main()
