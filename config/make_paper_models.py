"""Write the paper's robots as model files: config/paper_6dof/*.yaml, config/paper_scara/*.yaml.

Source: Li, Wu, Li, "Identifiability and Improvement of Adjoint Error Approach for Serial
Robot Calibration", Table I (6-DoF robot, constraints of III.E) and Table II (SCARA with
reduction ratios and the screw pitch of joint 4, constraints of IV.C). Lengths in mm.

How the tables become models:
- Axes are normalised and the round-off pitch of revolute twists (v·ω ≠ 0 from the
  4-decimal rounding) is removed (the loader does both, within 1e-4).
- nominal and relax are the table rows as printed. The relax SCARA row has no ratios:
  it uses the strict ratios, as the paper perturbs only the geometry.
- strict rows break their own relations slightly through rounding (e.g. joints 1 and 2
  of the 6-DoF robot are 0.001° from perpendicular). The strict model is the table row
  moved onto the relations by `core.model.constraints.project`: the minimum-norm rigid
  motion of each axis (rotations about a point of the axis, translations weighted by
  the robot's reach) that satisfies every relation to machine precision. The tool and
  ratios are kept. The largest change is printed when this script runs.
- SCARA joint 4 is the screw of a ball-screw spline: type helical with its table twist
  (pitch v·ω, nominal 16 mm / 2π), screw_axis joint_3 (eq. 46).

Run: .venv/bin/python config/make_paper_models.py
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from poe_calibration.core.model.constraints import Relations, project, violation
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model
from poe_calibration.io.model_yaml import model_from_dict, save_model

HERE = Path(__file__).parent

SIX_DOF = {
    "nominal": [(0, 0, 0, 0, 0, 1), (-450, 0, 150, 0, 1, 0), (-1020, 0, 150, 0, 1, 0),
                (0, 1170, 0, 1, 0, 0), (-1170, 0, 800, 0, 1, 0), (0, 1170, 0, 1, 0, 0),
                (850, 0, 1170, 0, 0, 0)],
    "strict": [(0, 0, 0, -0.0069, 0.0110, 0.9999),
               (-456.2702, 7.1714, 153.1302, 0.0120, 0.9998, -0.0109),
               (-1027.0507, 14.7527, 217.8679, 0.0120, 0.9998, -0.0109),
               (15.5054, 1203.4094, -7.6911, 0.9832, -0.0138, -0.1819),
               (-1057.6017, -44.4919, 873.1381, 0.0301, 0.9957, 0.0872),
               (21.0239, 1161.2066, -12.4274, 0.9922, -0.0193, -0.1228),
               (932.9693, 3.1212, 1067.1911, 0, 0, 0)],
    "relax": [(0, 0, 0, -0.0069, 0.0110, 0.9999),
              (-456.2685, 7.1912, 153.1345, 0.0121, 0.9999, -0.0110),
              (-1027.06126, 14.7820, 217.8160, 0.0121, 0.9999, -0.0110),
              (15.4571, 1203.4096, -7.7516, 0.9832, -0.0138, -0.1819),
              (-1057.5397, -44.5567, 873.2099, 0.0301, 0.9957, 0.0873),
              (20.9662, 1161.2069, -12.4967, 0.9922, -0.0192, -0.1228),
              (932.9693, 3.1212, 1067.1911, 0, 0, 0)],
}
SIX_DOF_LIMITS = [(-np.pi, np.pi), (-1.2, 1.2), (-1.2, 1.2), (-np.pi, np.pi), (-2.0, 2.0),
                  (-np.pi, np.pi)]
SIX_DOF_CONSTRAINTS = [("perpendicular", [1, 2]), ("parallel", [2, 3]),
                       ("perpendicular", [3, 4]), ("perpendicular", [4, 5]),
                       ("perpendicular", [5, 6]), ("intersecting", [4, 5, 6])]

SCARA = {
    "nominal": [(0, 0, 0, 0, 0, 1), (0, -225, 0, 0, 0, 1), (0, 0, 1, 0, 0, 0),
                (0, -350, 16 / (2 * np.pi), 0, 0, 1), (350, 0, 217, 0, 0, 0)],
    "strict": [(0, 0, 0, -0.0459, -0.0576, 0.9973),
               (16.1511, -225.8596, -12.2966, -0.0459, -0.0576, 0.9973),
               (-0.0459, -0.0576, 0.9973, 0, 0, 0),
               (38.9140, -343.9504, -15.4992, -0.0459, -0.0576, 0.9973),
               (337.2009, 27.3724, 237.0478, 0, 0, 0)],
    "relax": [(0, 0, 0, -0.0456, -0.0576, 0.9973),
              (16.1687, -225.8598, -12.2701, -0.0459, -0.0575, 0.9973),
              (-0.0458, -0.0576, 0.9973, 0, 0, 0),
              (38.9016, -343.9506, -15.5249, -0.0458, -0.0576, 0.9973),
              (337.2009, 27.3724, 237.0478, 0, 0, 0)],
}
SCARA_RATIOS = {"nominal": (1 / 80, 1 / 50, 5 / 6, 1 / 11.4),
                "strict": (1 / 80.2, 1 / 49.9, 0.85, 1 / 11.27),
                "relax": (1 / 80.2, 1 / 49.9, 0.85, 1 / 11.27)}
# θ is the motor-side coordinate (rad); joint 3's motion r₃θ₃ is in mm.
SCARA_LIMITS = [(-208.0, 208.0), (-125.0, 125.0), (-180.0, 0.0), (-35.8, 35.8)]
SCARA_TYPES = ["revolute", "revolute", "prismatic", "helical"]
SCARA_CONSTRAINTS = [("parallel", [1, 2, 4, 3])]
MEASUREMENT = {"sigma_position": 0.02, "sigma_orientation": 0.0002}


def _raw(name: str, rows: list, types: list[str], limits: list, constraints: list,
         ratios: tuple | None = None) -> dict:
    joints = []
    for i, (row, jtype, lim) in enumerate(zip(rows[:-1], types, limits, strict=True)):
        joint = {"name": f"joint_{i + 1}", "type": jtype, "twist": [float(x) for x in row],
                 "limits": [float(lim[0]), float(lim[1])]}
        if ratios is not None:
            joint["ratio"] = float(ratios[i])
        if jtype == "helical":
            joint["screw_axis"] = "joint_3"
        joints.append(joint)
    raw = {"name": name, "units": {"length": "mm"}, "joints": joints,
           "tool": {"twist": [float(x) for x in rows[-1]]},
           "constraints": [{"type": kind, "joints": [f"joint_{j}" for j in js]}
                           for kind, js in constraints],
           "measurement": MEASUREMENT}
    if ratios is not None:
        raw["calibrate"] = {"ratios": "all"}
    return raw


def _exact(model: Model) -> Model:
    """The strict model moved onto its relations (see the module docstring)."""
    chain = Chain.from_model(model)
    rel = Relations.from_model(model)
    moved = project(chain, rel)
    change = np.abs(moved.twists - chain.twists).max()
    print(f"{model.name}: relations {violation(chain, rel):.2e} -> {violation(moved, rel):.2e}, "
          f"largest twist change {change:.2e}")
    return model.with_chain(moved)


def main() -> None:
    robots = [("paper_6dof", SIX_DOF, ["revolute"] * 6, SIX_DOF_LIMITS, SIX_DOF_CONSTRAINTS,
               None), ("paper_scara", SCARA, SCARA_TYPES, SCARA_LIMITS, SCARA_CONSTRAINTS,
                       SCARA_RATIOS)]
    for folder, table, types, limits, constraints, ratios in robots:
        (HERE / folder).mkdir(exist_ok=True)
        for variant, rows in table.items():
            name = f"{folder}_{variant}"
            model = model_from_dict(_raw(name, rows, types, limits, constraints,
                                         ratios[variant] if ratios else None), name)
            header = f"{folder} {variant}: generated by config/make_paper_models.py; see there."
            if variant == "strict":
                model = _exact(model)
                header += "\nStrict: the table row moved onto its relations exactly."
            model = replace(model, extra={"description": f"{folder} {variant} (paper table)"})
            save_model(HERE / folder / f"{variant}.yaml", model, header=header)
            if variant == "strict" and folder == "paper_6dof":
                _save_compliant(model, HERE / folder)


# Joint compliance of a plausible industrial arm of this size: unit weights at the wrist
# centre and the elbow sag joints 2 and 3 by 0.15-0.25 mrad a metre of lever (about
# 0.2 mm at the tool), the size real laser-tracker data show.
COMPLIANCE = (2e-4, 1.5e-4, 1e-4)  # rad/m: joint_2<-wrist, joint_3<-wrist, joint_2<-elbow


def _save_compliant(strict: Model, folder: Path) -> None:
    """compliant.yaml: the strict geometry with gravity compliance (``core.model.compliance``,
    unit point masses placed from the nominal geometry), a truth for `simulate`."""
    from poe_calibration.core.model.compliance import from_geometry
    from poe_calibration.io.model_yaml import load_model

    nominal = load_model(folder / "nominal.yaml")
    term = from_geometry(nominal).with_coefficients(np.array(COMPLIANCE))
    model = replace(strict, name="paper_6dof_compliant", compliance=term,
                    extra={"description": "paper_6dof strict geometry with joint compliance"})
    save_model(folder / "compliant.yaml", model, header=(
        "paper_6dof compliant: generated by config/make_paper_models.py; see there.\n"
        "The strict model with gravity compliance on joints 2 and 3."))


if __name__ == "__main__":
    main()
