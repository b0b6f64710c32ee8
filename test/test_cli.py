"""`poe-calibrate` as a user runs it: its main() in this process (``conftest.run_cli``),
and the installed console script as a subprocess for exit codes and tracebacks."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIG, paper, run_cli

from poe_calibration.core.planning.simulate import Setup, simulated_samples
from poe_calibration.io.samples_csv import read_samples_csv, write_samples_csv

EXE = shutil.which("poe-calibrate", path=str(Path(sys.executable).parent)) or "poe-calibrate"
NOMINAL = str(CONFIG / "paper_6dof" / "nominal.yaml")
STRICT = str(CONFIG / "paper_6dof" / "strict.yaml")


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return run_cli(*args, cwd=cwd)


def console_script(*args: str) -> subprocess.CompletedProcess[str]:
    """The installed ``poe-calibrate`` as a subprocess."""
    return subprocess.run([EXE, *args], capture_output=True, text=True,
                          env=os.environ | {"PYTHONWARNINGS": "ignore"}, timeout=300)


def assert_clean_error(proc: subprocess.CompletedProcess[str], *fragments: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    for f in fragments:
        assert f in proc.stderr, proc.stderr


@pytest.fixture(scope="module")
def session_csv(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Calibration and held-out samples of the strict 6-DoF robot, as CSV files."""
    folder = tmp_path_factory.mktemp("cli")
    nominal, strict = paper("6dof", "nominal"), paper("6dof", "strict")
    rng = np.random.default_rng(21)
    calib = simulated_samples(Setup(nominal, strict), rng)
    held = simulated_samples(Setup(nominal, strict, calibration_poses=200), rng)
    write_samples_csv(folder / "calib.csv", calib, "mm")
    write_samples_csv(folder / "held.csv", held, "mm")
    return folder / "calib.csv", folder / "held.csv"


def test_identifiability_json_holds_the_rank_and_the_formula() -> None:
    proc = cli("identifiability", NOMINAL, "--samples", "40", "--json")
    data = json.loads(proc.stdout)
    assert data["rank"] == data["expected_rank"] == 4 * 6 + 6
    assert data["revolute"] == 6 and data["prismatic"] == 0 and data["parameters"] == 42
    text = cli("identifiability", NOMINAL, "--strategy", "paper").stdout
    assert "from 12 samples" in text and "joint offsets are not identifiable" in text


def test_calibrate_then_evaluate_on_held_out_samples(session_csv, tmp_path: Path) -> None:
    calib, held = session_csv
    out = tmp_path / "result.yaml"
    proc = cli("calibrate", NOMINAL, str(calib), "--method", "constrained", "--output", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "rank 21 of 21" in proc.stdout
    before = json.loads(cli("evaluate", NOMINAL, str(held), "--json").stdout)
    after = json.loads(cli("evaluate", str(out), str(held), "--json").stdout)
    assert before["samples"] == after["samples"] == 200
    assert before["mean_error"] > 10  # mm
    # held-out residuals are at the measurement noise: 0.02 mm and 0.0002 rad per axis,
    # which puts a 100 mm tool point ~0.04 mm from where it was measured
    assert after["rms_position"] < 0.05
    assert after["rms_orientation"] < 2e-4 * np.sqrt(3) * 1.2
    assert after["mean_error"] < 0.1


def test_simulate_json_and_plot(tmp_path: Path) -> None:
    out, png = tmp_path / "sim.json", tmp_path / "sim.png"
    proc = cli("simulate", "--nominal", NOMINAL, "--truth", STRICT, "--trials", "3",
               "--methods", "free", "--json", str(out), "--plot", str(png), "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert set(data) >= {"nominal", "free"}
    for key in ("max_error", "mean_error"):
        assert set(data["free"][key]) >= {"p5", "p50", "p95", "trials"}
        assert len(data["free"][key]["trials"]) == 3
    assert data["free"]["max_error"]["p50"] < 0.05 < data["nominal"]["max_error"]["p50"]
    assert png.stat().st_size > 10_000


def test_bad_inputs_exit_2_without_a_traceback(session_csv, tmp_path: Path) -> None:
    calib, _ = session_csv
    rows = calib.read_text().splitlines()
    header = rows[1] if rows[0].startswith("#") else rows[0]
    assert header.split(",")[0] == "joint_1"
    missing = tmp_path / "missing_column.csv"
    missing.write_text("\n".join(r.rsplit(",", 1)[0] for r in rows))
    assert_clean_error(cli("calibrate", NOMINAL, str(missing)), "qw")
    nan = tmp_path / "nan.csv"
    bad_row = rows[5].replace(rows[5].split(",")[0], "nan", 1)
    nan.write_text("\n".join([*rows[:5], bad_row, *rows[6:]]))
    assert_clean_error(cli("calibrate", NOMINAL, str(nan)), "nan.csv:", "joint_1")
    few = tmp_path / "few.csv"
    few.write_text("\n".join(rows[:5]))
    assert_clean_error(cli("calibrate", NOMINAL, str(few)), "more")
    assert_clean_error(cli("calibrate", str(tmp_path / "nope.yaml"), str(calib)),
                       "nope.yaml", "cannot read")
    assert_clean_error(cli("simulate", "--nominal", NOMINAL, "--truth", STRICT,
                           "--methods", "free,bogus"), "bogus")
    scara = str(CONFIG / "paper_scara" / "nominal.yaml")
    assert_clean_error(cli("calibrate", scara, str(calib)), "joint")
    assert read_samples_csv(calib, paper("6dof", "nominal").joint_names).theta.shape[0] == 100


def _tracker_files(folder: Path, sigma: float = 0.02,
                   offset: tuple[float, float, float] = (1200.0, -1500.0, 600.0),
                   ) -> tuple[Path, Path, Path]:
    """A laser tracker 2 m / 40° from the robot's base (unknown to the model), three
    reflectors measured and a fourth (CHECK) kept aside: a model in the base frame with
    the four targets, the calibration CSV (T0-T2 only) and a held-out CSV (all four)."""
    from dataclasses import replace

    from scipy.spatial.transform import Rotation

    from poe_calibration.core.measurement.frames import apply_frames
    from poe_calibration.core.measurement.samples import Samples
    from poe_calibration.core.model.model import Target, random_theta
    from poe_calibration.core.planning.simulate import measure_points
    from poe_calibration.io.model_yaml import save_model
    from poe_calibration.io.samples_csv import write_points_csv

    layout = [[0.0, -20.0, 40.0], [45.0, 10.0, 40.0], [-10.0, 30.0, 60.0], [25.0, 35.0, 70.0]]
    targets = tuple(Target(n, np.array(p)) for n, p in zip(("T0", "T1", "T2", "CHECK"), layout,
                                                           strict=True))
    nominal = replace(paper("6dof", "nominal"), targets=targets, measurement=None)
    x = np.eye(4)
    x[:3, :3] = Rotation.from_rotvec(np.deg2rad(40) * np.array([1, 2, 3]) / np.sqrt(14)
                                     ).as_matrix()
    x[:3, 3] = offset
    truth = apply_frames(replace(paper("6dof", "strict"), targets=targets), (x, np.eye(4)))
    rng = np.random.default_rng(31)
    names = [t.name for t in targets]
    theta = random_theta(nominal, 108, rng)
    seen, _ = measure_points(replace(truth, targets=targets[:3]), theta, sigma, rng)
    calib = Samples.of_points(nominal.joint_names, theta, seen, np.arange(108) % 3)
    theta_h = random_theta(nominal, 80, rng)
    held_x, held_m = measure_points(truth, theta_h, sigma, rng)
    held = Samples.of_points(nominal.joint_names, theta_h, held_x, held_m)
    save_model(folder / "tracker.yaml", nominal)
    write_points_csv(folder / "calib.csv", calib, "mm", names)
    write_points_csv(folder / "held.csv", held, "mm", names)
    return folder / "tracker.yaml", folder / "calib.csv", folder / "held.csv"


def test_laser_tracker_with_check_target_as_documented(tmp_path: Path) -> None:
    """`calibrate MODEL SAMPLES --estimate-frames` with no noise flags, then `evaluate`
    on held-out samples of every target, the check target included."""
    model, calib, held = _tracker_files(tmp_path)
    out = tmp_path / "result.yaml"
    proc = cli("calibrate", str(model), str(calib), "--estimate-frames", "--output", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "nan" not in proc.stdout and "orientation residual" not in proc.stdout
    assert "noise (auto, measurement frame" in proc.stdout
    assert "check targets CHECK" in proc.stdout
    text = cli("evaluate", str(out), str(held)).stdout
    assert "target error" in text and "four-point" not in text
    assert "CHECK (check target)" in text
    data = json.loads(cli("evaluate", str(out), str(held), "--json").stdout)
    assert set(data["targets"]) == {"T0", "T1", "T2", "CHECK"}
    for name, t in data["targets"].items():  # every target to the tracker's noise
        assert t["rms_error"] < 0.05, (name, t)  # mm: noise 0.02 per axis, ~0.035 in 3-D


def test_misuse_ends_in_a_clear_error(session_csv, tmp_path: Path) -> None:
    """Every misuse of the noise and check options exits 2 with the cause named, never a
    wrong model."""
    calib, _ = session_csv
    samples = read_samples_csv(calib, paper("6dof", "nominal").joint_names)
    poses = samples.poses.copy()
    poses[:, :3, 3] /= 1000  # exported in m, the model is in mm
    metres = tmp_path / "metres.csv"
    from dataclasses import replace
    write_samples_csv(metres, replace(samples, poses=poses), "mm")
    assert_clean_error(cli("calibrate", NOMINAL, str(metres)),
                       "look like they are in m while the model is in mm", "--no-scale-check")
    assert_clean_error(cli("calibrate", NOMINAL, str(metres), "--estimate-frames"),
                       "look like they are in m")
    far = tmp_path / "far"
    far.mkdir()
    model, points, _ = _tracker_files(far, offset=(40_000.0, 30_000.0, 0.0))  # 50 m datum
    assert_clean_error(cli("calibrate", str(model), str(points)),
                       "in another frame than the model", "--estimate-frames")
    proc = cli("calibrate", str(model), str(points), "--estimate-frames", "--output",
               str(far / "r.yaml"))
    assert proc.returncode == 0, proc.stderr
    model, points, _ = _tracker_files(tmp_path)
    rows = points.read_text().splitlines()
    data = [i for i, r in enumerate(rows) if r and not r.startswith("#")][1:]  # no header
    for i in data[::10]:  # 11 of 108 points (10 %) 50 mm off in z
        cells = rows[i].split(",")
        cells[-1] = repr(float(cells[-1]) + 50.0)
        rows[i] = ",".join(cells)
    dirty = tmp_path / "dirty.csv"
    dirty.write_text("\n".join(rows) + "\n")
    assert_clean_error(cli("calibrate", str(model), str(dirty), "--estimate-frames",
                           "--output", str(tmp_path / "r.yaml")),
                       "more than 5% may not be set aside", "--outliers off")
    proc = cli("calibrate", str(model), str(points), "--estimate-frames", "--output",
               str(tmp_path / "r.yaml"))
    assert proc.returncode == 0, proc.stderr
    assert "set aside sample" not in proc.stdout
    assert_clean_error(cli("calibrate", str(model), str(points), "--estimate-frames",
                           "--noise-frame", "tool"), "needs full poses")
    proc = cli("calibrate", NOMINAL, str(calib), "--sigma-position", "0.1,0.2")
    assert proc.returncode == 2 and "three (x,y,z)" in proc.stderr


def test_console_script_exits_2_without_a_traceback(tmp_path: Path) -> None:
    """The installed console script: a bad file gives exit 2 and one line, no traceback."""
    proc = console_script("calibrate", str(tmp_path / "nope.yaml"), str(tmp_path / "s.csv"))
    assert_clean_error(proc, "poe-calibrate calibrate: error:", "nope.yaml", "cannot read")
    assert len(proc.stderr.strip().splitlines()) == 1
    version = cli("--version")
    assert version.returncode == 0 and version.stdout.startswith("poe-calibrate ")
