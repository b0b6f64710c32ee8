"""Tests of the sample CSV format and the crash-safe SampleLog."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.errors import SampleError
from poe_calibration.io.sample_log import SampleLog
from poe_calibration.io.samples_csv import read_samples_csv, write_samples_csv

NAMES = ("shoulder", "elbow", "wrist")
HEADER = "shoulder,elbow,wrist,x,y,z,qx,qy,qz,qw"


def random_samples(m: int, seed: int = 0, stamps: bool = True) -> Samples:
    """m random samples: joints in [-pi, pi], poses with random rotations, mm translations."""
    rng = np.random.default_rng(seed)
    poses = np.tile(np.eye(4), (m, 1, 1))
    poses[:, :3, :3] = Rotation.random(m, random_state=rng).as_matrix()
    poses[:, :3, 3] = rng.uniform(-800, 800, (m, 3))
    return Samples(NAMES, rng.uniform(-np.pi, np.pi, (m, 3)), poses,
                   rng.uniform(0, 1e4, m) if stamps else None)


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.csv"
    path.write_text(textwrap.dedent(text).lstrip("\n"))
    return path


def test_round_trip_exact(tmp_path: Path) -> None:
    samples = random_samples(50)
    path = tmp_path / "rt.csv"
    write_samples_csv(path, samples, "mm")
    first = path.read_text().splitlines()[0]
    assert first.startswith("#") and "length unit: mm" in first
    back = read_samples_csv(path, NAMES, length_unit="mm")
    assert back.joint_names == NAMES
    np.testing.assert_allclose(back.theta, samples.theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.poses, samples.poses, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(back.stamps, samples.stamps)


def test_round_trip_without_stamps(tmp_path: Path) -> None:
    samples = random_samples(5, stamps=False)
    path = tmp_path / "rt.csv"
    write_samples_csv(path, samples, "m")
    assert path.read_text().splitlines()[1] == HEADER
    back = read_samples_csv(path, NAMES)
    assert np.isnan(back.stamps).all()
    np.testing.assert_allclose(back.poses, samples.poses, rtol=0, atol=1e-12)


def test_columns_any_order_and_comments(tmp_path: Path) -> None:
    s = np.sqrt(0.5)
    path = write(tmp_path, f"""
        # a comment
        qw,z,wrist,stamp,x,elbow,qx,y,qz,shoulder,qy

        {s},3,0.3,7.5,1,0.2,0,2,{s},0.1,0
        # trailing comment
        """)
    samples = read_samples_csv(path, NAMES)
    np.testing.assert_allclose(samples.theta, [[0.1, 0.2, 0.3]])
    np.testing.assert_allclose(samples.poses[0, :3, 3], [1, 2, 3])
    np.testing.assert_allclose(samples.poses[0, :3, :3], Rotation.from_rotvec(
        [0, 0, np.pi / 2]).as_matrix(), atol=1e-12)
    assert samples.stamps[0] == 7.5


def test_quaternion_slightly_off_is_normalised(tmp_path: Path) -> None:
    path = write(tmp_path, f"""
        {HEADER}
        0,0,0,0,0,0,0,0,0,1.0005
        """)
    rot = read_samples_csv(path, NAMES).poses[0, :3, :3]
    np.testing.assert_allclose(rot, np.eye(3), atol=1e-12)


@pytest.mark.parametrize(("body", "where", "words"), [
    ("shoulder,elbow,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,0,1\n", ":1", ["'wrist'", "expected"]),
    ("shoulder,elbow,wrist,x,y,qx,qy,qz,qw\n0,0,0,0,0,0,0,0,1\n", ":1", ["'z'"]),
    (HEADER + ",gripper\n0,0,0,0,0,0,0,0,0,1,0\n", ":1", ["unknown", "gripper"]),
    (HEADER + "\n0,0,0,0,0,0,0,0,0,1\n0,abc,0,0,0,0,0,0,0,1\n", ":3", ["'elbow'", "abc"]),
    (HEADER + "\n0,0,0,0,0,0,0,0,0,1\n0,0,0,nan,0,0,0,0,0,1\n", ":3", ["'x'", "finite"]),
    (HEADER + "\n0,0,0,0,0,inf,0,0,0,1\n", ":2", ["'z'", "finite"]),
    (HEADER + "\n0,0,0,0,0,0,0,0,0,1.1\n", ":2", ["norm 1.1"]),
    (HEADER + "\n0,0,0,0,0,0,0,0,1\n", ":2", ["fields"]),
    (HEADER + "\n0,0,0,0,0,0,,0,0,1\n", ":2", ["'qx'"]),
    ("# only a comment\n", "s.csv", ["empty", "no header"]),
    ("", "s.csv", ["empty"]),
    (HEADER + "\n", "s.csv", ["empty", "no sample rows"]),
])
def test_errors_name_line_and_column(tmp_path: Path, body: str, where: str,
                                     words: list[str]) -> None:
    path = tmp_path / "s.csv"
    path.write_text(body)
    with pytest.raises(SampleError) as info:
        read_samples_csv(path, NAMES)
    message = str(info.value)
    assert info.value.source is not None and info.value.source.endswith(where)
    for word in words:
        assert word in message


def test_unit_mismatch(tmp_path: Path) -> None:
    path = tmp_path / "u.csv"
    write_samples_csv(path, random_samples(2), "mm")
    with pytest.raises(SampleError, match="length unit 'mm'"):
        read_samples_csv(path, NAMES, length_unit="m")


def test_large_file_round_trips(tmp_path: Path) -> None:
    """100,000 rows read back exactly (speed: benchmarks/samples_csv_speed.py)."""
    samples = random_samples(100_000)
    path = tmp_path / "big.csv"
    write_samples_csv(path, samples, "mm")
    back = read_samples_csv(path, NAMES)
    assert len(back) == 100_000
    np.testing.assert_array_equal(back.theta, samples.theta)
    np.testing.assert_array_equal(back.stamps, samples.stamps)
    np.testing.assert_allclose(back.poses, samples.poses, rtol=0, atol=1e-15)


def test_log_append_resume_and_header_check(tmp_path: Path) -> None:
    samples = random_samples(6)
    path = tmp_path / "log.csv"
    with SampleLog(path, NAMES, "mm") as log:
        assert len(log.load()) == 0
        for i in range(3):
            log.append(samples.theta[i], samples.poses[i], samples.stamps[i])
    with SampleLog(path, NAMES, "mm") as log:  # resume
        assert len(log.load()) == 3
        for i in range(3, 6):
            log.append(samples.theta[i], samples.poses[i], samples.stamps[i])
        back = log.load()
    np.testing.assert_allclose(back.theta, samples.theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back.poses, samples.poses, rtol=0, atol=1e-12)
    with pytest.raises(SampleError, match="header"):
        SampleLog(path, ("a", "b", "c"), "mm")
    with pytest.raises(SampleError, match="length unit"):
        SampleLog(path, NAMES, "m")


def test_log_rejects_bad_rows(tmp_path: Path) -> None:
    log = SampleLog(tmp_path / "log.csv", NAMES, "mm")
    with pytest.raises(SampleError, match="theta"):
        log.append(np.zeros(2), np.eye(4), 0.0)
    with pytest.raises(SampleError, match="NaN"):
        log.append([0, np.nan, 0], np.eye(4), 0.0)
    with pytest.raises(SampleError, match="rotation"):
        log.append(np.zeros(3), np.diag([2.0, 1, 1, 1]), 0.0)
    assert len(log.load()) == 0


def test_rotate_never_deletes(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    log = SampleLog(path, NAMES, "mm")
    log.append(np.zeros(3), np.eye(4), 1.0)
    (tmp_path / "log.1.csv").write_text("someone else's file\n")
    archived = log.rotate()
    assert archived == tmp_path / "log.2.csv"
    assert (tmp_path / "log.1.csv").read_text() == "someone else's file\n"
    assert len(read_samples_csv(archived, NAMES)) == 1
    assert len(log.load()) == 0
    log.append(np.ones(3), np.eye(4), 2.0)
    second = log.rotate()
    assert second == tmp_path / "log.3.csv"
    assert len(read_samples_csv(second, NAMES)) == 1
    assert len(read_samples_csv(archived, NAMES)) == 1
    log.close()


def test_log_survives_sigkill(tmp_path: Path) -> None:
    path = tmp_path / "killed.csv"
    rows = 200
    script = textwrap.dedent(f"""
        import os, signal
        import numpy as np
        from poe_calibration.io.sample_log import SampleLog
        log = SampleLog({str(path)!r}, {NAMES!r}, "mm")
        for i in range({rows}):
            pose = np.eye(4)
            pose[:3, 3] = [i, 2 * i, 3 * i]
            log.append([i * 0.001, 0.5, -0.5], pose, float(i))
        os.kill(os.getpid(), signal.SIGKILL)
        """)
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    result = subprocess.run([sys.executable, "-c", script], env=env, check=False,
                            capture_output=True, timeout=60)
    assert result.returncode == -9, result.stderr.decode()
    samples = SampleLog(path, NAMES, "mm").load()
    assert len(samples) == rows
    np.testing.assert_allclose(samples.theta[:, 0], np.arange(rows) * 0.001, atol=1e-15)
    np.testing.assert_allclose(samples.poses[:, 2, 3], 3 * np.arange(rows))
    np.testing.assert_array_equal(samples.stamps, np.arange(rows))
