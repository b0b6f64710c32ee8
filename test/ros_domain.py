"""One ROS domain id per test process, never shared with another process of ours.

Two ``make test`` runs on one machine, or two pytest-xdist workers, must not see each
other's nodes. Each test process takes the first free domain id at or after
``ROS_DOMAIN_ID`` (plus the xdist worker's index) and holds an exclusive ``flock`` on
a lock file for it until the process ends, so a concurrent run moves on to the next
id. Ids stay within 0-101: higher ones can collide with the system's ephemeral ports.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path
from typing import IO

MAX_DOMAIN_ID = 101
_held: tuple[int, IO[bytes]] | None = None


def _worker_index() -> int:
    """0 outside pytest-xdist, else the worker's number (``gw3`` -> 3)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    digits = worker.removeprefix("gw")
    return int(digits) if digits.isdigit() else 0


def _lock(domain: int) -> IO[bytes] | None:
    path = Path(tempfile.gettempdir()) / f"poe_calibration-ros-domain-{domain}.lock"
    handle = open(path, "wb")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return handle


def domain_id() -> int:
    """This process's ROS domain id, taken (and locked) on the first call."""
    global _held
    if _held is not None:
        return _held[0]
    base = int(os.environ.get("ROS_DOMAIN_ID") or 0)
    start = (base + _worker_index()) % (MAX_DOMAIN_ID + 1)
    for step in range(MAX_DOMAIN_ID + 1):
        domain = (start + step) % (MAX_DOMAIN_ID + 1)
        handle = _lock(domain)
        if handle is not None:
            _held = (domain, handle)
            return domain
    raise RuntimeError(f"every ROS domain id 0-{MAX_DOMAIN_ID} is locked by another test run")
