"""What an export should tell its user: a DH/MDH table of a model that is numerically
useless (consecutive axes nearly parallel put the common normal, DH d and a, far beyond
the robot's reach, where a tiny change of the axes moves it by metres: the reason the
paper keeps POE). The warnings about a fit are ``core.choice.diagnosis``'s.
"""

from __future__ import annotations

import numpy as np

from poe_calibration.core.model.constraints import chain_scale
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model

DH_FACTOR = 10.0  # a DH length this many times the robot's reach is explained


def dh_warnings(model: Model, rows: np.ndarray, convention: str) -> list[str]:
    """Warnings about a DH/MDH table ``rows`` (n, 4: d, θ, a, α) of ``model``: a
    length beyond DH_FACTOR times the reach, with the nearly parallel axes behind it
    (a prismatic joint's axis is its direction v) and what helps: both conventions put
    the common normal of nearly parallel axes far away, so the advice is a fit that
    keeps them parallel, or a format without common normals."""
    from poe_calibration.core.spatial import se3

    chain = Chain.from_model(model)
    reach = chain_scale(chain)
    axes, _ = se3.twist_axis(np.asarray(chain.twists, dtype=float),
                             [j.type == "prismatic" for j in model.joints])
    out = []
    for i, (d, _, a, _) in enumerate(np.asarray(rows, dtype=float)):
        worst = max(abs(d), abs(a))
        if not worst > DH_FACTOR * reach:
            continue
        names = model.joint_names
        pair = ""
        for k in (i - 1, i, i + 1):  # the axes this row's common normal joins
            if 0 <= k < model.n - 1:
                cos = abs(float(axes[k] @ axes[k + 1]))
                sin = float(np.linalg.norm(np.cross(axes[k], axes[k + 1])))
                if sin < 0.05 and cos > 0.5:
                    pair = (f"; the axes of {names[k]} and {names[k + 1]} are nearly "
                            f"parallel ({np.degrees(np.arctan2(sin, cos)):.3g} deg apart)")
                    break
        out.append(f"{convention.upper()} row {i + 1} ({names[i]}) has a length of "
                   f"{worst:.4g} {model.length_unit}, {worst / reach:.3g} times the robot's "
                   f"size{pair}: the table is exact but numerically useless (a tiny change "
                   f"moves these lengths far), and the other convention (dh or mdh) puts "
                   f"the same common normal as far away; calibrate with --method "
                   f"constrained and the axes' relation declared (parallel: then they stay "
                   f"exactly parallel and the table is short), or write a URDF or keep the "
                   f"POE model (MODEL.yaml), which have no common normals")
    return out
