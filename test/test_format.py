"""One output style: io.format's numbers, and calibrate / evaluate / replay / the
report written with it, in mm and in m, with the same --json keys."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from poe_calibration.core.measurement.residuals import ResidualStats
from poe_calibration.io.format import (
    RESIDUAL_KEYS,
    angle,
    length,
    number,
    residual_table,
)
from poe_calibration.io.samples_csv import read_samples_csv, write_samples_csv

# the console script of this interpreter's install, not whatever PATH holds
EXE = shutil.which("poe-calibrate", path=str(Path(sys.executable).parent)) or "poe-calibrate"
ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "paper_6dof"
BAG = ROOT / "bags" / "paper_6dof_session"
NOMINAL = CONFIG / "nominal.yaml"
LONG_FLOAT = re.compile(r"\d\.\d{7,}")  # more digits than any formatted number has


def cli(*args: object) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run([EXE, *map(str, args)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return proc


@pytest.mark.parametrize(("x", "text"), [
    (259.0782, "259"), (152.2731, "152"), (0.0074, "0.00740"), (0.00362, "0.00362"),
    (7.4e-6, "7.40e-06"), (1.0, "1.00"), (1234.5, "1234"), (0.0, "0"),
    (-0.0125, "-0.0125"), (float("nan"), "nan"), (2.5e7, "2.50e+07")])
def test_number_has_three_significant_digits(x: float, text: str) -> None:
    assert number(x) == text


def test_units_always_printed() -> None:
    assert length(7.4e-6, "m") == "7.40e-06 m" and length(0.0074, "mm") == "0.00740 mm"
    assert angle(2.1e-4) == "2.10e-04 rad" and angle(float("nan")) == "-"
    stats = ResidualStats(1.5e-5, 2e-4, 3.1e-5, 4.4e-4)
    table = residual_table({"nominal": ResidualStats(0.14, 0.25, 0.22, 0.4),
                            "calibrated": stats}, "m")
    rows = table.splitlines()
    assert rows[0].split() == ["model", "rms", "position", "max", "position", "rms",
                               "orientation", "max", "orientation"]
    assert rows[2].split() == ["calibrated", "1.50e-05", "m", "3.10e-05", "m",
                               "2.00e-04", "rad", "4.40e-04", "rad"]
    # target positions: no orientation columns, no nan
    points = ResidualStats(1.5e-5, float("nan"), 3.1e-5, float("nan"))
    assert "rad" not in residual_table({"calibrated": points}, "m")
    assert "nan" not in residual_table({"calibrated": points}, "m")


def _metre_samples(tmp_path: Path) -> tuple[Path, Path, Path]:
    """The example samples and the nominal model in metres."""
    model_m = tmp_path / "nominal_m.yaml"
    cli("convert", NOMINAL, tmp_path / "robot.urdf")
    cli("convert", tmp_path / "robot.urdf", model_m, "--base-link", "base_link",
        "--tip-link", "tool0", "--length-unit", "m")
    out = []
    for name in ("samples_example.csv", "held_out_example.csv"):
        s = read_samples_csv(CONFIG / name, [f"joint_{i}" for i in range(1, 7)],
                             length_unit="mm")
        poses = s.poses.copy()
        poses[:, :3, 3] *= 1e-3
        path = tmp_path / name
        write_samples_csv(path, type(s)(s.joint_names, s.theta, poses), "m")
        out.append(path)
    return model_m, out[0], out[1]


def test_metres_print_no_zeros_and_json_keys_agree(tmp_path: Path) -> None:
    model_m, samples, held = _metre_samples(tmp_path)
    result = tmp_path / "result.yaml"
    text = cli("calibrate", model_m, samples, "--output", result).stdout
    assert "0.0000" not in text and not LONG_FLOAT.search(text)
    calibrated_row = next(line for line in text.splitlines() if "calibrated" in line)
    assert calibrated_row.count(" m") == 2 and calibrated_row.count(" rad") == 2
    assert re.search(r"\de-05 m", calibrated_row), calibrated_row  # ~20 µm residuals
    ev_text = cli("evaluate", result, held).stdout
    assert "0.0000" not in ev_text and " m" in ev_text and not LONG_FLOAT.search(ev_text)
    calib = json.loads(cli("calibrate", model_m, samples, "--output", result,
                           "--json").stdout)
    evaluation = json.loads(cli("evaluate", result, held, "--json").stdout)
    assert calib["unit"] == evaluation["unit"] == "m"
    assert set(calib["residuals"]["calibrated"]) == set(RESIDUAL_KEYS)
    assert set(evaluation["residuals"]["model"]) == set(RESIDUAL_KEYS)
    # metres, at the noise: 0.02 mm per coordinate
    assert 1e-5 < calib["residuals"]["calibrated"]["rms_position"] < 6e-5
    assert 1e-5 < evaluation["residuals"]["model"]["rms_position"] < 6e-5


def test_replay_json_and_report_in_the_same_style(tmp_path: Path) -> None:
    proc = subprocess.run([EXE, "replay", str(BAG), str(NOMINAL), "--json",
                           "--report", str(tmp_path / "rep")], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    replay = json.loads(proc.stdout)  # JSON alone on stdout, the text on stderr
    assert "residuals on the captured samples" in proc.stderr
    calib = json.loads(cli("calibrate", NOMINAL, CONFIG / "samples_example.csv", "--output",
                           tmp_path / "r.yaml", "--json").stdout)
    common = {"unit", "samples", "method", "weighting", "rank", "parameters", "iterations",
              "converged", "residuals", "output"}
    assert common <= set(replay) and common <= set(calib)
    assert set(replay["residuals"]) == set(calib["residuals"]) == {"nominal", "calibrated"}
    assert replay["samples"] == 60 and replay["replay"]["samples_captured"] == 60
    page = re.sub(r"<img[^>]*>", "", (tmp_path / "rep" / "index.html").read_text())
    assert not LONG_FLOAT.search(page), LONG_FLOAT.search(page)
    cal = replay["residuals"]["calibrated"]
    assert length(cal["rms_position"], "mm") in page and angle(cal["max_orientation"]) in page
    assert "pose_still_tol_position 2.07e-04 m" in page  # was 0.00020672897405431243 m
    assert "$" not in page  # every template field filled
