"""URDF ↔ POE model: read a chain of a URDF as a Model, write a calibrated Model back.

Reading (:func:`model_from_urdf`). The chain from ``base_link`` to ``tip_link`` is the
product of each joint's fixed ``<origin>`` and its motion about/along ``<axis>`` (in the
joint frame). With Nₖ the zero-configuration frame of moving joint k in the base_link
frame (fixed joints folded in), its twist is ξₖ = Ad_{Nₖ} [0; a] (revolute) or
Ad_{Nₖ} [a; 0] (prismatic), and the tool is the tip link frame at zero, exp(Γ̂) of
eq. (1). So g(θ) = exp(ξ̂₁θ₁)⋯exp(ξ̂ₙθₙ) exp(Γ̂) equals the URDF's forward kinematics.

Writing (:func:`model_to_urdf`). A POE model has no joint offsets (eq. 7 moves them into
the Adjoint errors), so the URDF's zero is kept and only joint frames move: each moving
joint's new frame Fₖ keeps the nominal orientation, its origin is the point of the
calibrated axis closest to the nominal origin (a prismatic joint keeps its nominal
origin), and its ``<axis>`` is the calibrated direction in that frame. Each
``<origin>`` becomes (Fₖ₋₁ Pₖ)⁻¹ Fₖ, Pₖ being the fixed joints in between (kept as they
are). The tool goes into the first fixed joint after the last moving joint; if there is
none, the tip frame must lie on the last axis. Only ``<origin>`` and ``<axis>`` of the
chain's joints change (never ``<calibration>``); comments and everything else stay.

Without a URDF to rewrite (:func:`urdf_from_model`), a minimal one is generated: a link
per joint, a joint per twist (named as the model's joints, limits from the model), the
tool as a fixed joint to the tip link; it is then written as above.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.model.compliance import PointMass
from poe_calibration.core.model.model import LENGTH_UNITS, Joint, JointType, Model
from poe_calibration.core.spatial import se3
from poe_calibration.errors import ModelError

Array = NDArray[np.float64]
MOVING: dict[str, JointType] = {"revolute": "revolute", "continuous": "revolute",
                                "prismatic": "prismatic"}
UNSUPPORTED = ("floating", "planar")
ON_AXIS_TOLERANCE = 1e-9  # m: a tip frame this close to the last axis may be its joint frame


@dataclass(frozen=True)
class _ChainJoint:
    """One URDF joint of the base→tip chain."""

    element: ET.Element
    name: str
    type: str  # URDF type
    origin: Array  # (4, 4) parent link → joint frame, metres
    axis: Array  # (3,) unit, in the joint frame


def _parse(text_or_path: str | Path, source: str | None) -> tuple[ET.Element, str, str]:
    """Root element, source name and the text before the root (XML declaration)."""
    if isinstance(text_or_path, Path) or "<" not in str(text_or_path):
        path = Path(text_or_path)
        src = source or str(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ModelError(f"cannot read the URDF: {exc.strerror}", source=src) from exc
    else:
        text, src = str(text_or_path), source or "<urdf>"
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    try:
        root = ET.fromstring(text, parser=parser)
    except ET.ParseError as exc:
        raise ModelError(f"not valid XML: {exc}", source=src) from exc
    if root.tag != "robot":
        raise ModelError(f"expected a <robot> root element, got <{root.tag}>", source=src)
    start = text.find("<robot")
    prolog = text[:start] if text.lstrip().startswith("<?xml") else ""
    return root, src, prolog


def _floats(raw: str | None, size: int, default: tuple[float, ...], where: str,
            src: str) -> Array:
    if raw is None:
        return np.array(default, dtype=float)
    parts = raw.split()
    try:
        out = np.array([float(x) for x in parts])
    except ValueError as err:
        raise ModelError(f"{where}: expected {size} numbers, got {raw!r}", source=src) from err
    if out.shape != (size,) or not np.all(np.isfinite(out)):
        raise ModelError(f"{where}: expected {size} finite numbers, got {raw!r}", source=src)
    return out


def _pose(xyz: Array, rpy: Array) -> Array:
    """URDF origin: translation xyz, fixed-axis roll-pitch-yaw R = Rz(y) Ry(p) Rx(r)."""
    return se3.pose_rpy(xyz, rpy)


def _origin(joint: ET.Element, name: str, src: str) -> Array:
    el = joint.find("origin")
    if el is None:
        return np.eye(4)
    xyz = _floats(el.get("xyz"), 3, (0, 0, 0), f"joint {name!r} <origin xyz>", src)
    rpy = _floats(el.get("rpy"), 3, (0, 0, 0), f"joint {name!r} <origin rpy>", src)
    return _pose(xyz, rpy)


def _chain(root: ET.Element, base_link: str, tip_link: str, src: str) -> list[_ChainJoint]:
    """The joints from base_link to tip_link, in order, validated."""
    links = {el.get("name") for el in root.findall("link")}
    for role, wanted in (("base_link", base_link), ("tip_link", tip_link)):
        if wanted not in links:
            raise ModelError(f"{role} {wanted!r} is not a <link> of the URDF (links: "
                             f"{', '.join(sorted(str(x) for x in links))})", source=src)
    parent_joint: dict[str, ET.Element] = {}
    for el in root.findall("joint"):
        child = el.find("child")
        child_link = child.get("link") if child is not None else None
        if child_link is not None:
            parent_joint[child_link] = el
    path: list[ET.Element] = []
    link: str | None = tip_link
    while link != base_link:
        found = parent_joint.get(link) if link is not None else None
        if found is None or len(path) > len(parent_joint):
            raise ModelError(f"broken chain: no joint path from base_link {base_link!r} to "
                             f"tip_link {tip_link!r} (link {link!r} has no parent joint on the "
                             f"way up from the tip)", source=src)
        el = found
        path.append(el)
        parent = el.find("parent")
        link = parent.get("link") if parent is not None else None
        if link is None:
            raise ModelError(f"joint {el.get('name')!r} has no <parent link=...>", source=src)
    out = []
    for el in reversed(path):
        name = el.get("name") or "<unnamed>"
        jtype = el.get("type")
        if jtype in UNSUPPORTED:
            raise ModelError(f"joint {name!r}: type {jtype!r} is not supported; expected "
                             f"revolute, continuous, prismatic or fixed", source=src)
        if jtype not in (*MOVING, "fixed"):
            raise ModelError(f"joint {name!r}: unknown type {jtype!r}; expected revolute, "
                             f"continuous, prismatic or fixed", source=src)
        if el.find("mimic") is not None:
            raise ModelError(f"joint {name!r} is a <mimic> joint: a mimic joint is not an "
                             f"independent coordinate of a serial chain; not supported",
                             source=src)
        axis_el = el.find("axis")
        axis = _floats(axis_el.get("xyz") if axis_el is not None else None,
                       3, (1, 0, 0), f"joint {name!r} <axis xyz>", src)
        norm = float(np.linalg.norm(axis))
        if jtype != "fixed" and norm < 1e-12:
            raise ModelError(f"joint {name!r} <axis xyz>: expected a non-zero vector",
                             source=src)
        out.append(_ChainJoint(el, name, jtype, _origin(el, name, src),
                               axis / norm if norm > 0 else axis))
    if not any(j.type in MOVING for j in out):
        raise ModelError(f"the chain from {base_link!r} to {tip_link!r} has no moving joint",
                         source=src)
    return out


def _limits(el: ET.Element, jtype: str, scale: float, name: str,
            src: str) -> tuple[float, float] | None:
    if jtype == "continuous":
        return None
    lim = el.find("limit")
    if lim is None:
        return None
    lo = _floats(lim.get("lower"), 1, (0.0,), f"joint {name!r} <limit lower>", src)[0]
    hi = _floats(lim.get("upper"), 1, (0.0,), f"joint {name!r} <limit upper>", src)[0]
    if lo == hi == 0.0 or not lo < hi:
        return None
    return (lo * scale, hi * scale) if jtype == "prismatic" else (lo, hi)


def model_from_urdf(text_or_path: str | Path, base_link: str, tip_link: str, *,
                    length_unit: str = "m", source: str | None = None,
                    name: str | None = None) -> Model:
    """The POE model of the URDF chain base_link → tip_link (eq. 1).

    ``text_or_path`` is URDF text (anything containing ``<``) or a file path. Twists are
    in the base_link frame, lengths in ``length_unit`` (URDF is in metres); joint limits
    become ``Joint.limits``; the tool is the tip link frame at zero. Fixed joints are
    folded into the next moving joint's frame (or the tool). ``source`` names the input
    in errors. ModelError for missing links, a broken chain, floating/planar/mimic joints.
    """
    if length_unit not in LENGTH_UNITS:
        raise ModelError(f"length_unit: expected one of {', '.join(LENGTH_UNITS)}, got "
                         f"{length_unit!r}", source=source)
    root, src, _ = _parse(text_or_path, source)
    scale = 1.0 / LENGTH_UNITS[length_unit]
    frame = np.eye(4)
    joints: list[Joint] = []
    masses: list[PointMass] = []
    links = {el.get("name"): el for el in root.findall("link")}
    for cj in _chain(root, base_link, tip_link, src):
        frame = frame @ cj.origin
        if joints or cj.type != "fixed":  # the child link moves with the joints so far
            mass = _inertial(links.get(_child(cj)), frame, scale, len(joints) - (
                cj.type == "fixed"), src)
            if mass is not None:
                masses.append(mass)
        if cj.type == "fixed":
            continue
        rot, pos = frame[:3, :3], frame[:3, 3] * scale
        axis = rot @ cj.axis
        if MOVING[cj.type] == "revolute":
            twist = np.r_[np.cross(pos, axis), axis]  # v = −ω × q
        else:
            twist = np.r_[axis, 0.0, 0.0, 0.0]
        joints.append(Joint(name=cj.name, type=MOVING[cj.type], twist=twist,
                            limits=_limits(cj.element, cj.type, scale, cj.name, src)))
    tool = frame.copy()
    tool[:3, 3] *= scale
    extra: dict[str, object] = {"description": f"from URDF {src}: {base_link} -> {tip_link}"}
    rates = _rate_limits(_chain(root, base_link, tip_link, src))
    if rates:
        extra["joint_limits"] = rates
    model = Model(name=name or root.get("name") or "urdf", joints=tuple(joints), tool=tool,
                  length_unit=length_unit, extra=extra)
    if not masses:
        return model
    from dataclasses import replace

    from poe_calibration.core.model.compliance import from_masses

    return replace(model, compliance=from_masses(model, masses))


def _child(cj: _ChainJoint) -> str | None:
    child = cj.element.find("child")
    return None if child is None else child.get("link")


def _inertial(link: ET.Element | None, frame: Array, scale: float, joint: int,
              src: str) -> PointMass | None:
    """The link's ``<inertial>`` mass (kg) and centre of mass at the zero configuration
    (base frame, model unit), moved by joints 0…``joint``; None without one."""
    el = None if link is None else link.find("inertial")
    if el is None or joint < 0:
        return None
    name = str(link.get("name")) if link is not None else "?"
    mass_el = el.find("mass")
    mass = _floats(None if mass_el is None else mass_el.get("value"), 1, (0.0,),
                   f"link {name!r} <inertial><mass value>", src)[0]
    if mass <= 0:
        return None
    origin = el.find("origin")
    xyz = _floats(None if origin is None else origin.get("xyz"), 3, (0, 0, 0),
                  f"link {name!r} <inertial><origin xyz>", src)
    return PointMass(name, joint, (frame[:3, :3] @ xyz + frame[:3, 3]) * scale, float(mass))


def _rate_limits(chain: list[_ChainJoint]) -> dict[str, dict[str, float]]:
    """The velocity and effort limits (SI, as in the URDF) of the chain's moving joints
    that state them: kept in the model (``joint_limits``) for the URDF written back."""
    out: dict[str, dict[str, float]] = {}
    for cj in chain:
        lim = cj.element.find("limit")
        if cj.type == "fixed" or lim is None:
            continue
        values = {}
        for key in ("velocity", "effort"):
            try:
                value = float(lim.get(key, ""))
            except ValueError:
                continue
            if value > 0:  # 0 (as a URDF without them says) is no limit known
                values[key] = value
        if values:
            out[cj.name] = values
    return out


def _fmt(values: Array) -> str:
    return " ".join(f"{float(x) + 0.0:.17g}" for x in values)


def _set_origin(el: ET.Element, g: Array) -> None:
    origin = el.find("origin")
    if origin is None:
        origin = ET.SubElement(el, "origin")
    origin.set("xyz", _fmt(g[:3, 3]))
    origin.set("rpy", _fmt(se3.rpy(g[:3, :3])))  # exact at gimbal lock too


def _set_axis(el: ET.Element, axis: Array) -> None:
    ax = el.find("axis")
    if ax is None:
        ax = ET.SubElement(el, "axis")
    ax.set("xyz", _fmt(axis))


def model_to_urdf(model: Model, template_text: str | Path, base_link: str,
                  tip_link: str) -> str:
    """The template URDF with the chain's joints moved so its FK equals ``model``'s.

    The model's joints must be the chain's moving joints, in order and of the same kind,
    with ratio 1 and no helical joints (a URDF has neither). The result's forward
    kinematics equal g(θ) of the model (eq. 1) at every θ, the URDF zero being the
    model's zero. See the module docstring for how joint frames are chosen.
    """
    root, src, prolog = _parse(template_text, None)
    chain = _chain(root, base_link, tip_link, src)
    moving = [cj for cj in chain if cj.type != "fixed"]
    names = tuple(cj.name for cj in moving)
    if names != model.joint_names:
        raise ModelError(f"the model's joints {model.joint_names} are not the URDF chain's "
                         f"moving joints {names}", source=src)
    for cj, joint in zip(moving, model.joints, strict=True):
        if joint.type != MOVING[cj.type]:
            raise ModelError(f"joint {cj.name!r}: the model's type {joint.type!r} does not fit "
                             f"the URDF type {cj.type!r}", source=src)
        if joint.ratio != 1.0:
            raise ModelError(f"joint {cj.name!r}: a URDF cannot hold a reduction ratio "
                             f"({joint.ratio!r}); calibrate without ratios for URDF export",
                             source=src)
    m_per_unit = model.metres_per_unit
    tool = np.array(model.tool, dtype=float)
    tool[:3, 3] *= m_per_unit

    # nominal zero-configuration frames and the new joint frames, in the base frame
    nominal, frame = {}, np.eye(4)
    for cj in chain:
        frame = frame @ cj.origin
        nominal[cj.name] = frame
    last = max(i for i, cj in enumerate(chain) if cj.type != "fixed")
    after = chain[last + 1:]
    new: dict[str, Array] = {}
    for k, (cj, joint) in enumerate(zip(moving, model.joints, strict=True)):
        f = nominal[cj.name].copy()
        axis, point = se3.twist_axis(joint.twist, joint.type == "prismatic")
        if joint.type == "prismatic":
            if k == len(moving) - 1 and not after:  # any frame fits a prismatic axis
                f = tool.copy()
        else:
            point = point * m_per_unit  # the axis point nearest the base origin
            f[:3, 3] = se3.foot_on_axis(point, axis, f[:3, 3])
            if k == len(moving) - 1 and not after:  # the tip frame must be the joint frame
                off = tool[:3, 3] - se3.foot_on_axis(point, axis, tool[:3, 3])
                if np.linalg.norm(off) > ON_AXIS_TOLERANCE * max(1.0, np.linalg.norm(point)):
                    raise ModelError(
                        f"tip_link {tip_link!r} is the child of moving joint {cj.name!r} and "
                        f"the calibrated tool frame is {np.linalg.norm(off):.3g} m off that "
                        f"joint's axis: add a fixed joint between {cj.name!r}'s child and the "
                        f"tip (e.g. a flange or tool0 link) so the tool can be written",
                        source=src)
                f = tool.copy()
        new[cj.name] = f
        _set_axis(cj.element, f[:3, :3].T @ axis)

    # rewrite the origins: Oₖ = (Fₖ₋₁ Pₖ)⁻¹ Fₖ
    frame = np.eye(4)
    for i, cj in enumerate(chain):
        if cj.type != "fixed":
            origin = se3.inverse(frame) @ new[cj.name]
            _set_origin(cj.element, origin)
            frame = new[cj.name]
        elif i == last + 1:
            rest = np.eye(4)
            for later in chain[i + 1:]:
                rest = rest @ later.origin
            origin = se3.inverse(frame) @ tool @ se3.inverse(rest)
            _set_origin(cj.element, origin)
            frame = frame @ origin
        else:
            frame = frame @ cj.origin
    return prolog + ET.tostring(root, encoding="unicode") + "\n"


def rate_limits(model: Model) -> dict[str, dict[str, float]]:
    """The model's velocity and effort limits by joint (``joint_limits`` of MODEL.yaml,
    SI: rad/s or m/s, N·m or N), as read from a URDF; empty where none are known."""
    raw = model.extra.get("joint_limits")
    if not isinstance(raw, dict):
        return {}
    out: dict[str, dict[str, float]] = {}
    for name, values in raw.items():
        if isinstance(values, dict):
            out[str(name)] = {k: float(v) for k, v in values.items()
                              if k in ("velocity", "effort") and isinstance(v, int | float)}
    return out


def missing_rate_limits(model: Model) -> list[str]:
    """Joints a generated URDF limits (not continuous) whose velocity or effort limit
    the model does not know."""
    rates = rate_limits(model)
    return [j.name for j in model.joints if (j.limits or j.type == "prismatic")
            and not {"velocity", "effort"} <= set(rates.get(j.name, {}))]


def urdf_skeleton(model: Model, base_link: str = "base_link",
                  tip_link: str = "tool0") -> str:
    """A minimal URDF of ``model``'s joint chain, to be moved by :func:`model_to_urdf`.

    Links ``base_link``, ``<joint>_link`` per joint and ``tip_link``; a revolute or
    prismatic joint per twist (joint frames at the base, moved onto the axes when
    written), the model's limits (revolute joints without limits are ``continuous``; a
    prismatic joint needs limits in a URDF, so an unlimited one gets ±1e3 m) with its
    velocity and effort limits (``rate_limits``; 0 where the model knows none, which
    a motion planner reads as "cannot move": :func:`missing_rate_limits`); and a fixed
    joint ``<tip_link>_joint`` that carries the tool. ModelError for helical joints.
    """
    helical = [j.name for j in model.joints if j.type == "helical"]
    if helical:
        raise ModelError(f"joints {', '.join(helical)} are helical: a URDF has no screw "
                         "joints; convert to DH or keep the MODEL.yaml")
    robot = ET.Element("robot", name=model.name)
    links = [base_link, *(f"{j.name}_link" for j in model.joints), tip_link]
    rates = rate_limits(model)
    for link in links:
        ET.SubElement(robot, "link", name=link)
    for k, (joint, scale) in enumerate(zip(model.joints, model.joint_si_scale, strict=True)):
        kind = joint.type if joint.limits or joint.type == "prismatic" else "continuous"
        el = ET.SubElement(robot, "joint", name=joint.name, type=kind)
        ET.SubElement(el, "parent", link=links[k])
        ET.SubElement(el, "child", link=links[k + 1])
        ET.SubElement(el, "origin", xyz="0 0 0", rpy="0 0 0")
        ET.SubElement(el, "axis", xyz="0 0 1")
        if kind != "continuous":
            lo, hi = (np.asarray(joint.limits, dtype=float) * scale if joint.limits
                      else (-1e3, 1e3))
            rate = rates.get(joint.name, {})
            ET.SubElement(el, "limit", lower=f"{lo:.17g}", upper=f"{hi:.17g}",
                          effort=f"{rate.get('effort', 0.0):.17g}",
                          velocity=f"{rate.get('velocity', 0.0):.17g}")
    tool = ET.SubElement(robot, "joint", name=f"{tip_link}_joint", type="fixed")
    ET.SubElement(tool, "parent", link=links[-2])
    ET.SubElement(tool, "child", link=tip_link)
    ET.SubElement(tool, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def urdf_from_model(model: Model, base_link: str = "base_link",
                    tip_link: str = "tool0") -> str:
    """A URDF whose forward kinematics base_link → tip_link equal ``model``'s (eq. 1),
    generated from the model alone (:func:`urdf_skeleton` written by
    :func:`model_to_urdf`)."""
    return model_to_urdf(model, urdf_skeleton(model, base_link, tip_link), base_link,
                         tip_link)


def urdf_forward(text_or_path: str | Path, base_link: str, tip_link: str,
                 theta: Array) -> Array:
    """Forward kinematics (m, 4, 4) in metres straight from the URDF: the product of
    origins and joint motions. An independent check of the POE model, used in tests."""
    from scipy.spatial.transform import Rotation

    root, src, _ = _parse(text_or_path, None)
    chain = _chain(root, base_link, tip_link, src)
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    out = np.empty((theta.shape[0], 4, 4))
    for s, row in enumerate(theta):
        g, k = np.eye(4), 0
        for cj in chain:
            g = g @ cj.origin
            if cj.type == "fixed":
                continue
            motion = np.eye(4)
            if MOVING[cj.type] == "revolute":
                motion[:3, :3] = Rotation.from_rotvec(cj.axis * row[k]).as_matrix()
            else:
                motion[:3, 3] = cj.axis * row[k]
            g = g @ motion
            k += 1
        out[s] = g
    return out
