"""Replay of a laser-tracker bag: JointState + PointStamped of the tool's targets, written
with rosbags' own Writer; the replay identifies kinematics and targets."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from test_bags import _joint_state

from poe_calibration.core.fit.fit import fit
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, Target, random_theta
from poe_calibration.errors import BagError
from poe_calibration.io.bags import JOINT_STATE, POINT_STAMPED, replay_bag
from poe_calibration.io.cdr import PointStampedDecoder
from poe_calibration.io.model_yaml import load_model

TS = get_typestore(Stores.ROS2_JAZZY)
CONFIG = Path(__file__).resolve().parents[1] / "config" / "paper_6dof"


def with_targets(model: Model, shift: float) -> Model:
    return replace(model, targets=tuple(
        Target(f"T{i}", np.array([30.0 * i, -20.0 + 10 * i, 40.0 + 5 * i]) + shift)
        for i in range(3)))


def _point(sec: int, nanosec: int, frame: str, xyz: np.ndarray) -> bytes:
    types = TS.types
    msg = types[POINT_STAMPED](header=types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame),
        point=types["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]))
    return bytes(TS.serialize_cdr(msg, POINT_STAMPED))


def point_bag(path: Path, truth: Model, theta: np.ndarray, rng: np.random.Generator,
              frame: str | None = None) -> None:
    """Dwells of 1.2 s (joints 100 Hz, points 50 Hz, 2 µm noise), one target per dwell in
    turn, named in frame_id (or ``frame`` for all)."""
    chain = Chain.from_model(truth)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        jc = writer.add_connection("/joint_states", JOINT_STATE, typestore=TS)
        pc = writer.add_connection("/tracker/point", POINT_STAMPED, typestore=TS)
        for k, row in enumerate(theta):
            marker = k % len(truth.targets)
            x = chain.points(row[None], np.array([marker]))[0][0] * truth.metres_per_unit
            for i in range(170):
                now = 100.0 + 1.7 * k + i / 100
                prev = theta[k - 1] if k else row
                q = prev + (row - prev) * min(1.0, i / 50)
                sec, ns = int(now), round((now - int(now)) * 1e9)
                log = round(now * 1e9)
                writer.write(jc, log, _joint_state(sec, ns, "base", list(truth.joint_names),
                                                   list(q)))
                if i % 2 == 0 and i >= 50:
                    noisy = x + rng.normal(0, 2e-6, 3)
                    writer.write(pc, log + 1000, _point(sec, ns, frame or truth.targets[
                        marker].name, noisy))


def test_point_decoder_matches_rosbags() -> None:
    raw = _point(3, 4, "T1", np.array([0.1, -0.2, 0.3]))
    sec, nsec, frame, values = PointStampedDecoder()(raw)
    msg = TS.deserialize_cdr(raw, POINT_STAMPED)
    assert (sec, nsec, frame) == (3, 4, "T1")
    assert values == (msg.point.x, msg.point.y, msg.point.z, 0.0, 0.0, 0.0, 1.0)


def test_point_bag_replays_to_the_truth(tmp_path: Path) -> None:
    nominal = with_targets(load_model(CONFIG / "nominal.yaml"), 0.0)
    truth = with_targets(load_model(CONFIG / "strict.yaml"), 0.4)
    rng = np.random.default_rng(5)
    theta = random_theta(truth, 45, rng)
    point_bag(tmp_path / "points", truth, theta, rng)
    out = replay_bag(tmp_path / "points", nominal, pose_topic="/tracker/point")
    assert len(out.samples) == 45 and out.samples.position_only
    np.testing.assert_array_equal(out.samples.markers, np.arange(45) % 3)
    res = fit(nominal, out.samples)
    check = random_theta(truth, 200, np.random.default_rng(6))
    markers = np.arange(200) % 3
    err = np.abs(Chain.from_model(res.model).points(check, markers)[0]
                 - Chain.from_model(truth).points(check, markers)[0]).max()
    assert err < 0.01  # mm: micrometres, from 2 µm tracker noise
    with pytest.raises(BagError, match="no targets section"):
        replay_bag(tmp_path / "points", load_model(CONFIG / "nominal.yaml"),
                   pose_topic="/tracker/point")


def test_unnamed_points_take_point_target(tmp_path: Path) -> None:
    nominal = with_targets(load_model(CONFIG / "nominal.yaml"), 0.0)
    truth = replace(with_targets(load_model(CONFIG / "strict.yaml"), 0.4),
                    targets=with_targets(load_model(CONFIG / "strict.yaml"), 0.4).targets[:1])
    rng = np.random.default_rng(7)
    point_bag(tmp_path / "p", truth, random_theta(truth, 12, rng), rng, frame="tracker")
    out = replay_bag(tmp_path / "p", nominal, pose_topic="/tracker/point")
    assert len(out.samples) == 0 and out.stats.rejected["unknown_target"] > 0
    out = replay_bag(tmp_path / "p", nominal, pose_topic="/tracker/point", point_target="T0")
    assert len(out.samples) == 12 and set(out.samples.markers.tolist()) == {0}


def test_replay_command_on_a_point_bag(tmp_path: Path) -> None:
    """The replay command: points in, RESULT.yaml with targets and the samples CSV out."""
    from conftest import run_cli

    from poe_calibration.io.model_yaml import save_model
    from poe_calibration.io.samples_csv import read_samples_csv

    nominal = with_targets(load_model(CONFIG / "nominal.yaml"), 0.0)
    truth = with_targets(load_model(CONFIG / "strict.yaml"), 0.4)
    rng = np.random.default_rng(9)
    point_bag(tmp_path / "points", truth, random_theta(truth, 45, rng), rng)
    save_model(tmp_path / "nominal.yaml", nominal)
    proc = run_cli("replay", tmp_path / "points", tmp_path / "nominal.yaml",
                   "--pose-topic", "/tracker/point", "--output", tmp_path / "r.yaml",
                   "--samples-out", tmp_path / "s.csv")
    assert proc.returncode == 0, proc.stderr
    result = load_model(tmp_path / "r.yaml")
    assert [t.name for t in result.targets] == ["T0", "T1", "T2"]
    # targets are in the (fixed, nominal) tool frame: compare what the models predict
    check = random_theta(truth, 200, np.random.default_rng(10))
    markers = np.arange(200) % 3
    err = np.abs(Chain.from_model(result).points(check, markers)[0]
                 - Chain.from_model(truth).points(check, markers)[0]).max()
    assert err < 0.01  # mm
    back = read_samples_csv(tmp_path / "s.csv", nominal.joint_names,
                            target_names=["T0", "T1", "T2"])
    assert len(back) == 45 and back.position_only
