"""What ``~/status`` reports beyond the session's counters, kept cheap enough for a timer.

- the rank of the buffered samples against the method's error basis (4r + 2t + 6 for a
  full-pose data set, eq. (47)), and how many more samples ~/identify needs;
- the joints the samples barely moved;
- the next best pose to measure: the D-optimal candidate of a fixed seeded set within
  the joint limits (:class:`poe_calibration.core.planning.poses.NextBestPose`), or, following a
  plan (:meth:`Progress.follow`), the planned pose after the samples already held.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from poe_calibration_msgs.msg import CalibrationStatus

    from poe_calibration.core.measurement.samples import Samples
    from poe_calibration.core.model.model import Model
    from poe_calibration.core.planning.poses import NextBestPose
    from poe_calibration.session import SessionStatus

RANK_PROBE = 2000  # rank of the first samples; the whole set only if they fall short
PLAN_CHUNK = 1000  # samples linearised per status tick for the next pose (a tick stays short)

# (generation of the sample set, samples held, the samples in [start, stop))
Snapshot = Callable[[int, int], "tuple[int, int, Samples]"]


def status_message(progress: Progress, method: str, least: int, status: SessionStatus,
                   samples: Samples, generation: int) -> CalibrationStatus:
    """A CalibrationStatus of the session's counters ``status`` and its ``samples``
    (generation ``generation``) for ``method`` (``least``: the min_samples parameter);
    the header, ``identifying`` and ``last_message`` are the node's to fill."""
    from poe_calibration_msgs.msg import CalibrationStatus

    from poe_calibration.session import REJECTION_REASONS

    full = progress.columns(method)
    rank = progress.rank(samples, generation, method)
    needed = max(progress.min_samples(method, least) - len(samples), 0)
    msg = CalibrationStatus()
    msg.samples = len(samples)
    msg.rank = rank
    msg.expected_rank = full
    msg.samples_needed = max(needed, 1) if rank < full else needed
    msg.joint_states = status.joint_states
    msg.poses = status.poses
    msg.rejected_reasons = list(REJECTION_REASONS)
    msg.rejected_counts = [int(status.rejected.get(k, 0)) for k in REJECTION_REASONS]
    msg.poorly_excited_joints = progress.poorly_excited(samples)
    msg.next_pose, msg.next_pose_gain, msg.next_pose_samples = progress.next_pose
    return msg


class Progress:
    """Rank, samples needed and the next best pose for the buffered samples of ``model``
    (``empty``: a sample set of none, poses or points as the session takes).

    ``generation`` counts sample sets: ``~/reset`` starts a new one, and what was cached
    for the old one is dropped.
    """

    def __init__(self, model: Model, empty: Samples) -> None:
        self.model = model
        self.empty = empty  # no samples, of the session's kind (poses, or points)
        self.points = empty.position_only
        self._columns: dict[str, int] = {}  # error-basis size per method
        self._rank: tuple[int, str, int, int] | None = None  # generation, method, n, rank
        self.planner: NextBestPose | None = None
        self._wanted: tuple[int, int, str] | None = None  # the planner to build
        self._plan_generation = 0
        self._plan_due = 0.0
        self.next_pose: tuple[list[float], float, int] = ([], 0.0, 0)
        self.planned: np.ndarray | None = None  # (m, n) SI poses to follow, in order

    def columns(self, method: str) -> int:
        """Columns of the error basis of ``method`` (the rank a full data set gives)."""
        if method not in self._columns:
            from poe_calibration.core.analysis.identifiability import rank_of

            self._columns[method] = rank_of(self.model, self.empty, method)[1]
        return self._columns[method]

    def min_samples(self, method: str, least: int = 0) -> int:
        """Fewest samples ~/identify accepts: ``least`` if set; for method auto the fewest
        the calibration fits and checks any model from (``core.choice.identify``: the
        frames alone, on held-out folds), as ``poe-calibrate calibrate`` does; for a
        method named, the fewest it can check itself with
        (``core.measurement.sanity.minimum_samples``: twice as many equations as unknowns,
        6 a pose and 3 a point, and at least two per joint)."""
        if least > 0:
            return least
        if method == "auto":
            from poe_calibration.core.choice.identify import fewest_samples

            return fewest_samples(self.model, len(self.model.targets) if self.points else 0)
        from poe_calibration.core.measurement.sanity import minimum_samples

        return minimum_samples(self.columns(method), 3 if self.points else 6, self.model.n)

    def rank(self, samples: Samples, generation: int, method: str) -> int:
        """Rank of the buffered set, cheap: a full rank never drops while samples are only
        added, and a full-rank prefix means a full-rank set."""
        from poe_calibration.core.analysis.identifiability import rank_of

        n = len(samples)
        if n == 0:
            return 0
        full = self.columns(method)
        cached = self._rank
        if cached is not None and cached[:2] == (generation, method):
            if cached[2] == n or cached[3] == full:
                return cached[3]
        rank = rank_of(self.model, samples.subset(slice(0, RANK_PROBE)), method)[0]
        if rank < full and n > RANK_PROBE:
            rank = rank_of(self.model, samples, method)[0]
        self._rank = (generation, method, n, rank)
        return rank

    def poorly_excited(self, samples: Samples) -> list[str]:
        """Joints the samples barely moved (all of them before the first sample)."""
        from poe_calibration.core.fit.solver import poorly_excited

        if not len(samples):
            return list(self.model.joint_names)
        return poorly_excited(samples, self.model)

    # -- the next best pose ---------------------------------------------------------------

    def plan(self, candidates: int, seed: int, method: str) -> None:
        """(Re)plan the next pose: ``candidates`` seeded poses within the joint limits (0:
        off; always off for points, the candidates being full poses). The planner is built
        on the next :meth:`update_next_pose`, off the node's start."""
        self.next_pose = ([], 0.0, 0)
        self._plan_due = 0.0
        self.planner = None
        self._wanted = (candidates, seed, method) if candidates and not self.points else None

    def _build_planner(self) -> NextBestPose | None:
        if self.planner is None and self._wanted is not None:
            from poe_calibration.core.planning.poses import NextBestPose, candidates_within_limits

            count, seed, method = self._wanted
            self.planner = NextBestPose(self.model, candidates_within_limits(
                self.model, count, seed), method)
            self._plan_generation = -1  # take every sample of the current set
        return self.planner

    def follow(self, theta: np.ndarray) -> None:
        """Report the rows of ``theta`` (m, n; model units, a POSES.csv of ``plan``) as the
        next pose in order, row k once k samples are held (gain NaN: not computed), in
        place of the next best pose; none once every row is done."""
        self.planned = theta * self.model.joint_si_scale
        self.next_pose = ([float(x) for x in self.planned[0]], float("nan"), 0)

    def update_next_pose(self, snapshot: Snapshot, period: float) -> None:
        """Bring the next pose up to date: the planned row after the samples held, or
        the next best pose at most every ``period`` s and at most ``PLAN_CHUNK`` new
        samples a call (a resumed log of many samples is taken over several calls).
        ``snapshot(start, stop)`` copies the samples under the caller's lock."""
        if self.planned is not None:
            have = snapshot(0, 0)[1]
            row = ([float(x) for x in self.planned[have]] if have < len(self.planned)
                   else [])
            self.next_pose = (row, float("nan"), have)
            return
        # a CPU budget, not a time the node reports: the steady clock, so the next pose
        # is still computed while sim time is paused (stamps come from the node's clock)
        now = time.monotonic()
        if now < self._plan_due:
            return
        planner = self._build_planner()
        if planner is None:
            return
        generation, have, new = snapshot(planner.samples, planner.samples + PLAN_CHUNK)
        if generation != self._plan_generation:  # ~/reset: a new sample set
            planner.reset()
            self._plan_generation = generation
            generation, have, new = snapshot(0, PLAN_CHUNK)
        planner.add(new)
        if planner.samples < have:
            return  # still catching up; the rest on the next calls
        index, gain = planner.best()
        theta = planner.candidates[index] * self.model.joint_si_scale
        self.next_pose = ([float(x) for x in theta], gain, planner.samples)
        self._plan_due = now + period
