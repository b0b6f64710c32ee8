"""What a received message means before the collector judges it: its time and its target.

Both rules are applied here, once, for the live node and the bag replay alike: both call
``CalibrationSession.receive_joint_state``, ``receive_pose`` and ``receive_point`` with
the message's own fields.

* Time: a message's header stamp (``sec + nanosec * 1e-9``); a zero stamp (a publisher
  that never sets it) falls back to the message's receive time: the bag's log time in a
  replay, the time the node took the message in the node (its recorder's log time when
  it records, so that a replay of its bag sees the same times).
* Target of a point (a laser tracker's ``PointStamped``): the target named by the
  message's ``frame_id`` when it names one of the model's targets, else the session's
  ``point_target`` when one is set, else the ``frame_id`` itself (which the collector then
  rejects as ``unknown_target``).
"""

from __future__ import annotations

from collections.abc import Collection

__all__ = ["message_stamp", "point_target_of"]


def message_stamp(sec: int, nanosec: int, received_ns: int) -> tuple[float, bool]:
    """The message's time (s) and whether it is the receive time (the header stamp is
    zero). ``received_ns``: the receive time, ns on the same clock as the stamps."""
    if sec == 0 and nanosec == 0:
        return received_ns * 1e-9, True
    return sec + nanosec * 1e-9, False


def point_target_of(frame_id: str, targets: Collection[str], point_target: str | None) -> str:
    """The target a point is of: ``frame_id`` when it is one of ``targets``, else
    ``point_target`` if set, else ``frame_id``."""
    if frame_id in targets or not point_target:
        return frame_id
    return point_target
