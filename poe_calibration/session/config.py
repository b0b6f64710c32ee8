"""Settings of the stream-to-sample session layer."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

from poe_calibration.core.errors import ConfigError
from poe_calibration.session.errors import SettingError

if TYPE_CHECKING:
    from poe_calibration.core.model.model import Model

__all__ = ["DEFAULT_FALSE_MOTION", "DEFAULT_TRACKER_RATE", "SessionConfig", "SettingError"]

DEFAULT_TRACKER_RATE = 1000.0  # Hz assumed by for_model (conservative: more readings)
DEFAULT_FALSE_MOTION = 1e-7  # P(a still window is called moving) per evaluation


@dataclass(frozen=True)
class SessionConfig:
    """How streams are judged still, matched in time and turned into samples.

    All tolerances are in SI units, as the streams arrive (ROS and bags are SI). Build
    it with :meth:`for_model` for a model: the node and the bag replay then use the same
    settings and capture the same samples. The settings are checked here and only here
    (also on ``dataclasses.replace``): a bad one raises :class:`SettingError` naming it.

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
        eval_period: while armed (waiting for a still window to capture), stillness is
            evaluated when the common stream time has advanced by ``eval_period`` seconds
            since the last evaluation (keeps the per-message cost O(1) amortised); a
            capture is at most this much later than the first still window. Windows known
            to be moving are skipped (see :mod:`.collector`).
        motion_check_period: the same, while disarmed (this dwell's sample taken): the
            stream time between looks for the motion that re-arms the collector. Any
            motion shows in every window holding readings from before and after it, for
            nearly a whole window, so this can be much longer than ``eval_period``.
        prismatic_joints: names of the model's prismatic joints (their positions are
            divided by ``length_scale``, like tool positions).
        clock_jump_messages: this many consecutive out-of-order stamps on one stream mean
            its clock jumped back (a restarted publisher, a looped recording): the
            buffered streams are then cleared and a clock jump counted (0: never).
        max_stamp_lead: how far (s) a message's stamp may be ahead of its receive time
            (the receiver's clock) before it is dropped as ``future_stamp``
            (:mod:`.messages`); ``inf``: never.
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
    motion_check_period: float = 0.05
    prismatic_joints: tuple[str, ...] = ()
    clock_jump_messages: int = 50
    max_stamp_lead: float = 1.0

    def __post_init__(self) -> None:
        positive = ("window", "joint_still_tol", "pose_still_tol_position",
                    "pose_still_tol_orientation", "max_gap", "length_scale", "eval_period",
                    "motion_check_period")
        for name in positive:
            value = getattr(self, name)
            if not value > 0 or value == float("inf"):
                raise SettingError(name, f"must be a positive finite number, got {value!r}")
        if not 0 <= self.max_time_offset < self.window:
            raise SettingError("max_time_offset", f"must be in [0, window={self.window}), "
                               f"got {self.max_time_offset!r}")
        if self.motion_check_period > 0.5 * self.window:
            raise SettingError("motion_check_period", f"must be at most window / 2 = "
                               f"{0.5 * self.window} (motion would go unseen), got "
                               f"{self.motion_check_period!r}")
        if not self.max_stamp_lead > 0:
            raise SettingError("max_stamp_lead", f"must be a positive number of seconds, "
                               f"got {self.max_stamp_lead!r}")
        jumps = self.clock_jump_messages
        if isinstance(jumps, bool) or not isinstance(jumps, int) or jumps < 0:
            raise SettingError("clock_jump_messages", f"must be an integer >= 0, got {jumps!r}")
        object.__setattr__(self, "prismatic_joints", tuple(self.prismatic_joints))

    @classmethod
    def for_model(cls, model: Model, *, tracker_rate: float = DEFAULT_TRACKER_RATE,
                  false_motion: float = DEFAULT_FALSE_MOTION,
                  **overrides: Any) -> SessionConfig:
        """The session settings for ``model``: the one place node and replay get them.

        * ``length_scale = model.metres_per_unit`` and ``prismatic_joints`` from the
          model's joints;
        * the two pose stillness tolerances from the model's measurement noise
          (``model.default_measurement()``, converted to SI): the spread a still window
          of ``window * tracker_rate`` noisy readings exceeds with probability
          ``false_motion`` per evaluation (:mod:`poe_calibration.session.stillness`;
          about 10 sigma), but never below the class defaults (5e-5 m, 5e-4 rad).
          With the paper's noise (0.02 mm, 0.2 mrad) that is 0.21 mm and 2.0 mrad.
        * everything else: the class defaults.

        Args:
            model: a :class:`~poe_calibration.core.model.model.Model`.
            tracker_rate: the tracker's rate (Hz) assumed for the readings per window;
                the tolerances grow only like ``sqrt(ln rate)``, so a high guess is safe.
            false_motion: accepted probability of calling a still window moving.
            overrides: field values that replace the above; None values are ignored (so
                unset command-line options can be passed straight through).

        Raises:
            SettingError: an unknown or out-of-range setting (``setting`` names it).
            ConfigError: a ``tracker_rate`` or ``false_motion`` out of range.
        """
        from poe_calibration.session.stillness import still_sigmas

        given = {k: v for k, v in overrides.items() if v is not None}
        unknown = set(given) - {f.name for f in fields(cls)}
        if unknown:
            raise SettingError(sorted(unknown)[0], f"unknown setting(s) {sorted(unknown)}")
        if not (tracker_rate > 0 and math.isfinite(tracker_rate)):
            raise ConfigError(f"must be a positive finite rate, got {tracker_rate!r}",
                              source="SessionConfig.for_model.tracker_rate")
        if not 0.0 < false_motion < 1.0:
            raise ConfigError(f"must be a probability in (0, 1), got {false_motion!r}",
                              source="SessionConfig.for_model.false_motion")
        window = cls(**given).window  # the given settings checked before they are used
        meas = model.default_measurement()
        k_position, k_orientation = still_sigmas(math.ceil(window * tracker_rate),
                                                 false_motion)
        values: dict[str, Any] = {
            "length_scale": model.metres_per_unit,
            "prismatic_joints": tuple(j.name for j in model.joints if j.type == "prismatic"),
            "pose_still_tol_position": max(cls.pose_still_tol_position,
                                           k_position * meas.sigma_position
                                           * model.metres_per_unit),
            "pose_still_tol_orientation": max(cls.pose_still_tol_orientation,
                                              k_orientation * meas.sigma_orientation),
        }
        return cls(**(values | given))
