"""Recording raw ROS 2 messages into a rosbag2 MCAP bag, with rosbags' ``Writer``.

The node records the streams it receives (parameter ``record_bag``) so that a session
can be replayed later without ``ros2 bag record``::

    recorder = BagRecorder("session_bag")          # a new rosbag2 bag folder
    recorder.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    recorder.add_topic("/tracker/pose", "geometry_msgs/msg/PoseStamped")
    recorder.write("/joint_states", receive_time_ns, raw_cdr_bytes)  # raw=True subscription
    recorder.close()

The bag is what ``ros2 bag record -s mcap`` writes: a folder holding ``<name>.mcap``
(profile ``ros2``, one ``ros2msg`` schema per type from rosbags' Jazzy typestore, ``cdr``
channels, zstd-compressed chunks) and, written by rosbags on :meth:`~BagRecorder.close`,
``metadata.yaml`` (version 9: topics, types, type hashes, counts). ``ros2 bag info/play``
and ``poe-calibrate replay`` read it as any other bag.

Pass the bytes exactly as a raw subscription delivers them: they are written as they
are, never re-serialised (rclpy's ``serialize_message`` can add padding that rosbags
rejects; see the project notes). A recording that is never closed (the process killed)
lacks the MCAP summary and ``metadata.yaml``; ``mcap recover`` (the mcap CLI) rebuilds a
readable file from the chunks written so far.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Final

from rosbags.interfaces import Connection
from rosbags.rosbag2 import (
    CompressionFormat,
    CompressionMode,
    StoragePlugin,
    Writer,
    WriterError,
)
from rosbags.typesys import Stores, TypesysError, get_typestore

from poe_calibration.io.errors import BagError

LIBRARY = "poe_calibration BagRecorder (rosbags)"
METADATA_VERSION: Final = 9


def normalise_msgtype(msgtype: str) -> str:
    """``pkg/msg/Name`` from ``pkg/msg/Name`` or ``pkg/Name``."""
    parts = msgtype.strip().split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise BagError(f"message type must be pkg/msg/Name, got {msgtype!r}")
    return "/".join(parts)


class BagRecorder:
    """Write raw CDR messages of a few topics into a new rosbag2 MCAP bag (thread-safe).

    Args:
        path: the bag folder to create; it must not exist.

    Raises:
        BagError: the path exists already, names a ``.mcap`` file, or cannot be created.
    """

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        if path.suffix == ".mcap":
            raise BagError("a rosbag2 bag is a folder (metadata.yaml beside the .mcap "
                           f"file): name the folder, e.g. {path.with_suffix('')}",
                           source=str(path))
        if path.exists():
            raise BagError("exists already, not overwriting", source=str(path))
        self.path = path
        self.mcap_path = path / f"{path.name}.mcap"
        self._writer = Writer(path, version=METADATA_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.set_custom_data("recorded_by", LIBRARY)
        try:
            self._writer.open()
        except (OSError, WriterError) as exc:
            raise BagError(f"cannot create bag: {exc}", source=str(path)) from exc
        self._store = get_typestore(Stores.ROS2_JAZZY)
        self._connections: dict[str, Connection] = {}
        self._types: dict[str, str] = {}
        self._counts: dict[str, int] = {}
        self._last_ns = 0
        self._lock = threading.RLock()
        self._closed = False

    def add_topic(self, name: str, msgtype: str) -> None:
        """Declare a topic and its message type (e.g. ``sensor_msgs/msg/JointState``)."""
        msgtype = normalise_msgtype(msgtype)
        with self._lock:
            self._check_open()
            if name in self._connections:
                if self._types[name] != msgtype:
                    raise BagError(f"topic {name} already recorded as {self._types[name]}, "
                                   f"not {msgtype}", source=str(self.path))
                return
            try:
                connection = self._writer.add_connection(name, msgtype, typestore=self._store)
            except (TypesysError, KeyError) as exc:
                raise BagError(f"unknown message type {msgtype!r} ({exc})",
                               source=str(self.path)) from exc
            self._connections[name] = connection
            self._types[name] = msgtype
            self._counts[name] = 0

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """Append one message: its receive time (ns since the epoch) and raw CDR bytes."""
        with self._lock:
            self._check_open()
            connection = self._connections.get(topic)
            if connection is None:
                raise BagError(f"topic {topic} was not added (add_topic first)",
                               source=str(self.path))
            stamp = int(log_time_ns)
            self._writer.write(connection, stamp, bytes(data))
            self._counts[topic] += 1
            self._last_ns = max(self._last_ns, stamp)

    def record(self, topic: str, data: bytes, now_ns: int | None = None) -> int:
        """Append one message received now; returns the log time used (ns).

        The log time is ``now_ns`` (the receiving node's clock, so a node under
        ``use_sim_time`` records sim time), else the wall clock (``time.time_ns``), kept
        strictly increasing over the calls, so the bag's log-time order is exactly the
        order of the calls: a replay (which reads in log-time order) then feeds a session
        the messages in the order the recorder's caller handled them.
        """
        with self._lock:  # re-entrant: write() takes it again
            now = time.time_ns() if now_ns is None else now_ns
            stamp = max(now, self._last_ns + 1)
            self.write(topic, stamp, data)
        return stamp

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(self._counts.values())

    def close(self) -> None:
        """Finish the MCAP file (summary, footer) and write ``metadata.yaml``; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.close()

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise BagError("recorder is closed", source=str(self.path))
