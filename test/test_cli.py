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

from poe_calibration.core.simulate import Setup, simulated_samples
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


def test_console_script_exits_2_without_a_traceback(tmp_path: Path) -> None:
    """The installed console script: a bad file gives exit 2 and one line, no traceback."""
    proc = console_script("calibrate", str(tmp_path / "nope.yaml"), str(tmp_path / "s.csv"))
    assert_clean_error(proc, "poe-calibrate calibrate: error:", "nope.yaml", "cannot read")
    assert len(proc.stderr.strip().splitlines()) == 1
    version = cli("--version")
    assert version.returncode == 0 and version.stdout.startswith("poe-calibrate ")
