"""What a received message means before the collector judges it, and why one is dropped.

These rules are applied here, once, for the live node and the bag replay alike: both
call ``CalibrationSession.receive_joint_state``, ``receive_pose`` and ``receive_point``
with the message's own fields, and both count a dropped message under the same reason
(:data:`REJECTION_REASONS`).

* Time: a message's header stamp (``sec + nanosec * 1e-9``); a zero stamp (a publisher
  that never sets it) falls back to the message's receive time: the bag's log time in a
  replay, the time the node took the message in the node (its recorder's log time when
  it records, so that a replay of its bag sees the same times).
* Stamps ahead of the receiver's clock: a message cannot arrive before it was stamped,
  so a stamp more than ``SessionConfig.max_stamp_lead`` (default 1 s) ahead of its
  receive time (a tracker pose's after ``time_offset``: on the joint clock) is a wrong
  clock or a forged message, and is dropped as ``future_stamp``. Accepted, it would make
  every later good message look out of order until the clock-jump rule cleared the
  streams. Stamps behind the newest of their stream are the collector's
  ``out_of_order``.
* Frame of a tool pose: the tracker frame the session expects (``tracker_frame``, the
  node's ``measurement_frame``), else the ``frame_id`` of the first pose accepted; a
  pose in another frame is dropped as ``wrong_frame`` (its numbers are of another
  frame than the samples').
* Target of a point (a laser tracker's ``PointStamped``): the target named by the
  message's ``frame_id`` when it names one of the model's targets, else the session's
  ``point_target`` when one is set, else the ``frame_id`` itself (which the collector
  then rejects as ``unknown_target``).
* Contents (the collector's checks, in :mod:`.collector`): positions present, as many
  as names, each model joint named exactly once (a name given twice is
  ``duplicate_joint``: which value would be the joint's?), finite numbers, a unit
  quaternion.
"""

from __future__ import annotations

from collections.abc import Collection

__all__ = ["JOINT_STATE_TOPIC", "POINT_TOPIC", "POSE_TOPIC", "REJECTION_REASONS",
           "frame_accepted", "message_stamp", "point_target_of", "stamp_ahead"]

NAN = "nan"
MISSING_JOINT = "missing_joint"
DUPLICATE_JOINT = "duplicate_joint"
NO_POSITIONS = "no_positions"
LENGTH_MISMATCH = "length_mismatch"
BAD_SHAPE = "bad_shape"
UNNORMALISED_QUATERNION = "unnormalised_quaternion"
OUT_OF_ORDER = "out_of_order"
FUTURE_STAMP = "future_stamp"
WRONG_FRAME = "wrong_frame"
UNKNOWN_TARGET = "unknown_target"
REJECTION_REASONS: tuple[str, ...] = (NAN, MISSING_JOINT, DUPLICATE_JOINT, NO_POSITIONS,
                                      LENGTH_MISMATCH, BAD_SHAPE, UNNORMALISED_QUATERNION,
                                      OUT_OF_ORDER, FUTURE_STAMP, WRONG_FRAME,
                                      UNKNOWN_TARGET)
"""Every reason a message is dropped for, in the order ``~/status`` lists them."""
QUATERNION_TOLERANCE = 1e-3  # |‖q‖ - 1| beyond this: not a unit quaternion

# The streams' default topics, relative as ROS nodes name them (in the root namespace a
# recording holds them as "/joint_states", "/tracker/pose"): the node's and sim_robot's
# parameters and the replay's options all take these.
JOINT_STATE_TOPIC = "joint_states"  # sensor_msgs/JointState
POSE_TOPIC = "tracker/pose"  # geometry_msgs/PoseStamped of the tool
POINT_TOPIC = "tracker/point"  # geometry_msgs/PointStamped of a target


def message_stamp(sec: int, nanosec: int, received_ns: int) -> tuple[float, bool]:
    """The message's time (s) and whether it is the receive time (the header stamp is
    zero). ``received_ns``: the receive time, ns on the same clock as the stamps."""
    if sec == 0 and nanosec == 0:
        return received_ns * 1e-9, True
    return sec + nanosec * 1e-9, False


def stamp_ahead(stamp: float, received_ns: int, max_lead: float) -> bool:
    """Whether ``stamp`` (s, on the receiver's clock) is more than ``max_lead`` s ahead
    of the receive time ``received_ns`` (ns): a stamp from the future."""
    return stamp - received_ns * 1e-9 > max_lead


def frame_accepted(frame_id: str, expected: str | None) -> bool:
    """Whether a pose in ``frame_id`` is in the ``expected`` tracker frame (None: none
    expected yet, the first pose sets it)."""
    return expected is None or frame_id == expected


def point_target_of(frame_id: str, targets: Collection[str], point_target: str | None) -> str:
    """The target a point is of: ``frame_id`` when it is one of ``targets``, else
    ``point_target`` if set, else ``frame_id``."""
    if frame_id in targets or not point_target:
        return frame_id
    return point_target
