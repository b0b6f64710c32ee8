"""Settings of the stream-to-sample session layer."""

from __future__ import annotations

from dataclasses import dataclass

from poe_calibration.errors import SampleError


@dataclass(frozen=True)
class SessionConfig:
    """How streams are judged still, matched in time and turned into samples.

    All tolerances are in SI units, as the streams arrive (ROS and bags are SI).

    Attributes:
        window: stillness window (s): a sample averages the last ``window`` seconds.
        joint_still_tol: largest spread (max - min) of every joint over the window (rad;
            the same number in m for prismatic joints).
        pose_still_tol_position: largest spread (max - min) of each tool position
            coordinate over the window (m).
        pose_still_tol_orientation: largest angle between any tool orientation in the
            window and the latest one (rad).
        max_time_offset: how far apart the joint and the pose data may be (s): each
            stream's data inside the common window must start within
            ``max_time_offset / 2`` of the window start and end within
            ``max_time_offset / 2`` of its end, so the two streams' data overlap by at
            least ``window - max_time_offset``.
        max_gap: the longest allowed hole (s) between consecutive messages of one stream
            inside the window.
        length_scale: SI metres per model length unit (1e-3 for a model in mm); incoming
            positions (tool positions, prismatic joints) are divided by it.
        auto_capture: capture a sample automatically at every dwell.
        eval_period: stillness is evaluated at most once per ``eval_period`` seconds of
            stream time (keeps the per-message cost O(1) amortised).
    """

    window: float = 0.5
    joint_still_tol: float = 1e-4
    pose_still_tol_position: float = 5e-5
    pose_still_tol_orientation: float = 5e-4
    max_time_offset: float = 0.05
    max_gap: float = 0.1
    length_scale: float = 1.0
    auto_capture: bool = True
    eval_period: float = 0.01

    def __post_init__(self) -> None:
        positive = ("window", "joint_still_tol", "pose_still_tol_position",
                    "pose_still_tol_orientation", "max_gap", "length_scale", "eval_period")
        for name in positive:
            value = getattr(self, name)
            if not value > 0 or value == float("inf"):
                raise SampleError(f"must be a positive finite number, got {value!r}",
                                  source=f"SessionConfig.{name}")
        if not 0 <= self.max_time_offset < self.window:
            raise SampleError(f"must be in [0, window={self.window}), got "
                              f"{self.max_time_offset!r}", source="SessionConfig.max_time_offset")
