"""Bag reading, decoding and recording (poe_calibration.io.bags, io.bag_writer)."""

from __future__ import annotations

import shutil
import tracemalloc
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from poe_calibration.errors import BagError
from poe_calibration.io.bag_writer import BagRecorder
from poe_calibration.io.bags import JOINT_STATE, POSE_STAMPED, replay_bag
from poe_calibration.io.cdr import JointStateDecoder, PoseStampedDecoder
from poe_calibration.io.model_yaml import load_model
from poe_calibration.session import SessionConfig

ROOT = Path(__file__).resolve().parents[1]
TS = get_typestore(Stores.ROS2_JAZZY)
SIX_DOF = ROOT / "config/paper_6dof/strict.yaml"


@pytest.fixture(scope="module")
def model():
    return load_model(SIX_DOF)


def _joint_state(sec: int, nanosec: int, frame: str, names: list[str],
                 position: list[float]) -> bytes:
    types = TS.types
    msg = types[JOINT_STATE](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
            frame_id=frame),
        name=names, position=np.array(position, dtype=float),
        velocity=np.array(position[:1], dtype=float), effort=np.zeros(0))
    return bytes(TS.serialize_cdr(msg, JOINT_STATE))


def _pose(sec: int, nanosec: int, frame: str, values: list[float]) -> bytes:
    types = TS.types
    pose = types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=values[0], y=values[1], z=values[2]),
        orientation=types["geometry_msgs/msg/Quaternion"](x=values[3], y=values[4],
                                                          z=values[5], w=values[6]))
    msg = types[POSE_STAMPED](header=types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame),
        pose=pose)
    return bytes(TS.serialize_cdr(msg, POSE_STAMPED))


# -- decoders -----------------------------------------------------------------------------


@pytest.mark.parametrize("frame", ["", "a", "ab", "abc", "base_link", "tracker_frame_1"])
def test_joint_state_decoder_matches_rosbags(frame: str) -> None:
    rng = np.random.default_rng(len(frame))
    decode = JointStateDecoder()
    for names in (["j"], ["joint_1", "joint_22", "j3"], ["a" * k for k in range(1, 8)], []):
        position = list(rng.normal(size=len(names)))
        raw = _joint_state(17, 123_456_789, frame, names, position)
        for _ in range(2):  # second call: the cached name list
            sec, nanosec, got_names, got = decode(raw)
            ref = TS.deserialize_cdr(raw, JOINT_STATE)
            assert (sec, nanosec) == (ref.header.stamp.sec, ref.header.stamp.nanosec)
            assert got_names == tuple(ref.name)
            np.testing.assert_array_equal(got, ref.position)


@pytest.mark.parametrize("frame", ["", "a", "ab", "abc", "abcd", "tracker"])
def test_pose_decoder_matches_rosbags(frame: str) -> None:
    values = [0.1, -0.2, 0.3, 0.0, 0.6, 0.0, 0.8]
    raw = _pose(5, 6, frame, values)
    sec, nanosec, got = PoseStampedDecoder()(raw)
    assert (sec, nanosec) == (5, 6)
    assert list(got) == values


def test_big_endian_falls_back_to_the_generic_decoder() -> None:
    raw = _joint_state(1, 2, "f", ["a", "b"], [1.0, 2.0])
    msg = TS.deserialize_cdr(raw, JOINT_STATE)
    big = bytes(TS.serialize_cdr(msg, JOINT_STATE, little_endian=False))
    decode = JointStateDecoder(lambda b: TS.deserialize_cdr(b, JOINT_STATE))
    sec, nanosec, names, position = decode(big)
    assert (sec, nanosec, names) == (1, 2, ("a", "b"))
    np.testing.assert_array_equal(position, [1.0, 2.0])


# -- reading bags written by rosbags' own writer ------------------------------------------


def _dwell_bag(path: Path, model, *, joint_topic: str, pose_topic: str,
               theta: np.ndarray, zero_pose_stamps: bool = False,
               stamp_shift: list[float] | None = None) -> np.ndarray:
    """A bag written directly with rosbags' Writer: still dwells at ``theta`` rows (1.2 s
    each, joints at 100 Hz with an extra joint first, poses at 50 Hz), 0.5 s moves
    between them. Returns the true tool poses (model units) of the dwells."""
    from poe_calibration.core.model.kinematics import Chain

    chain = Chain.from_model(model)
    truth = chain.forward(theta)
    names = ["gripper", *reversed(model.joint_names)]
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    shifts = stamp_shift or [0.0] * len(theta)
    with writer:
        jc = writer.add_connection(joint_topic, JOINT_STATE, typestore=TS)
        pc = writer.add_connection(pose_topic, POSE_STAMPED, typestore=TS)
        t = 100.0
        messages = []
        for k, row in enumerate(theta):
            log0 = 100.0 + 1.7 * k  # receive times keep increasing; stamps may jump
            t += shifts[k]
            start = t
            prev = theta[k - 1] if k else row
            for i in range(int(1.7 * 100)):
                now = start + i / 100
                s = min(1.0, i / 50)  # 0.5 s linear move, then dwell
                q = prev + (row - prev) * s
                sec, ns = int(now), round((now - int(now)) * 1e9)
                log_ns = round((log0 + i / 100) * 1e9)
                messages.append((log_ns, jc, _joint_state(
                    sec, ns, "base", names, [0.0, *reversed(list(q))])))
                if i % 2 == 0:
                    g = chain.forward(q[None])[0]
                    quat = Rotation.from_matrix(g[:3, :3]).as_quat()
                    pos = g[:3, 3] * model.metres_per_unit
                    ps, pns = (0, 0) if zero_pose_stamps else (sec, ns)
                    messages.append((log_ns + 1000, pc,
                                     _pose(ps, pns, "tracker", [*pos, *quat])))
            t = start + 1.7
        for log_ns, conn, raw in sorted(messages, key=lambda m: m[0]):
            writer.write(conn, log_ns, raw)
    return truth


def test_rosbags_writer_bag_with_remapped_topics(tmp_path: Path, model) -> None:
    theta = np.array([[0.1, 0.2, -0.3, 0.4, 0.5, -0.6], [0.3, -0.1, 0.2, -0.5, 0.4, 0.7],
                      [-0.4, 0.3, 0.1, 0.9, -0.8, 0.2]])
    bag = tmp_path / "remapped"
    truth = _dwell_bag(bag, model, joint_topic="/robot/joint_states",
                       pose_topic="/vicon/tool_pose", theta=theta)
    with pytest.raises(BagError, match=r"no tracker topic '/tracker/pose'.*/vicon/tool_pose"):
        replay_bag(bag, model, joint_topic="/robot/joint_states")
    out = replay_bag(bag, model, joint_topic="/robot/joint_states",
                     pose_topic="/vicon/tool_pose")
    assert len(out.samples) == 3
    np.testing.assert_allclose(out.samples.theta, theta, atol=1e-12)
    np.testing.assert_allclose(out.samples.poses, truth, atol=1e-9)
    assert out.stats.missed_dwells == []


def test_dwells_without_a_sample_carry_the_collectors_reason(mb: ModuleType, tmp_path: Path,
                                                            model) -> None:
    """The replay's diagnosis names, per dwell without a sample, the collector's own
    reason for the dwell's last window (the capture's spreads, tolerances and coverage)."""
    noisy = tmp_path / "noisy"  # 1 mm tracker noise: never still at the model's tolerance
    mb.write_bag(noisy, model, mb.SimSpec(dwells=4, seed=6, sigma_position=1e-3))
    out = replay_bag(noisy, model)
    assert len(out.samples) == 0 and out.stats.dwells == 4
    assert [m.reason.split(" > ")[0].split(" spread")[0] for m in out.stats.missed_dwells] \
        == ["tool position"] * 4
    tol = out.config.pose_still_tol_position
    assert all(f"> pose_still_tol_position {tol:g} m" in m.reason
               for m in out.stats.missed_dwells)
    gappy = tmp_path / "gappy"  # joint states at 100 Hz, a 5 ms max_gap: never covered
    mb.write_bag(gappy, model, mb.SimSpec(dwells=3, seed=7))
    strict = replay_bag(gappy, model, config=SessionConfig.for_model(model, max_gap=0.005))
    assert len(strict.samples) == 0 and len(strict.stats.missed_dwells) == 3
    assert all(m.reason.startswith("joint-state stream does not cover the last 0.5 s: a ")
               and "max_gap 0.005 s" in m.reason for m in strict.stats.missed_dwells)
    clean = replay_bag(gappy, model)  # the same bag at the default settings: every dwell
    assert len(clean.samples) == clean.stats.dwells == 3 and clean.stats.missed_dwells == []


def test_zero_header_stamps_fall_back_to_log_time(tmp_path: Path, model) -> None:
    theta = np.array([[0.1, 0.2, -0.3, 0.4, 0.5, -0.6], [0.3, -0.1, 0.2, -0.5, 0.4, 0.7]])
    bag = tmp_path / "zero"
    _dwell_bag(bag, model, joint_topic="/joint_states", pose_topic="/tracker/pose",
               theta=theta, zero_pose_stamps=True)
    out = replay_bag(bag, model)
    assert out.stats.log_time_stamps == out.stats.pose_messages
    assert len(out.samples) == 2


def test_clock_jump_clears_the_streams(tmp_path: Path, model) -> None:
    theta = np.array([[0.1, 0.2, -0.3, 0.4, 0.5, -0.6], [0.3, -0.1, 0.2, -0.5, 0.4, 0.7],
                      [-0.4, 0.3, 0.1, 0.9, -0.8, 0.2], [0.2, 0.2, 0.2, 0.2, 0.2, 0.2]])
    bag = tmp_path / "jump"
    _dwell_bag(bag, model, joint_topic="/joint_states", pose_topic="/tracker/pose",
               theta=theta, stamp_shift=[0.0, 0.0, -50.0, 0.0])
    out = replay_bag(bag, model)
    assert out.stats.time_jumps == 1
    assert len(out.samples) == 4  # the dwell after the jump is captured too


def test_bare_mcap_reads_like_the_folder(mb: ModuleType, tmp_path: Path, model) -> None:
    bag = tmp_path / "sim"
    mb.write_bag(bag, model, mb.SimSpec(dwells=8, seed=2))
    folder = replay_bag(bag, model)
    bare = replay_bag(bag / "sim.mcap", model)
    assert len(folder.samples) == 8
    np.testing.assert_array_equal(folder.samples.theta, bare.samples.theta)
    np.testing.assert_array_equal(folder.samples.poses, bare.samples.poses)


def test_memory_is_flat_in_the_bag_length(mb: ModuleType, tmp_path: Path, model) -> None:
    peaks, bags = [], []
    for dwells in (40, 120):  # short moves and dwells: the length ratio is what counts
        bags.append(tmp_path / f"len{dwells}")
        mb.write_bag(bags[-1], model, mb.SimSpec(dwells=dwells, seed=3, move=0.3, dwell=0.7))
    assert len(replay_bag(bags[0], model).samples) == 40  # also warms caches (imports)
    for bag in bags:
        tracemalloc.start()
        replay_bag(bag, model)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert peaks[1] < 1.3 * peaks[0] + 200_000, peaks


# -- errors -------------------------------------------------------------------------------


def test_wrong_message_type(tmp_path: Path, model) -> None:
    bag = tmp_path / "wrongtype"
    _dwell_bag(bag, model, joint_topic="/joint_states", pose_topic="/tracker/pose",
               theta=np.zeros((1, 6)))
    with pytest.raises(BagError, match=r"'/joint_states' has message type "
                                       r"sensor_msgs/msg/JointState, expected geometry_msgs"):
        replay_bag(bag, model, pose_topic="/joint_states")


def test_missing_joint_is_named(mb: ModuleType, tmp_path: Path, model) -> None:
    bag = tmp_path / "nojoint"
    mb.write_bag(bag, model, mb.SimSpec(dwells=3, drop_joints=("joint_5",)))
    with pytest.raises(BagError, match=r"lack model joint.*joint_5"):
        replay_bag(bag, model)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # garbage floats overflow
@pytest.mark.parametrize("damage", ["truncate", "corrupt", "empty", "garbage"])
def test_damaged_files(mb: ModuleType, tmp_path: Path, model, damage: str) -> None:
    bag = tmp_path / "bag"
    mb.write_bag(bag, model, mb.SimSpec(dwells=6))
    mcap = bag / "bag.mcap"
    data = bytearray(mcap.read_bytes())
    if damage == "truncate":
        data = data[:len(data) // 2]
    elif damage == "corrupt":
        middle = len(data) // 2
        data[middle:middle + 64] = bytes(range(64))
    elif damage == "empty":
        data = bytearray()
    else:
        data = bytearray(b"not an mcap file at all" * 10)
    mcap.write_bytes(bytes(data))
    with pytest.raises(BagError, match=r"cannot read bag|malformed message"):
        replay_bag(bag, model)


def test_not_a_bag(tmp_path: Path, model) -> None:
    with pytest.raises(BagError, match="no such file"):
        replay_bag(tmp_path / "missing", model)
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(BagError, match=r"no metadata\.yaml"):
        replay_bag(tmp_path / "empty_dir", model)


# -- recording ----------------------------------------------------------------------------


def test_recorder_output_replays_identically(mb: ModuleType, tmp_path: Path, model) -> None:
    spec = mb.SimSpec(dwells=8, seed=5)
    reference = tmp_path / "reference"
    mb.write_bag(reference, model, spec)  # rosbags' Writer
    target = tmp_path / "recorded"
    with BagRecorder(target) as recorder:
        recorder.add_topic(spec.joint_topic, "sensor_msgs/msg/JointState")
        recorder.add_topic(spec.pose_topic, "geometry_msgs/PoseStamped")
        for msg in mb.simulate(model, spec):  # the bytes rosbags' serializer produced
            recorder.write(msg.topic, msg.log_time_ns, msg.data)
    assert (target / "metadata.yaml").exists()
    a, b = replay_bag(reference, model), replay_bag(target, model)
    assert len(a.samples) == 8
    assert a.stats.messages == b.stats.messages
    np.testing.assert_array_equal(a.samples.theta, b.samples.theta)
    np.testing.assert_array_equal(a.samples.poses, b.samples.poses)
    np.testing.assert_array_equal(a.samples.stamps, b.samples.stamps)


@pytest.mark.filterwarnings("ignore::DeprecationWarning:mcap_ros2.reader")
def test_recorder_file_reads_with_the_official_mcap_reader(mb: ModuleType, tmp_path: Path,
                                                           model) -> None:
    from mcap_ros2.reader import read_ros2_messages

    spec = mb.SimSpec(dwells=2, seed=5)
    target = tmp_path / "x"
    with BagRecorder(target) as recorder:
        recorder.add_topic(spec.joint_topic, JOINT_STATE)
        recorder.add_topic(spec.pose_topic, POSE_STAMPED)
        for msg in mb.simulate(model, spec):
            recorder.write(msg.topic, msg.log_time_ns, msg.data)
    decoded = list(read_ros2_messages(str(target / "x.mcap")))
    assert len(decoded) == recorder.message_count
    first_joint = next(m for m in decoded if m.channel.topic == spec.joint_topic)
    assert list(first_joint.ros_msg.name) == list(model.joint_names)


def test_recorder_refuses_misuse(tmp_path: Path) -> None:
    recorder = BagRecorder(tmp_path / "r")
    with pytest.raises(BagError, match="not added"):
        recorder.write("/x", 1, b"")
    with pytest.raises(BagError, match="unknown message type"):
        recorder.add_topic("/x", "no_pkg/msg/Nothing")
    recorder.close()
    recorder.close()  # idempotent
    with pytest.raises(BagError, match="exists already"):
        BagRecorder(tmp_path / "r")
    with pytest.raises(BagError, match="is a folder"):
        BagRecorder(tmp_path / "bare.mcap")


def test_session_config_for_raises_pose_tolerances_to_the_noise(model) -> None:
    cfg = SessionConfig.for_model(model)
    assert cfg.length_scale == 1e-3
    # noise-derived: well above the paper's noise (0.02 mm, 0.0002 rad) times 8
    assert 8 * 0.02e-3 < cfg.pose_still_tol_position < 15 * 0.02e-3
    assert 8 * 0.0002 < cfg.pose_still_tol_orientation < 15 * 0.0002
    assert SessionConfig.for_model(model, window=0.7, max_gap=None).window == 0.7


def test_bundled_bags_are_small_and_regenerate_identically(mb: ModuleType,
                                                           tmp_path: Path) -> None:
    """Same messages (joint states byte for byte; poses to round-off of the forward
    kinematics, which may change in the last bit with the core's arithmetic)."""
    from rosbags.highlevel import AnyReader

    total = sum(f.stat().st_size for f in (ROOT / "bags").rglob("*.mcap"))
    assert total < 4e6
    name = "paper_scara_session"
    model_file, spec = mb.BUNDLED[name]
    mb.write_bag(tmp_path / name, load_model(ROOT / model_file), spec)
    pose = PoseStampedDecoder()
    with (AnyReader([tmp_path / name]) as new, AnyReader([ROOT / "bags" / name]) as old):
        pairs = zip(new.messages(), old.messages(), strict=True)
        for (c1, t1, raw1), (c2, t2, raw2) in pairs:
            assert (c1.topic, t1) == (c2.topic, t2)
            if c1.msgtype == JOINT_STATE:
                assert raw1 == raw2
            else:
                a, b = pose(raw1), pose(raw2)
                assert a[:2] == b[:2]
                np.testing.assert_allclose(a[2], b[2], rtol=0, atol=1e-12)
    shutil.rmtree(tmp_path / name)
