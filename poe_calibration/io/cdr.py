"""Decoders of the CDR bytes of the three message types a calibration bag holds.

Little-endian CDR (what every ROS 2 middleware on x86/ARM writes) is read directly: the
fields the replay uses, where a generic deserialiser builds every message object. Other
encodings go to a ``fallback`` (rosbags' ``deserialize_cdr``). Used by
:class:`poe_calibration.io.bags.BagStreams`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["JointStateDecoder", "PointStampedDecoder", "PoseFrameDecoder",
           "PoseStampedDecoder"]

_LE = b"\x00\x01"  # CDR little-endian encapsulation
_STAMP = struct.Struct("<iII")  # sec, nanosec, frame_id length
_U32 = struct.Struct("<I")
_POSE = struct.Struct("<7d")
_POINT = struct.Struct("<3d")


def _align8(pos: int) -> int:
    """Align a buffer offset to 8 relative to the CDR payload (after 4 header bytes)."""
    return pos + (-(pos - 4) % 8)


class JointStateDecoder:
    """Decode ``sensor_msgs/msg/JointState`` CDR bytes to (sec, nanosec, names, positions).

    The name list of consecutive messages is nearly always the same; its encoded bytes
    are compared with the previous message's and the same tuple is returned (which also
    lets the session reuse its joint-index cache).

    Args:
        fallback: decodes non-little-endian bytes to a message object (rosbags).
    """

    def __init__(self, fallback: Callable[[bytes], Any] | None = None) -> None:
        self._blob = b""
        self._names: tuple[str, ...] = ()
        self._fallback = fallback

    def __call__(self, raw: bytes) -> tuple[int, int, tuple[str, ...], NDArray[np.float64]]:
        """Decode one message; raises ``struct.error``/``ValueError`` when malformed."""
        if raw[:2] != _LE:
            return self._slow(raw)
        sec, nanosec, flen = _STAMP.unpack_from(raw, 4)
        pos = 16 + flen
        pos += -pos % 4
        blob = self._blob
        if blob and raw.startswith(blob, pos):
            names = self._names
            pos += len(blob)
        else:
            start = pos
            (count,) = _U32.unpack_from(raw, pos)
            pos += 4
            out = []
            for _ in range(count):
                pos += -pos % 4
                (size,) = _U32.unpack_from(raw, pos)
                if size == 0 or pos + 4 + size > len(raw):
                    raise ValueError("bad string length in JointState.name")
                out.append(raw[pos + 4:pos + 3 + size].decode())
                pos += 4 + size
            names = tuple(out)
            self._blob, self._names = raw[start:pos], names
        pos += -pos % 4
        (count,) = _U32.unpack_from(raw, pos)
        pos = _align8(pos + 4) if count else pos + 4
        positions = np.frombuffer(raw, "<f8", count, pos)
        return sec, nanosec, names, positions

    def _slow(self, raw: bytes) -> tuple[int, int, tuple[str, ...], NDArray[np.float64]]:
        if self._fallback is None:
            raise ValueError("not little-endian CDR")
        msg = self._fallback(raw)
        return (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec), tuple(msg.name),
                np.asarray(msg.position, dtype=float))


class PoseStampedDecoder:
    """Decode ``geometry_msgs/msg/PoseStamped`` CDR bytes to (sec, nanosec, 7 floats).

    The 7 floats are ``x, y, z, qx, qy, qz, qw`` (position in m).
    """

    def __init__(self, fallback: Callable[[bytes], Any] | None = None) -> None:
        self._fallback = fallback

    def __call__(self, raw: bytes) -> tuple[int, int, tuple[float, ...]]:
        """Decode one message; raises ``struct.error``/``ValueError`` when malformed."""
        if raw[:2] != _LE:
            return self._slow(raw)
        sec, nanosec, flen = _STAMP.unpack_from(raw, 4)
        return sec, nanosec, _POSE.unpack_from(raw, _align8(16 + flen))

    def _slow(self, raw: bytes) -> tuple[int, int, tuple[float, ...]]:
        if self._fallback is None:
            raise ValueError("not little-endian CDR")
        msg = self._fallback(raw)
        p, q = msg.pose.position, msg.pose.orientation
        return (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec),
                (p.x, p.y, p.z, q.x, q.y, q.z, q.w))


class PointStampedDecoder:
    """Decode ``geometry_msgs/msg/PointStamped`` CDR bytes to (sec, nanosec, frame_id,
    the 7 floats ``x, y, z, 0, 0, 0, 1``): the target named by ``frame_id`` at a position
    in m, with an identity orientation so that it flows where poses do."""

    def __init__(self, fallback: Callable[[bytes], Any] | None = None) -> None:
        self._fallback = fallback

    def __call__(self, raw: bytes) -> tuple[int, int, str, tuple[float, ...]]:
        if raw[:2] != _LE:
            if self._fallback is None:
                raise ValueError("not little-endian CDR")
            msg = self._fallback(raw)
            p = msg.point
            return (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec),
                    str(msg.header.frame_id), (p.x, p.y, p.z, 0.0, 0.0, 0.0, 1.0))
        sec, nanosec, flen = _STAMP.unpack_from(raw, 4)
        frame = raw[16:16 + max(flen - 1, 0)].decode("utf-8")
        return sec, nanosec, frame, (*_POINT.unpack_from(raw, _align8(16 + flen)), 0.0, 0.0,
                                     0.0, 1.0)


class PoseFrameDecoder:
    """Decode ``geometry_msgs/msg/PoseStamped`` CDR bytes to ``(sec, nanosec, frame_id,
    7 floats)``: a :class:`PoseStampedDecoder` that keeps the frame (the replay checks
    it against the tracker frame, as the node does)."""

    def __init__(self, fallback: Callable[[bytes], Any]) -> None:
        self._fallback = fallback

    def __call__(self, raw: bytes) -> tuple[int, int, str, tuple[float, ...]]:
        if raw[:2] != _LE:
            msg = self._fallback(raw)
            p, q = msg.pose.position, msg.pose.orientation
            return (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec),
                    str(msg.header.frame_id), (p.x, p.y, p.z, q.x, q.y, q.z, q.w))
        sec, nanosec, flen = _STAMP.unpack_from(raw, 4)
        frame = raw[16:16 + max(flen - 1, 0)].decode("utf-8")
        return sec, nanosec, frame, _POSE.unpack_from(raw, _align8(16 + flen))
