"""What the session looks like in RViz: ``~/markers`` and the calibrated frames on
``/tf_static``.

``~/markers`` (``visualization_msgs/MarkerArray``, reliable, transient local: a late
RViz gets the newest) in the measurement frame (``measurement_frame``), metres:

- ``measured``: the measured tool positions of the samples (green spheres);
- ``nominal`` / ``calibrated``: the positions the nominal and the calibrated model
  predict at the samples' joints (grey / blue spheres);
- ``errors``: a line per sample from the measured to the predicted position (of the
  calibrated model once there is one, else the nominal), coloured by its length from
  green (0) to red (the largest);
- ``axes_nominal`` / ``axes_calibrated``: each joint's axis at the zero configuration
  (an arrow of :data:`AXIS_LENGTH` from the axis point nearest the origin,
  :func:`poe_calibration.core.model.constraints.axis_points`).

``/tf_static`` (``tf2_msgs/TFMessage``): after an identification, the calibrated
measurement frame → ``base_frame`` transform X and the ``flange_frame`` →
``tool_frame`` correction Y of g_cal(θ) ≈ X g_nom(θ) Y, solved in closed form over the
samples' joints (:func:`poe_calibration.core.measurement.frames.closed_form`, the AX = YB solver).

Both are rebuilt on a timer of the executor (never on the stream thread) when the
sample set, its count or the calibrated model changed (the newest successful
identification, by its serial number in :class:`~.access.SessionAccess`: never by the
model's ``id()``, which a new model may reuse). At most :data:`MAX_SHOWN` samples are
drawn, evenly spread over the buffer (:func:`shown`): a resumed log of tens of thousands
of samples would otherwise hold the executor (the status timer, ``~/capture``) for
seconds per rebuild, for a picture RViz cannot show any better.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from geometry_msgs.msg import Point, TransformStamped
from numpy.typing import NDArray
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from poe_calibration.core.model.constraints import axis_points
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.spatial import se3
from poe_calibration.ros.missing import missing_interface

try:
    from tf2_msgs.msg import TFMessage
except ImportError as exc:
    raise missing_interface("tf2_msgs", exc) from None

if TYPE_CHECKING:
    from poe_calibration.core.measurement.samples import Samples
    from poe_calibration.core.model.model import Model
    from poe_calibration.ros.node import CalibrationNode

Array = NDArray[np.float64]
PERIOD_S = 0.5
MAX_SHOWN = 2000  # samples drawn
AXIS_LENGTH = 0.15  # m
POINT_SIZE = 0.01  # m
COLOURS = {"measured": (0.1, 0.8, 0.1), "nominal": (0.6, 0.6, 0.6),
           "calibrated": (0.1, 0.3, 0.9), "axes_nominal": (0.6, 0.6, 0.6),
           "axes_calibrated": (0.1, 0.3, 0.9)}


def _colour(rgb: tuple[float, float, float], alpha: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=alpha)


def _point(x: Array) -> Point:
    return Point(x=float(x[0]), y=float(x[1]), z=float(x[2]))


def error_colours(lengths: Array) -> list[tuple[float, float, float]]:
    """Green (0) to red (the largest length), linearly."""
    top = float(np.max(lengths, initial=0.0)) or 1.0
    return [(float(u), 1.0 - float(u), 0.0) for u in np.clip(lengths / top, 0.0, 1.0)]


def predicted_positions(model: Model, samples: Samples) -> Array:
    """Tool positions (m) ``model`` predicts at the samples' joints (targets for points)."""
    chain = Chain.from_model(model)
    if samples.position_only:
        x, _ = chain.points(samples.theta, samples.target_index)
    else:
        x = chain.forward(samples.theta)[:, :3, 3]
    return x * model.metres_per_unit


def shown(samples: Samples, most: int = MAX_SHOWN) -> Samples:
    """At most ``most`` of ``samples``, evenly spread over them, the first and the
    newest included (all of them when there are no more)."""
    n = len(samples)
    if n <= most:
        return samples
    return samples.subset(np.unique(np.linspace(0, n - 1, most).round().astype(int)))


def measured_positions(samples: Samples, metres_per_unit: float) -> Array:
    """The samples' measured tool (or target) positions (m)."""
    x = samples.positions if samples.position_only else samples.poses[:, :3, 3]
    return np.asarray(x, dtype=float) * metres_per_unit


def joint_axes(model: Model) -> tuple[Array, Array]:
    """Each joint's axis at zero: (a point on it, m; its unit direction)."""
    chain = Chain.from_model(model)
    dirs, _ = se3.twist_axis(chain.twists, chain.prismatic)
    return axis_points(chain) * model.metres_per_unit, dirs


class SessionView:
    """Publishes ``~/markers`` and ``/tf_static`` for ``node``."""

    def __init__(self, node: CalibrationNode) -> None:
        self.node = node
        latched = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                             durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        self.markers_pub = node.create_publisher(MarkerArray, "~/markers", latched)
        self.tf_pub = node.create_publisher(TFMessage, "/tf_static", latched)
        self._shown: tuple[int, int, int] = (-1, -1, -1)  # generation, samples, serial
        self.timer = node.create_timer(PERIOD_S, self.update)

    def _param(self, name: str) -> Any:
        return self.node.get_parameter(name).value

    def _measurement_frame(self) -> str:
        return str(self._param("measurement_frame") or self.node.access.tracker_frame
                   or "tracker")

    def update(self) -> None:
        """Timer: republish when the samples or the calibrated model changed."""
        access = self.node.access
        serial, calibrated = access.calibrated()
        key = (*access.count(), serial)
        if key == self._shown:
            return
        self._shown = key
        samples = shown(access.samples())
        self.markers_pub.publish(self.markers(samples, calibrated))
        if calibrated is not None and len(samples):
            self.tf_pub.publish(self.frames(samples, calibrated))

    def markers(self, samples: Samples, calibrated: Model | None) -> MarkerArray:
        """The MarkerArray of ``samples`` with the nominal and ``calibrated`` models."""
        frame = self._measurement_frame()
        stamp = self.node.get_clock().now().to_msg()
        nominal = self.node.model
        out = MarkerArray(markers=[Marker(action=Marker.DELETEALL)])

        def marker(ns: str, kind: int, ident: int = 0) -> Marker:
            m = Marker(ns=ns, id=ident, type=kind, action=Marker.ADD)
            m.header.frame_id, m.header.stamp = frame, stamp
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = POINT_SIZE
            m.color = _colour(COLOURS.get(ns, (1.0, 1.0, 1.0)))
            out.markers.append(m)
            return m

        if len(samples):
            measured = measured_positions(samples, nominal.metres_per_unit)
            sets = {"measured": measured, "nominal": predicted_positions(nominal, samples)}
            if calibrated is not None:
                sets["calibrated"] = predicted_positions(calibrated, samples)
            for ns, xs in sets.items():
                marker(ns, Marker.SPHERE_LIST).points = [_point(x) for x in xs]
            predicted = sets["calibrated" if calibrated is not None else "nominal"]
            lines = marker("errors", Marker.LINE_LIST)
            lines.scale.x = POINT_SIZE / 4
            colours = error_colours(np.linalg.norm(predicted - measured, axis=1))
            for a, b, rgb in zip(measured, predicted, colours, strict=True):
                lines.points += [_point(a), _point(b)]
                lines.colors += [_colour(rgb), _colour(rgb)]
        for ns, model in (("axes_nominal", nominal), ("axes_calibrated", calibrated)):
            if model is None:
                continue
            points, dirs = joint_axes(model)
            for k, (p, d) in enumerate(zip(points, dirs, strict=True)):
                arrow = marker(ns, Marker.ARROW, k)
                arrow.scale.x, arrow.scale.y, arrow.scale.z = (POINT_SIZE / 2, POINT_SIZE,
                                                               POINT_SIZE * 2)
                arrow.points = [_point(p), _point(p + AXIS_LENGTH * d)]
        return out

    def frames(self, samples: Samples, calibrated: Model) -> TFMessage:
        """measurement → base (X) and flange → tool (Y) of g_cal ≈ X g_nom Y."""
        from poe_calibration.core.measurement.frames import closed_form

        nominal = self.node.model
        g_nom = Chain.from_model(nominal).forward(samples.theta)
        g_cal = Chain.from_model(calibrated).forward(samples.theta)
        x, y = closed_form(g_nom, g_cal)
        stamp = self.node.get_clock().now().to_msg()
        out = TFMessage()
        for parent, child, g in (
                (self._measurement_frame(), self._param("base_frame"), x),
                (self._param("flange_frame"), self._param("tool_frame"), y)):
            t = TransformStamped()
            t.header.frame_id, t.header.stamp, t.child_frame_id = parent, stamp, child
            p = np.asarray(g[:3, 3], dtype=float) * nominal.metres_per_unit
            q = se3.quaternion_from_rotation(g[:3, :3])
            t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (
                float(p[0]), float(p[1]), float(p[2]))
            (t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
             t.transform.rotation.w) = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
            out.transforms.append(t)
        return out
