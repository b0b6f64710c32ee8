"""Relations the nominal model already satisfies: offered, never assumed.

A nominal model made from a drawing, a DH table or a URDF usually has exact joint
relations (section III) that its user has not declared. Only relations that no joint
offset can break are offered: between *consecutive* joints, the angle of two axes and
whether they meet do not change as the proximal joint turns, so

- perpendicular: consecutive joints whose axis directions are orthogonal (eq. 28);
- parallel: maximal runs of consecutive joints with parallel directions (a prismatic
  joint's direction included, eqs. 24, 26);
- intersecting: runs of two or more consecutive revolute axes through one common point
  (eq. 30), parallel runs excepted; a run whose pairs all meet, but not at one point,
  is split into the longest such groups, each starting at the last joint of the one
  before (a 7-axis arm's 1-2-3, 3-4-5 and 5-6-7 at its shoulder, elbow and wrist).

Axes 4 and 6 of a 6-axis wrist are parallel at the zero configuration only because
joint 5 reads zero there: such relations are not offered.
"""

from __future__ import annotations

import numpy as np

from poe_calibration.core.model.constraints import axis_misses, common_point
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Constraint, Model
from poe_calibration.core.spatial import se3

ANGLE = 1e-6  # rad: a relation the nominal satisfies to this is exact (round-off)
DISTANCE = 1e-6  # of the model's reach: intersecting axes miss by no more


def _reach(chain: Chain) -> float:
    return float(max(np.linalg.norm(chain.tool[:3, 3]), np.abs(chain.twists[:, :3]).max(),
                     1e-12))


def _directions(chain: Chain) -> np.ndarray:
    return se3.twist_axis(chain.twists, chain.prismatic)[0]


def _runs(flags: list[bool]) -> list[tuple[int, int]]:
    """(start, end) of each maximal run of consecutive True pairs (i, i+1)."""
    out, start = [], None
    for i, flag in enumerate([*flags, False]):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            out.append((start, i))
            start = None
    return out


def _meets(chain: Chain, members: tuple[int, ...], tol: float) -> bool:
    if any(chain.prismatic[list(members)]):
        return False
    return float(axis_misses(chain, members, common_point(chain, members)).max()) <= tol


def detect_relations(model: Model) -> tuple[Constraint, ...]:
    """The relations between consecutive joints that the nominal model satisfies to
    round-off (module doc), in the order perpendicular, parallel, intersecting."""
    chain = Chain.from_model(model)
    d = _directions(chain)
    names = model.joint_names
    tol = DISTANCE * _reach(chain)
    pairs = range(model.n - 1)
    parallel = [float(np.linalg.norm(np.cross(d[i], d[i + 1]))) <= ANGLE for i in pairs]
    perpendicular = [abs(float(d[i] @ d[i + 1])) <= ANGLE for i in pairs]
    out = [Constraint("perpendicular", (names[i], names[i + 1]))
           for i in pairs if perpendicular[i]]
    out += [Constraint("parallel", tuple(names[start:end + 1]))
            for start, end in _runs(parallel)]
    meets = [not parallel[i] and _meets(chain, (i, i + 1), tol) for i in pairs]
    for start, end in _runs(meets):
        first = start
        while first < end:  # each pair meets: the longest groups through one point each
            members = tuple(range(first, end + 1))
            while len(members) > 2 and not _meets(chain, members, tol):
                members = members[:-1]
            out.append(Constraint("intersecting", tuple(names[k] for k in members)))
            first = members[-1]  # the next group may share its last joint (iiwa 3-4-5-6-7)
    return tuple(out)


def undeclared(model: Model) -> tuple[Constraint, ...]:
    """The detected relations that the model does not declare (as the same kind over
    the same joints, or within a declared group of its kind)."""
    declared = [(c.kind, set(c.joints)) for c in model.constraints]
    return tuple(c for c in detect_relations(model)
                 if not any(kind == c.kind and set(c.joints) <= group
                            for kind, group in declared))
