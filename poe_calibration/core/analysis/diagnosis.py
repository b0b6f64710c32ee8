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
    length beyond DH_FACTOR times the reach, with the nearly parallel axes behind it."""
    chain = Chain.from_model(model)
    reach = chain_scale(chain)
    axes = np.asarray(chain.twists, dtype=float)[:, 3:]
    out = []
    for i, (d, _, a, _) in enumerate(np.asarray(rows, dtype=float)):
        worst = max(abs(d), abs(a))
        if not worst > DH_FACTOR * reach:
            continue
        names = model.joint_names
        pair = ""
        for k in (i - 1, i, i + 1):  # the axes this row's common normal joins
            if 0 <= k < model.n - 1:
                u, v = axes[k], axes[k + 1]
                sin = float(np.linalg.norm(np.cross(u, v)) /
                            max(np.linalg.norm(u) * np.linalg.norm(v), 1e-300))
                if sin < 0.05:
                    pair = (f"; the axes of {names[k]} and {names[k + 1]} are nearly "
                            f"parallel ({np.degrees(np.arcsin(min(sin, 1.0))):.3g} deg apart)")
                    break
        fix = ("write the modified table (--to mdh) or keep the POE model"
               if convention == "dh" else "keep the POE model (MODEL.yaml)")
        out.append(f"{convention.upper()} row {i + 1} ({names[i]}) has a length of "
                   f"{worst:.4g} {model.length_unit}, {worst / reach:.3g} times the robot's "
                   f"size{pair}: the table is exact but numerically useless (a tiny change "
                   f"moves these lengths far); {fix}")
    return out
