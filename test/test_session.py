"""Tests of the session layer against synthetic move/dwell streams with known truth."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from poe_calibration.core.model.model import Joint, Measurement, Model
from poe_calibration.errors import InsufficientDataError, SampleError
from poe_calibration.io.sample_log import SampleLog
from poe_calibration.io.samples_csv import read_samples_csv
from poe_calibration.session import (
    CalibrationSession,
    CapturedSample,
    SampleBuffer,
    SampleCollector,
    SessionConfig,
    SettingError,
    estimate_time_offset,
)
from poe_calibration.session.stillness import (
    chi3_cdf,
    normal_upper_tail,
    orientation_spread_tail,
    position_spread_tail,
    still_sigmas,
)
from poe_calibration.session.stream import StreamBuffer

NAMES = ("j1", "j2", "j3", "slide")  # "slide" is prismatic (m on the wire, mm in the model)
MM = 1e-3
JOINT_NOISE = 1e-5  # rad / m
POS_NOISE = 5e-6  # m
ROT_NOISE = 2e-5  # rad per axis
DWELL = 1.2
MOVE = 1.0


def fake_fk(q: NDArray[np.float64]) -> tuple[NDArray[np.float64], Rotation]:
    """A fixed smooth 'forward kinematics': tool position (m) and orientation of joints q."""
    q = np.atleast_2d(q)
    position = np.column_stack([0.4 * np.cos(q[:, 0]) + q[:, 3],
                                0.4 * np.sin(q[:, 0]) + 0.1 * q[:, 1],
                                0.3 + 0.2 * q[:, 2]])
    rotation = Rotation.from_rotvec(np.column_stack([0.3 * q[:, 0], 0.5 * q[:, 1],
                                                     0.7 * q[:, 2]]))
    return position, rotation


@dataclass
class Trajectory:
    """Dwell targets and the (start, end) true times of each dwell."""

    targets: NDArray[np.float64]
    dwells: list[tuple[float, float]]

    @property
    def duration(self) -> float:
        return self.dwells[-1][1]

    def joints(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """True joints at times t: dwells joined by minimum-jerk moves."""
        q = np.empty((len(t), self.targets.shape[1]))
        period = DWELL + MOVE
        k = np.clip((t // period).astype(int), 0, len(self.targets) - 1)
        phase = t - k * period
        s = np.clip((phase - DWELL) / MOVE, 0.0, 1.0)
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        nxt = np.minimum(k + 1, len(self.targets) - 1)
        q[:] = (self.targets[k] + blend[:, None] * (self.targets[nxt] - self.targets[k]))
        return q


def make_trajectory(count: int, seed: int = 1, dwell: float = DWELL) -> Trajectory:
    rng = np.random.default_rng(seed)
    targets = np.column_stack([rng.uniform(-1, 1, (count, 3)), rng.uniform(0, 0.1, count)])
    period = DWELL + MOVE
    dwells = [(k * period, k * period + dwell) for k in range(count)]
    return Trajectory(targets, dwells)


@dataclass
class Streams:
    joint_t: NDArray[np.float64]
    joint_q: NDArray[np.float64]
    pose_t: NDArray[np.float64]  # stamps on the pose clock
    pose_p: NDArray[np.float64]
    pose_q: NDArray[np.float64]
    events: list[tuple[str, int]]  # arrival order


def make_streams(traj: Trajectory, seed: int = 2, pose_clock: float = 0.0,
                 pose_latency: float = 0.02, pos_noise: float = POS_NOISE,
                 rot_noise: float = ROT_NOISE, pose_period: float = 0.004) -> Streams:
    """1 kHz noisy joints, 250 Hz noisy poses (clock offset ``pose_clock``), merged by arrival."""
    rng = np.random.default_rng(seed)
    joint_t = np.arange(0.0, traj.duration, 0.001)
    joint_q = traj.joints(joint_t) + rng.normal(0, JOINT_NOISE, (len(joint_t), 4))
    true_pose_t = np.arange(0.0013, traj.duration, pose_period)
    position, rotation = fake_fk(traj.joints(true_pose_t))
    position += rng.normal(0, pos_noise, position.shape)
    rotation = Rotation.from_rotvec(rng.normal(0, rot_noise, (len(true_pose_t), 3))) * rotation
    arrivals = np.concatenate([joint_t + 0.0005, true_pose_t + pose_latency])
    kinds = ["j"] * len(joint_t) + ["p"] * len(true_pose_t)
    index = list(range(len(joint_t))) + list(range(len(true_pose_t)))
    order = np.argsort(arrivals, kind="stable")
    events = [(kinds[i], index[i]) for i in order]
    return Streams(joint_t, joint_q, true_pose_t + pose_clock, position, rotation.as_quat(),
                   events)


def feed(collector: SampleCollector | CalibrationSession, streams: Streams,
         names: tuple[str, ...] = NAMES, extra: int = 0) -> None:
    """Feed all events; joints given in the order ``names`` plus ``extra`` unknown joints."""
    perm = [NAMES.index(name) for name in names]
    message_names = list(names) + [f"gripper_{i}" for i in range(extra)]
    for kind, i in streams.events:
        if kind == "j":
            positions = list(streams.joint_q[i, perm]) + [0.0] * extra
            assert collector.add_joint_state(streams.joint_t[i], message_names,
                                             positions) is None
        else:
            assert collector.add_pose(streams.pose_t[i], streams.pose_p[i],
                                      streams.pose_q[i]) is None


def config(**kwargs: float | bool) -> SessionConfig:
    return SessionConfig(length_scale=MM, **kwargs)  # type: ignore[arg-type]


def new_collector(**kwargs: float | bool) -> SampleCollector:
    return SampleCollector(NAMES, config(**kwargs), prismatic_joints=("slide",))


def check_samples(samples: list[CapturedSample], traj: Trajectory,
                  window: float = 0.5) -> None:
    """Exactly one sample per dwell, each equal to its dwell's truth within noise/sqrt(N)."""
    assert len(samples) == len(traj.targets)
    scale = np.array([1, 1, 1, MM])
    for k, sample in enumerate(samples):
        start, end = traj.dwells[k]
        assert start + window / 2 - 0.03 <= sample.stamp <= end, (k, sample.stamp)
        truth = traj.targets[k]
        theta_si = sample.theta * scale
        joint_tol = 6 * JOINT_NOISE / np.sqrt(sample.n_joint_states)
        np.testing.assert_allclose(theta_si, truth, rtol=0, atol=joint_tol)
        position, rotation = fake_fk(truth)
        pos_tol = 6 * POS_NOISE / np.sqrt(sample.n_poses)
        np.testing.assert_allclose(sample.pose[:3, 3] * MM, position[0], rtol=0, atol=pos_tol)
        angle = (Rotation.from_matrix(sample.pose[:3, :3]) * rotation.inv()).magnitude()[0]
        assert angle < 6 * np.sqrt(3) * ROT_NOISE / np.sqrt(sample.n_poses)
        assert sample.n_joint_states >= 450 and sample.n_poses >= 110
        assert sample.joint_spread <= 1e-4 and sample.pose_spread[0] <= 5e-5


def test_one_sample_per_dwell_with_latency_and_clock_offset() -> None:
    traj = make_trajectory(6)
    # The pose clock is more than one move/dwell period behind: a matcher that ignored
    # time_offset would pair each dwell's joints with the previous dwell's poses.
    clock = DWELL + MOVE + 0.2
    streams = make_streams(traj, pose_clock=-clock, pose_latency=0.03)
    collector = new_collector()
    collector.time_offset = clock
    feed(collector, streams)
    check_samples(collector.pop_samples(), traj)
    assert collector.pop_samples() == []
    assert all(count == 0 for count in collector.rejected.values())


def test_joints_in_any_order_with_extra_joints() -> None:
    traj = make_trajectory(3, seed=5)
    streams = make_streams(traj, seed=6)
    collector = new_collector()
    feed(collector, streams, names=("slide", "j3", "j1", "j2"), extra=2)
    check_samples(collector.pop_samples(), traj)


def test_long_dwell_gives_one_sample() -> None:
    traj = make_trajectory(2, seed=3)
    traj.dwells = [(0.0, DWELL), (DWELL + MOVE, DWELL + MOVE + 8.0)]
    streams = make_streams(traj)
    collector = new_collector()
    feed(collector, streams)
    check_samples(collector.pop_samples(), traj)


def test_callback_receives_samples() -> None:
    traj = make_trajectory(2, seed=8)
    got: list[CapturedSample] = []
    collector = SampleCollector(NAMES, config(), prismatic_joints=("slide",),
                                on_sample=got.append)
    feed(collector, make_streams(traj))
    check_samples(got, traj)
    assert collector.pop_samples() == []


def test_rejections_counted_and_collector_keeps_working() -> None:
    traj = make_trajectory(3, seed=4)
    streams = make_streams(traj)
    collector = new_collector()
    bad_joint = [
        (1.0, list(NAMES), [0.0, np.nan, 0.0, 0.0], "nan"),
        (1.0, ["j1", "j2", "j3"], [0.0, 0.0, 0.0], "missing_joint"),
        (1.0, list(NAMES), [], "no_positions"),
        (1.0, list(NAMES), [0.0, 0.0, 0.0], "length_mismatch"),
        (np.inf, list(NAMES), [0.0, 0.0, 0.0, 0.0], "nan"),
        (-5.0, list(NAMES), [0.0, 0.0, 0.0, 0.0], "out_of_order"),
    ]
    bad_pose = [
        (1.0, [0.0, 0.0, np.inf], [0, 0, 0, 1.0], "nan"),
        (1.0, [0.0, 0.0, 0.0], [0, 0, 0, 1.01], "unnormalised_quaternion"),
        (1.0, [0.0, 0.0], [0, 0, 0, 1.0], "bad_shape"),
        (-5.0, [0.0, 0.0, 0.0], [0, 0, 0, 1.0], "out_of_order"),
    ]
    expected: dict[str, int] = {}
    for step, (kind, i) in enumerate(streams.events):
        if kind == "j":
            collector.add_joint_state(streams.joint_t[i], NAMES, streams.joint_q[i])
        else:
            collector.add_pose(streams.pose_t[i], streams.pose_p[i], streams.pose_q[i])
        if step % 997 == 0 and step > 0:  # inject bad messages throughout, dwells included
            stamp, names, positions, reason = bad_joint[step % len(bad_joint)]
            assert collector.add_joint_state(stamp, names, positions) == reason
            expected[reason] = expected.get(reason, 0) + 1
            stamp, position, quat, reason = bad_pose[step % len(bad_pose)]
            assert collector.add_pose(stamp, position, quat) == reason
            expected[reason] = expected.get(reason, 0) + 1
    assert {k: v for k, v in collector.rejected.items() if v} == expected
    assert len(expected) == 7
    check_samples(collector.pop_samples(), traj)


def test_data_gap_hiding_a_move_still_captures_the_new_dwell() -> None:
    traj = make_trajectory(3, seed=9)
    streams = make_streams(traj)
    lost = (DWELL - 0.1, 2 * DWELL + MOVE - 0.5)  # tracker lost across the first move
    streams.events = [(kind, i) for kind, i in streams.events
                      if kind == "j" or not lost[0] <= streams.pose_t[i] <= lost[1]]
    collector = new_collector()
    feed(collector, streams)
    check_samples(collector.pop_samples(), traj)


def test_data_gap_inside_a_dwell_gives_no_duplicate() -> None:
    traj = make_trajectory(2, seed=10)
    traj.dwells = [(0.0, DWELL), (DWELL + MOVE, DWELL + MOVE + 4.0)]
    streams = make_streams(traj)
    lost = (DWELL + MOVE + 1.5, DWELL + MOVE + 2.5)
    streams.events = [(kind, i) for kind, i in streams.events
                      if kind == "j" or not lost[0] <= streams.pose_t[i] <= lost[1]]
    collector = new_collector()
    feed(collector, streams)
    check_samples(collector.pop_samples(), traj)


def feed_until(collector: SampleCollector, streams: Streams, t_stop: float,
               pose_stop: float | None = None) -> None:
    """Feed the joints stamped up to ``t_stop``, the poses up to ``pose_stop`` (default
    ``t_stop``)."""
    pose_stop = t_stop if pose_stop is None else pose_stop
    for kind, i in streams.events:
        if kind == "j":
            if streams.joint_t[i] > t_stop:
                break
            collector.add_joint_state(streams.joint_t[i], NAMES, streams.joint_q[i])
        elif streams.pose_t[i] <= pose_stop:
            collector.add_pose(streams.pose_t[i], streams.pose_p[i], streams.pose_q[i])


def test_capture_now() -> None:
    traj = make_trajectory(2, seed=11)
    streams = make_streams(traj)
    collector = new_collector(auto_capture=False)
    with pytest.raises(InsufficientDataError, match="no joint states"):
        collector.capture_now()
    feed_until(collector, streams, 0.3)
    with pytest.raises(InsufficientDataError, match="does not cover"):
        collector.capture_now()
    feed_until(collector, streams, DWELL + 0.3)  # moving
    with pytest.raises(SampleError, match="not still"):
        collector.capture_now()
    # stale data, judged by the streams' own stamps: the tracker stopped reporting at the
    # dwell, the joints went on into the next move; the common window is still, but it
    # is not the pose the robot reports now
    stale = new_collector(auto_capture=False)
    feed_until(stale, streams, DWELL + 0.3, pose_stop=DWELL - 0.1)
    with pytest.raises(SampleError, match=r"joint 'j\d' spread .* \(moved after the common"):
        stale.capture_now()
    feed_until(stale, streams, DWELL + 0.3)  # the tracker reports again: moving
    with pytest.raises(SampleError, match="not still"):
        stale.capture_now()
    collector = new_collector(auto_capture=False)
    feed_until(collector, streams, DWELL + MOVE + 0.9)
    assert collector.pop_samples() == []
    sample = collector.capture_now()
    single = make_trajectory(1, seed=0)
    single.targets = traj.targets[1:]
    single.dwells = [(0.0, DWELL)]
    shifted = CapturedSample(sample.theta, sample.pose, sample.stamp - DWELL - MOVE,
                             sample.joint_spread, sample.pose_spread, sample.n_joint_states,
                             sample.n_poses)
    check_samples([shifted], single)


def test_capture_now_refuses_a_lagging_stream() -> None:
    traj = make_trajectory(2, seed=12)
    streams = make_streams(traj, pose_clock=-3.0)  # offset not corrected
    collector = new_collector(auto_capture=False)
    feed(collector, streams)
    with pytest.raises(InsufficientDataError, match="pose stream is 3 s behind"):
        collector.capture_now()


def test_memory_is_bounded() -> None:
    collector = new_collector()
    q = np.zeros(4)
    for i in range(60_000):  # 60 s at 1 kHz
        collector.add_joint_state(i * 1e-3, NAMES, q)
    buffer = collector.buffers[0]
    assert buffer.capacity <= 4096 and len(buffer) <= 2 * buffer.capacity


def test_stream_buffer_grows_and_windows_are_exact() -> None:
    buffer = StreamBuffer(width=2, horizon=1.0, capacity=10, max_capacity=50_000)
    stamps = np.arange(0, 5, 1e-4)  # 10 kHz: must grow
    for t in stamps:
        buffer.append(t, np.array([t, -t]))
    got_t, got_v = buffer.window(4.2, 4.5)
    expected = stamps[(stamps >= 4.2) & (stamps <= 4.5)]
    np.testing.assert_array_equal(got_t, expected)
    np.testing.assert_array_equal(got_v[:, 1], -expected)
    assert buffer.capacity >= 10_000
    capped = StreamBuffer(width=1, horizon=1.0, capacity=10, max_capacity=100)
    for t in stamps[:1000]:
        capped.append(t, np.array([t]))
    assert len(capped) <= 200 and capped.latest()[0] == stamps[999]


def test_session_logs_resumes_and_resets(tmp_path: Path) -> None:
    traj = make_trajectory(4, seed=13)
    streams = make_streams(traj)
    path = tmp_path / "samples.csv"
    seen: list[CapturedSample] = []
    log = SampleLog(path, NAMES, "mm")
    session = CalibrationSession(NAMES, config(), log=log, prismatic_joints=("slide",),
                                 on_sample=seen.append)
    feed(session, streams)
    check_samples(seen, traj)
    status = session.status()
    assert status.samples == 4 and status.joint_states == len(streams.joint_t)
    log.close()
    on_disk = read_samples_csv(path, NAMES, length_unit="mm")
    np.testing.assert_allclose(on_disk.theta, session.samples().theta, rtol=0, atol=1e-12)

    resumed = CalibrationSession(NAMES, config(), log=SampleLog(path, NAMES, "mm"),
                                 prismatic_joints=("slide",))
    assert len(resumed.samples()) == 4
    archived = resumed.reset()
    assert archived is not None and len(read_samples_csv(archived, NAMES)) == 4
    assert len(resumed.samples()) == 0 and len(resumed.log.load()) == 0  # type: ignore[union-attr]


def test_sample_buffer_to_samples() -> None:
    buffer = SampleBuffer(NAMES)
    assert len(buffer.to_samples()) == 0
    pose = np.eye(4)
    buffer.add(CapturedSample(np.arange(4.0), pose, 1.5, 0.0, (0.0, 0.0)))
    samples = buffer.to_samples()
    assert len(buffer) == 1 and samples.stamps[0] == 1.5
    np.testing.assert_array_equal(samples.theta[0], np.arange(4.0))
    with pytest.raises(SampleError):
        buffer.add_values(np.zeros(3), pose)
    buffer.clear()
    assert len(buffer) == 0


def test_estimate_time_offset() -> None:
    traj = make_trajectory(8, seed=14)
    streams = make_streams(traj, pose_clock=-0.037)  # pose clock 37 ms behind
    offset = estimate_time_offset(streams.joint_t, streams.joint_q, streams.pose_t,
                                  streams.pose_p)
    assert offset == pytest.approx(0.037, abs=1e-3)
    with pytest.raises(InsufficientDataError):
        estimate_time_offset(streams.joint_t[:100], streams.joint_q[:100],
                             streams.pose_t[:20], streams.pose_p[:20])


def test_config_validation() -> None:
    with pytest.raises(SettingError, match="window"):
        SessionConfig(window=0.0)
    with pytest.raises(SettingError, match="max_time_offset"):
        SessionConfig(max_time_offset=1.0)
    # the error names the setting (what the node maps to its parameter), also on a change
    # of a valid config and through for_model
    for build, setting in ((lambda: replace(SessionConfig(), max_gap=-1.0), "max_gap"),
                           (lambda: SessionConfig(window=0.2, motion_check_period=0.2),
                            "motion_check_period"),
                           (lambda: SessionConfig.for_model(toy_model(), window=math.inf),
                            "window"),
                           (lambda: SessionConfig.for_model(toy_model(), joint_tol=1.0),
                            "joint_tol")):
        with pytest.raises(SettingError) as info:
            build()
        assert info.value.setting == setting and setting in str(info.value)


# -- stillness tolerances from the model's noise (SessionConfig.for_model) ---------------

PAPER_POS, PAPER_ROT = 2e-5, 2e-4  # the paper's tracker noise: m, rad


def toy_model(measurement: Measurement | None = None) -> Model:
    """A model (mm) with the test joints; "slide" is prismatic."""
    twists = [np.array([0, 0, 0, 0, 0, 1.0]), np.array([0, 0, 0, 0, 1.0, 0]),
              np.array([0, 0, 0, 1.0, 0, 0]), np.array([1.0, 0, 0, 0, 0, 0])]
    joints = tuple(Joint(name, "prismatic" if name == "slide" else "revolute", twist)
                   for name, twist in zip(NAMES, twists, strict=True))
    return Model("toy", joints, np.eye(4), length_unit="mm", measurement=measurement)


def test_for_model_takes_units_prismatic_joints_and_noise_from_the_model() -> None:
    cfg = SessionConfig.for_model(toy_model())
    assert cfg.length_scale == MM and cfg.prismatic_joints == ("slide",)
    k_pos, k_rot = still_sigmas(round(cfg.window * 1000.0))
    assert 9.5 < k_pos < 11 and 9 < k_rot < 10.5
    assert cfg.pose_still_tol_position == pytest.approx(k_pos * PAPER_POS)
    assert cfg.pose_still_tol_orientation == pytest.approx(k_rot * PAPER_ROT)
    # a precise tracker: never below the class defaults
    precise = SessionConfig.for_model(toy_model(Measurement(1e-4, 1e-6)))
    assert precise.pose_still_tol_position == SessionConfig.pose_still_tol_position
    assert precise.pose_still_tol_orientation == SessionConfig.pose_still_tol_orientation
    # overrides win, None is "not given", the window sets the readings per window
    over = SessionConfig.for_model(toy_model(), window=2.0, max_gap=None,
                                   pose_still_tol_orientation=1e-2)
    assert over.window == 2.0 and over.max_gap == SessionConfig.max_gap
    assert over.pose_still_tol_orientation == 1e-2
    assert over.pose_still_tol_position > cfg.pose_still_tol_position
    slow = SessionConfig.for_model(toy_model(), tracker_rate=50.0)
    assert 0.85 * cfg.pose_still_tol_position < slow.pose_still_tol_position \
        < cfg.pose_still_tol_position
    with pytest.raises(SettingError, match="unknown"):
        SessionConfig.for_model(toy_model(), windw=1.0)
    # the collector takes the prismatic joints from the config: 0.05 m is 50 mm
    collector = SampleCollector(NAMES, replace(cfg, auto_capture=False))
    for i in range(200):
        stamp = i * 0.005
        collector.add_joint_state(stamp, NAMES, [0.1, 0.2, 0.3, 0.05])
        collector.add_pose(stamp, [0.4, 0.0, 0.3], [0.0, 0.0, 0.0, 1.0])
    sample = collector.capture_now()
    np.testing.assert_allclose(sample.theta, [0.1, 0.2, 0.3, 50.0], rtol=1e-12)
    np.testing.assert_allclose(sample.pose[:3, 3], [400.0, 0.0, 300.0], rtol=1e-12)


def scipy_tails(k: float, n: int) -> tuple[float, float]:
    """The spread tails with scipy.special's ndtr and chndtr: the stillness module's
    formulas as they were before it stopped importing scipy.special."""
    from scipy.special import chndtr, ndtr

    from poe_calibration.core.compat import trapezoid

    x = np.linspace(-9.0, 9.0, 3601)
    phi = np.exp(-0.5 * x**2) / np.sqrt(2.0 * np.pi)
    s = np.linspace(0.0, 10.0, 2001)
    chi3 = np.sqrt(2.0 / np.pi) * s**2 * np.exp(-0.5 * s**2)
    position = n * trapezoid(phi * (ndtr(x + k) - ndtr(x)) ** (n - 1), x)
    orientation = trapezoid(chi3 * chndtr(k * k, 3, s**2) ** (n - 1), s)
    return 1.0 - min(1.0, position) ** 3, 1.0 - min(1.0, orientation)


def test_stillness_tolerances_are_scipys_without_scipy() -> None:
    """Φ, the noncentral chi_3 CDF, the spread tails and the tolerances of numpy and the
    C library equal scipy.special's, to their rounding: a tail is 1 - ∫ CDF^(n - 1), so
    it carries n - 1 times the CDFs' difference, and the tolerance that over the tail
    (1e-6 relative at most at the default false_motion of 1e-7, with SciPy 1.11's chndtr;
    2e-8 with newer ones)."""
    from scipy.special import chndtr, ndtr

    x = np.linspace(-9.0, 9.0, 7201)
    np.testing.assert_allclose(normal_upper_tail(-x), ndtr(x), rtol=8e-15, atol=0)
    np.testing.assert_allclose(normal_upper_tail(x), ndtr(-x), rtol=8e-15, atol=0)
    s = np.linspace(0.0, 10.0, 2001)
    for k in (0.0, 0.5, 1.0, 3.0, 5.0, 9.0, 9.5, 12.0, 30.0):
        # SciPy 1.11's chndtr (cdflib) is within 5e-14 of the closed form, newer ones 2e-15
        np.testing.assert_allclose(chi3_cdf(k, s), chndtr(k * k, 3, s**2), rtol=0, atol=1e-13)
    for n in (2, 25, 120, 1000):
        for k in (3.0, 6.0, 9.0):
            want = scipy_tails(k, n)
            got = position_spread_tail(k, n), orientation_spread_tail(k, n)
            # the CDFs' difference, raised to the power n - 1
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=(n - 1) * 1e-13)
    for n, false_motion in ((2, 1e-7), (25, 1e-7), (120, 1e-7), (1000, 1e-7), (120, 1e-3),
                            (120, 1e-10)):
        k_pos, k_rot = still_sigmas(n, false_motion)
        for k, which in ((k_pos, 0), (k_rot, 1)):  # bisection on scipy's tails
            lo, hi = 0.0, 40.0
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if scipy_tails(mid, n)[which] > false_motion else (lo, mid)
            # the tails agree to (n - 1) x the CDFs' difference; k to that over the tail
            assert k == pytest.approx(hi, rel=max(1e-10, (n - 1) * 1e-15 / false_motion))


def test_spread_tails_match_monte_carlo() -> None:
    rng = np.random.default_rng(20)
    n, trials = 25, 40_000
    x = rng.normal(size=(trials, n, 3))
    position = np.ptp(x, axis=1).max(axis=1)
    angle = np.linalg.norm(x - x[:, -1:, :], axis=2).max(axis=1)
    for k in (5.0, 6.0, 7.0):
        for got, tail in ((position, position_spread_tail), (angle, orientation_spread_tail)):
            expected = tail(k, n)
            assert abs(np.mean(got > k) - expected) < 4 * np.sqrt(expected / trials) + 1e-4
    k_pos, k_rot = still_sigmas(n, 1e-7)
    assert position_spread_tail(k_pos, n) == pytest.approx(1e-7, rel=1e-3)
    assert orientation_spread_tail(k_rot, n) == pytest.approx(1e-7, rel=1e-3)


@pytest.mark.parametrize("pose_period", [0.02, 0.004, 0.001])  # 50 Hz, 250 Hz, 1 kHz
def test_noisy_still_tracker_at_the_paper_noise_is_captured(pose_period: float) -> None:
    traj = make_trajectory(3, seed=21)
    traj.dwells = [(0.0, DWELL), (DWELL + MOVE, DWELL + MOVE + 10.0)]  # long: no duplicate
    traj.targets = traj.targets[:2]
    streams = make_streams(traj, seed=22, pos_noise=PAPER_POS, rot_noise=PAPER_ROT,
                           pose_period=pose_period)
    collector = SampleCollector(NAMES, SessionConfig.for_model(toy_model()))
    feed(collector, streams)
    samples = collector.pop_samples()
    assert len(samples) == 2
    for sample, (start, end) in zip(samples, traj.dwells, strict=True):
        assert start + 0.5 <= sample.stamp + 0.25 + 0.03 and sample.stamp <= end
    # the fixed defaults never see this tracker still
    strict = new_collector()
    feed(strict, streams)
    assert strict.pop_samples() == []


def drifting(traj: Trajectory, streams: Streams, velocity: NDArray[np.float64],
             spin: float) -> Streams:
    """The tracker readings drift (m/s, rad/s about z) during the second dwell only."""
    start = traj.dwells[1][0]
    age = np.clip(streams.pose_t - start, 0.0, None)
    position = streams.pose_p + age[:, None] * velocity
    rotation = Rotation.from_rotvec(np.outer(age * spin, [0, 0, 1])) * \
        Rotation.from_quat(streams.pose_q)
    return Streams(streams.joint_t, streams.joint_q, streams.pose_t, position,
                   rotation.as_quat(), streams.events)


@pytest.mark.parametrize(("velocity", "spin"), [(1e-3, 0.0), (0.0, 8e-3)])
def test_slow_tool_motion_is_not_captured(velocity: float, spin: float) -> None:
    """Joints still, tracker moving 1 mm/s (or 8 mrad/s): twice the tolerance per window."""
    traj = make_trajectory(2, seed=23)
    traj.dwells = [(0.0, DWELL), (DWELL + MOVE, DWELL + MOVE + 4.0)]
    streams = make_streams(traj, seed=24, pos_noise=PAPER_POS, rot_noise=PAPER_ROT)
    streams = drifting(traj, streams, np.array([velocity, 0.0, 0.0]), spin)
    collector = SampleCollector(NAMES, SessionConfig.for_model(toy_model()))
    feed(collector, streams)
    samples = collector.pop_samples()
    assert len(samples) == 1 and samples[0].stamp <= DWELL  # the first dwell only


def test_slow_joint_motion_is_not_captured() -> None:
    """The robot creeps (2 x joint_still_tol per window): no sample while it moves."""
    traj = make_trajectory(1, seed=25)
    traj.dwells = [(0.0, 4.0)]
    streams = make_streams(traj, seed=26, pos_noise=PAPER_POS, rot_noise=PAPER_ROT)
    creep = 2 * 1e-4 / 0.5  # rad/s
    streams.joint_q[:, 0] += creep * streams.joint_t
    position, rotation = fake_fk(traj.joints(streams.pose_t) + np.outer(
        creep * streams.pose_t, [1, 0, 0, 0]))
    rng = np.random.default_rng(27)
    streams.pose_p = position + rng.normal(0, PAPER_POS, position.shape)
    streams.pose_q = (Rotation.from_rotvec(rng.normal(0, PAPER_ROT, (len(position), 3)))
                      * rotation).as_quat()
    collector = SampleCollector(NAMES, SessionConfig.for_model(toy_model()))
    feed(collector, streams)
    assert collector.pop_samples() == []


# -- clock jumps --------------------------------------------------------------------------


def test_clock_jump_back_clears_the_streams_in_the_session() -> None:
    traj = make_trajectory(4, seed=28)
    streams = make_streams(traj, seed=29)
    jump_at, shift = 2 * (DWELL + MOVE) - 0.3, 50.0  # during the second move
    streams.joint_t = np.where(streams.joint_t >= jump_at, streams.joint_t - shift,
                               streams.joint_t)
    streams.pose_t = np.where(streams.pose_t >= jump_at, streams.pose_t - shift,
                              streams.pose_t)
    jumped: list[str] = []
    session = CalibrationSession(NAMES, config(), prismatic_joints=("slide",),
                                 on_clock_jump=jumped.append)
    seen: list[CapturedSample] = []
    session.on_sample = seen.append
    for kind, i in streams.events:
        if kind == "j":
            session.add_joint_state(streams.joint_t[i], NAMES, streams.joint_q[i])
        else:
            session.add_pose(streams.pose_t[i], streams.pose_p[i], streams.pose_q[i])
    status = session.status()
    assert status.clock_jumps == 1 and session.collector.clock_jumps == 1
    assert jumped == ["joint_state"]  # 1 kHz joints reach 50 late stamps first
    # 50 joint states (50 ms) and the poses among them dropped, then both streams restart
    assert 50 + 5 <= status.rejected["out_of_order"] <= 50 + 15
    assert len(seen) == 4  # the dwells after the jump are captured too


def test_clock_jump_needs_consecutive_late_stamps_and_can_be_disabled() -> None:
    q, pose_p, pose_q = np.zeros(4), np.zeros(3), np.array([0, 0, 0, 1.0])
    for limit, late, expect in ((50, 49, 0), (50, 50, 1), (0, 500, 0), (3, 3, 1)):
        collector = SampleCollector(NAMES, config(clock_jump_messages=limit))
        collector.add_joint_state(10.0, NAMES, q)
        collector.add_pose(10.0, pose_p, pose_q)
        for _ in range(late):
            assert collector.add_joint_state(1.0, NAMES, q) == "out_of_order"
        assert collector.clock_jumps == expect, (limit, late)
    collector = SampleCollector(NAMES, config(clock_jump_messages=5))
    collector.add_joint_state(10.0, NAMES, q)
    for _ in range(3):  # an accepted stamp in between restarts the count
        for _ in range(4):
            collector.add_joint_state(1.0, NAMES, q)
        collector.add_joint_state(10.0, NAMES, q)
    assert collector.clock_jumps == 0
    for _ in range(4):  # the other stream's late stamps count separately
        collector.add_pose(1.0, pose_p, pose_q)
        collector.add_joint_state(1.0, NAMES, q)
    collector.add_pose(10.0, pose_p, pose_q)
    assert collector.clock_jumps == 0
    with pytest.raises(SettingError, match="clock_jump_messages"):
        SessionConfig(clock_jump_messages=-1)


# -- evaluation schedule ------------------------------------------------------------------


def feed_evaluating_every_message(collector: SampleCollector, streams: Streams) -> None:
    """Reference: stillness evaluated at every message (no skipping, no period)."""
    for kind, i in streams.events:
        if kind == "j":
            collector.add_joint_state(streams.joint_t[i], NAMES, streams.joint_q[i])
        else:
            collector.add_pose(streams.pose_t[i], streams.pose_p[i], streams.pose_q[i])
        collector.evaluate()


def test_skipped_evaluations_capture_the_same_dwells() -> None:
    traj = make_trajectory(4, seed=30)
    streams = make_streams(traj, seed=31, pose_latency=0.03)
    fast, reference = new_collector(), new_collector()
    feed(fast, streams)
    feed_evaluating_every_message(reference, streams)
    got, want = fast.pop_samples(), reference.pop_samples()
    check_samples(got, traj)
    check_samples(want, traj)
    for a, b in zip(got, want, strict=True):  # at most one eval_period (+1 pose) later
        assert 0 <= a.stamp - b.stamp <= fast.config.eval_period + 0.004 + 1e-9
    messages = len(streams.events)
    assert fast.evaluations < 0.05 * messages < 0.9 * messages < reference.evaluations


def test_cost_grows_with_stream_time_not_with_messages() -> None:
    """The per-message work is O(1): stillness is evaluated per stream time (at most once
    per eval_period while armed, per motion_check_period while disarmed), so 4x the
    message rate over the same dwell costs no more evaluations (speed itself:
    benchmarks/replay_speed.py)."""
    evaluations, buffered, messages = [], [], []
    for rate in (250.0, 1000.0):  # joint states per second; poses at a quarter
        collector = new_collector()
        names = [*NAMES, "gripper"]
        positions = [0.1, 0.2, 0.3, 0.04, 0.0]
        pose_p, pose_q = np.array([0.5, 0.1, 0.3]), np.array([0.0, 0.0, 0.0, 1.0])
        count = round(20.0 * rate)  # a 20 s dwell
        for i in range(count):
            t = i / rate
            collector.add_joint_state(t, names, positions)
            if i % 4 == 0:
                collector.add_pose(t, pose_p, pose_q)
        assert len(collector.pop_samples()) == 1  # one dwell, one sample
        evaluations.append(collector.evaluations)
        messages.append(count * 1.25)
        buffered.append(max(len(b) for b in collector.buffers))
    cfg = SessionConfig()
    # armed until the first full window (about window / eval_period), then disarmed: a
    # bound in stream time, whatever the rate
    bound = cfg.window / cfg.eval_period + 20.0 / cfg.motion_check_period + 10
    assert max(evaluations) <= bound, evaluations
    assert evaluations[1] < 0.02 * messages[1], evaluations
    # memory: a bounded horizon of rows, proportional to the rate
    horizon = 2 * cfg.window + cfg.max_time_offset + 0.1
    assert buffered[1] <= 2 * horizon * 1000.0 + 8
