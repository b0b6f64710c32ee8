"""`poe-calibrate convert IN OUT`: models between MODEL.yaml, URDF and DH/MDH tables.

The input and output kinds come from the file names (`.urdf`, `.yaml` of a model or a
DH table); reading a URDF needs `--base-link` and `--tip-link`. A URDF is written either
by rewriting the original URDF given as `--template` (its joint origins and axes; base
and tip link named), or, without one, generated from the model: a link per joint, a
joint per twist, the tool as the tip link (`--base-link`, `--tip-link`, default
base_link and tool0). Writing DH is
exact when the model keeps the joint relations a DH chain assumes (e.g. after a
constrained calibration); the FK of the written file is checked against the model.
``--to joint-origins`` writes the joints of that same URDF (template or generated) as a
YAML of origins (xyz, rpy) and axes that a xacro can load; ``--to ur`` the kinematics
file ur_description reads (:mod:`.io.robot_kinematics`).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from poe_calibration.cli.main import COMMANDS
from poe_calibration.core.model.dh import model_to_dh
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, random_theta
from poe_calibration.errors import ConfigError, ModelError
from poe_calibration.io.atomic import write_atomic
from poe_calibration.io.dh import dh_from_dict, save_dh
from poe_calibration.io.model_yaml import model_from_dict, save_model
from poe_calibration.io.urdf import (
    missing_rate_limits,
    model_from_urdf,
    model_to_urdf,
    urdf_forward,
    urdf_from_model,
)

FK_TOLERANCE_M = 1e-9


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("convert", help=COMMANDS["convert"],
                       description=__doc__.splitlines()[0])
    p.add_argument("input", help="MODEL.yaml / RESULT.yaml, a URDF, or a DH.yaml")
    p.add_argument("output", help="MODEL.yaml, .urdf, or a DH.yaml (with --to dh|mdh)")
    p.add_argument("--to", choices=("model", "urdf", "dh", "mdh", "joint-origins", "ur"),
                   help="output kind (default: from the output's suffix; .yaml = model)")
    p.add_argument("--base-link", help="URDF: the chain's base link (required to read a URDF "
                                       "or rewrite a template; generated URDF: base_link)")
    p.add_argument("--tip-link", help="URDF: the chain's tip (tool) link (required to read a "
                                      "URDF or rewrite a template; generated URDF: tool0)")
    p.add_argument("--template", help="writing a URDF: the URDF to rewrite (default: generate "
                                      "one from the model)")
    p.add_argument("--length-unit", choices=("m", "mm"), default=None,
                   help="reading a URDF: the model's length unit (default m)")
    p.set_defaults(run=run)


def _read(path: Path, args: argparse.Namespace) -> Model:
    if path.suffix == ".urdf":
        if not (args.base_link and args.tip_link):
            raise ConfigError("reading a URDF needs --base-link and --tip-link", source=str(path))
        return model_from_urdf(path, args.base_link, args.tip_link,
                               length_unit=args.length_unit or "m", source=str(path))
    try:
        raw = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ModelError(f"cannot read: {exc.strerror}", source=str(path)) from exc
    if isinstance(raw, dict) and "convention" in raw:  # a DH.yaml (io.dh)
        return dh_from_dict(raw, str(path)).to_model()
    return model_from_dict(raw, str(path))


def _check(model: Model, fk, what: str) -> None:
    theta = random_theta(model, 200, np.random.default_rng(0))
    diff = np.abs(fk(theta) - Chain.from_model(model).forward(theta))
    err = float(diff[:, :3, 3].max()) * model.metres_per_unit
    if err > FK_TOLERANCE_M or float(diff[:, :3, :3].max()) > 1e-9:
        raise ModelError(f"the written {what} reproduces the model only to {err:.3g} m; "
                         "the model breaks a relation the format assumes")


def run(args: argparse.Namespace) -> int:
    src, out = Path(args.input), Path(args.output)
    model = _read(src, args)
    kind = args.to or ("urdf" if out.suffix == ".urdf" else "model")
    beside = None
    if kind != "model" and model.compliance is not None:
        beside = _write_compliance(model, out)
        model = replace(model, compliance=None)
    if kind == "model":
        save_model(out, model, header=f"Converted from {src}.")
    elif kind == "ur":  # ur_description's kinematics_params_file (io.robot_kinematics)
        from poe_calibration.io.robot_kinematics import save_ur_kinematics

        save_ur_kinematics(out, model)
    elif kind in ("urdf", "joint-origins"):
        if args.template:
            if not (args.base_link and args.tip_link):
                raise ConfigError("rewriting a --template URDF needs --base-link and "
                                  "--tip-link (the chain's links in the template)")
            base, tip = args.base_link, args.tip_link
            text = model_to_urdf(model, Path(args.template), base, tip)
        else:
            base, tip = args.base_link or "base_link", args.tip_link or "tool0"
            text = urdf_from_model(model, base, tip)
            missing = missing_rate_limits(model)
            if missing:
                from poe_calibration.cli.common import report_warnings

                report_warnings([
                    f"the model knows no velocity/effort limits of {', '.join(missing)} "
                    "(joint_limits in MODEL.yaml, kept from a URDF it was read from): the "
                    "URDF says 0 for them; give --template with the robot's URDF, or add "
                    "joint_limits: {JOINT: {velocity: V, effort: E}} (SI) to the model"],
                    "convert")
        if kind == "urdf":
            write_atomic(out, text)
        scale = model.metres_per_unit
        prismatic = np.array([j.type == "prismatic" for j in model.joints])
        _check(model, lambda th: _in_model_units(urdf_forward(
            text, base, tip, np.where(prismatic, th * scale, th)), scale), "URDF")
        if kind == "joint-origins":  # the same URDF's joints (io.robot_kinematics)
            from poe_calibration.io.robot_kinematics import save_joint_origins

            save_joint_origins(out, model, text, base, tip)
    else:
        from poe_calibration.cli.common import report_warnings
        from poe_calibration.core.analysis.diagnosis import dh_warnings

        table = model_to_dh(model, kind)
        _check(model, table.forward, f"{kind.upper()} table")
        save_dh(out, table)
        report_warnings(dh_warnings(model, table.rows, kind), "convert")
    print(f"wrote {out} ({kind}, {model.n} joints, lengths in "
          f"{'m' if kind in ('urdf', 'joint-origins', 'ur') else model.length_unit})")
    if beside is not None:
        print(f"note: {kind.upper()} cannot express joint compliance: {out} holds the "
              f"geometric part, the compliance term is in {beside}")
    return 0


def _write_compliance(model: Model, out: Path) -> Path:
    """The model's compliance section beside a URDF or DH file that cannot hold it:
    OUT.compliance.yaml, with the joint names and units it refers to."""
    import yaml

    from poe_calibration.io.compliance_yaml import compliance_to_dict

    path = out.with_name(out.stem + ".compliance.yaml")
    body = {"model": model.name, "joints": list(model.joint_names),
            "units": {"length": model.length_unit, "angle": "rad"},
            "compliance": compliance_to_dict(model)}
    write_atomic(path, f"# Joint compliance under gravity of {model.name}, beside {out.name}, "
                    f"which holds the geometric part.\n# Lengths in {model.length_unit}; "
                    "format: poe_calibration/io/compliance_yaml.py.\n"
                    + yaml.safe_dump(body, sort_keys=False, default_flow_style=None, width=100))
    return path


def _in_model_units(g: np.ndarray, metres_per_unit: float) -> np.ndarray:
    g = g.copy()
    g[:, :3, 3] /= metres_per_unit
    return g
