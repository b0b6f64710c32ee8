"""Write the example sample files of the README's Quick start:
config/paper_6dof/samples_example.csv and held_out_example.csv.

The true robot is the strict 6-DoF model (strict.yaml), measured at poses drawn
uniformly within the nominal model's joint limits with the nominal model's tracker
noise (0.02 mm per coordinate, 0.0002 rad per rotation-vector component;
``core.planning.simulate``). samples_example.csv: 100 poses, the calibration set of the
paper's simulations; held_out_example.csv: 200 other poses for ``evaluate``. Seeded,
so a rerun writes the same numbers.

Run: .venv/bin/python config/paper_6dof/make_examples.py
"""

from __future__ import annotations

from pathlib import Path

from poe_calibration.core.planning.simulate import Setup, trial_samples
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import write_samples_csv

HERE = Path(__file__).resolve().parent
SEED = 2024
FILES = {"samples_example.csv": (100, 0), "held_out_example.csv": (200, 1)}


def main() -> None:
    nominal, truth = load_model(HERE / "nominal.yaml"), load_model(HERE / "strict.yaml")
    for name, (count, trial) in FILES.items():
        setup = Setup(nominal, truth, calibration_poses=count)
        samples = trial_samples(setup, SEED, trial)
        write_samples_csv(HERE / name, samples, nominal.length_unit)
        print(f"wrote {HERE / name}: {len(samples)} samples ({nominal.length_unit}, rad)")


if __name__ == "__main__":
    main()
