"""``poe-calibrate replay``: end to end, against the truth (main() in this process,
``conftest.run_cli``; the SCARA bag through the installed console script)."""

from __future__ import annotations

import io
import shutil
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import yaml
from conftest import run_cli

from poe_calibration.cli import progress as progress_module
from poe_calibration.cli.main import main
from poe_calibration.cli.progress import Progress
from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.model.model import random_theta
from poe_calibration.io.bags import replay_bag
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.samples_csv import read_samples_csv
from poe_calibration.session.replay import PROGRESS_STRIDE

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = Path(sys.executable).parent / "poe-calibrate"
BAGS = ROOT / "bags"
UM = 1e-3  # a micrometre in mm
NOMINAL_6DOF = ROOT / "config/paper_6dof/nominal.yaml"


def cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return run_cli("replay", *args, cwd=ROOT)


def console_script(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """The installed ``poe-calibrate replay`` as a subprocess."""
    return subprocess.run([str(SCRIPT), "replay", *map(str, args)], capture_output=True,
                          text=True, timeout=300, cwd=ROOT)


def four_point_max(result_file: Path, truth_file: Path) -> float:
    truth = load_model(truth_file)
    theta = random_theta(truth, 500, np.random.default_rng(7))
    return float(model_error(load_model(result_file), truth, theta).max())


@pytest.mark.parametrize("method", ["constrained", "free"])
def test_bundled_6dof_bag_recovers_the_truth(tmp_path: Path, method: str) -> None:
    result, samples, report = tmp_path / "result.yaml", tmp_path / "s.csv", tmp_path / "rep"
    run = cli(BAGS / "paper_6dof_session", ROOT / "config/paper_6dof/nominal.yaml",
              "--method", method, "--output", result, "--samples-out", samples,
              "--report", report)
    assert run.returncode == 0, run.stderr
    assert run.stderr == ""  # no progress bar when stderr is not a terminal
    assert "60 samples from 60 dwells" in run.stdout
    # micrometre level on the paper's four-point metric (noise 0.02 mm per reading)
    assert four_point_max(result, ROOT / "config/paper_6dof/strict.yaml") < 10 * UM
    section = yaml.safe_load(result.read_text())["calibration"]
    assert section["method"] == method and section["samples_used"] == 60
    assert section["replay"]["samples_captured"] == 60
    # the same samples through a `calibrate`-equivalent give the same calibration
    nominal = load_model(ROOT / "config/paper_6dof/nominal.yaml")
    again = fit(nominal, read_samples_csv(samples, nominal.joint_names,
                                               length_unit="mm"), FitSpec(method=method))
    replayed = load_model(result)
    # the CSV rounds the last bit; the constrained fit has flat directions where that
    # moves twists by ~1e-8 mm, so the models are compared by what they predict
    theta = random_theta(nominal, 500, np.random.default_rng(8))
    assert model_error(again.model, replayed, theta).max() < 1e-6  # mm
    if method == "free":
        for a, b in zip(again.model.joints, replayed.joints, strict=True):
            np.testing.assert_allclose(a.twist, b.twist, rtol=1e-10, atol=1e-9)
    page = (report / "index.html").read_text()
    assert page.count("data:image/png;base64,") >= 4
    assert "src='http" not in page and "every 5th captured sample" in page


def test_bundled_scara_bag_recovers_the_truth(tmp_path: Path) -> None:
    result = tmp_path / "result.yaml"
    run = console_script(BAGS / "paper_scara_session", ROOT / "config/paper_scara/nominal.yaml",
                         "--method", "constrained", "--output", result)
    assert run.returncode == 0, run.stderr
    assert "40 samples from 40 dwells" in run.stdout
    assert four_point_max(result, ROOT / "config/paper_scara/strict.yaml") < 10 * UM
    truth, got = load_model(ROOT / "config/paper_scara/strict.yaml"), load_model(result)
    np.testing.assert_allclose([j.ratio for j in got.joints], [j.ratio for j in truth.joints],
                               rtol=2e-4)


def test_clock_offset_is_estimated_and_applied(mb: ModuleType, tmp_path: Path) -> None:
    truth = load_model(ROOT / "config/paper_6dof/strict.yaml")
    bag = tmp_path / "offset"
    mb.write_bag(bag, truth, mb.SimSpec(dwells=20, seed=11, clock_offset=0.15))
    result = tmp_path / "r.yaml"
    run = cli(bag, ROOT / "config/paper_6dof/nominal.yaml", "--estimate-time-offset",
              "--output", result, "--report", tmp_path / "rep")
    assert run.returncode == 0, run.stderr
    assert "clock offset: -150." in run.stdout
    replay = yaml.safe_load(result.read_text())["calibration"]["replay"]
    assert replay["time_offset_estimated"] is True
    assert replay["time_offset"] == pytest.approx(-0.15, abs=2e-3)
    assert replay["samples_captured"] == 20
    assert "estimated from the two" in (tmp_path / "rep/index.html").read_text()


def _check_error(run: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert run.returncode == 2, (run.stdout, run.stderr)
    assert "Traceback" not in run.stderr
    assert run.stderr.startswith("poe-calibrate replay: error:")
    for needle in needles:
        assert needle in run.stderr, run.stderr


def test_bag_without_the_tracker_topic(mb: ModuleType, tmp_path: Path) -> None:
    truth = load_model(ROOT / "config/paper_6dof/strict.yaml")
    bag = tmp_path / "remapped"
    mb.write_bag(bag, truth, mb.SimSpec(dwells=3, joint_topic="/robot/joint_states",
                                        pose_topic="/vicon/tool"))
    model = ROOT / "config/paper_6dof/nominal.yaml"
    _check_error(cli(bag, model, "--joint-topic", "/robot/joint_states"),
                 "'/tracker/pose'", "/vicon/tool (geometry_msgs/msg/PoseStamped",
                 "/robot/joint_states (sensor_msgs/msg/JointState", "--pose-topic")
    ok = cli(bag, model, "--joint-topic", "/robot/joint_states", "--pose-topic", "/vicon/tool",
             "--window", "0.4")
    assert "3 samples from 3 dwells" in ok.stdout  # the remapped topics are read ...
    _check_error(ok, "need at least")  # ... but 3 samples are too few for 30 parameters


def test_wrong_message_type_on_a_topic() -> None:
    _check_error(cli(BAGS / "paper_6dof_session", ROOT / "config/paper_6dof/nominal.yaml",
                     "--pose-topic", "/joint_states"),
                 "'/joint_states' has message type sensor_msgs/msg/JointState")


def test_joint_missing_from_the_bag(mb: ModuleType, tmp_path: Path) -> None:
    truth = load_model(ROOT / "config/paper_6dof/strict.yaml")
    bag = tmp_path / "nojoint"
    mb.write_bag(bag, truth, mb.SimSpec(dwells=3, drop_joints=("joint_5",)))
    _check_error(cli(bag, ROOT / "config/paper_6dof/nominal.yaml"), "joint_5")


@pytest.mark.parametrize("damage", ["truncated", "corrupt"])
def test_truncated_or_corrupt_file(tmp_path: Path, damage: str) -> None:
    bag = tmp_path / "bag"
    shutil.copytree(BAGS / "paper_6dof_session", bag)
    mcap = bag / "paper_6dof_session.mcap"
    data = bytearray(mcap.read_bytes())
    if damage == "truncated":
        data = data[:len(data) * 2 // 3]
    else:
        data[100:140] = b"\xff" * 40  # inside the first chunk's compressed data
    mcap.write_bytes(bytes(data))
    _check_error(cli(bag, ROOT / "config/paper_6dof/nominal.yaml"), "cannot read bag")


def test_missing_bag() -> None:
    _check_error(cli(ROOT / "no_such_bag", ROOT / "config/paper_6dof/nominal.yaml"),
                 "no such file")


# -- progress: a callback below the CLI, the terminal bar in it ----------------------------


class Terminal(io.StringIO):
    """A stream that says it is a terminal, so the progress bar draws on it."""

    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize("estimate_offset", [False, True])
def test_the_replay_reports_its_progress_through_a_callback(estimate_offset: bool) -> None:
    calls: list[tuple[int, int]] = []
    out = replay_bag(BAGS / "paper_6dof_session", load_model(NOMINAL_6DOF),
                     estimate_offset=estimate_offset,
                     progress=lambda done, total: calls.append((done, total)))
    done = [d for d, _ in calls]
    total = out.stats.messages
    assert total > 3 * PROGRESS_STRIDE and calls[0] == (0, total) and calls[-1] == (total, total)
    assert done == sorted(done) and len(set(done)) == len(done)  # monotone, no repeats
    assert done[1:-1] == list(range(PROGRESS_STRIDE, total, PROGRESS_STRIDE))
    assert {t for _, t in calls} == {total}  # the bag's count is what it holds


def test_the_progress_bar_starts_its_clock_at_zero_done(
        monkeypatch: pytest.MonkeyPatch) -> None:
    now = [100.0]
    monkeypatch.setattr(progress_module.time, "perf_counter", lambda: now[0])
    tty = Terminal()
    bar = Progress("replay x", stream=tty, unit=" msgs")
    now[0] += 30.0  # a first pass (the clock offset) before the counted one
    bar(0, 10)
    now[0] += 2.0
    bar(5, 10)
    now[0] += 2.0
    bar(10, 10)
    bar.close()
    lines = tty.getvalue().split("\r")[1:]
    assert lines[1].startswith("replay x [###############               ]  50.0% 5/10 msgs")
    assert lines[1].endswith("   2.0 s (eta    2 s)")
    assert lines[2] == ("replay x [##############################] 100.0% 10/10 msgs"
                        "    4.0 s (eta    0 s)\n")
    silent = io.StringIO()  # not a terminal: nothing drawn
    quiet = Progress("replay x", stream=silent)
    quiet(10, 10)
    quiet.close()
    assert silent.getvalue() == ""


def test_the_replay_command_draws_its_bar_on_a_terminal(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    tty = Terminal()
    monkeypatch.setattr(sys, "stderr", tty)
    assert main(["replay", str(BAGS / "paper_6dof_session"), str(NOMINAL_6DOF),
                 "--method", "free"]) == 0
    drawn = tty.getvalue()
    assert drawn.startswith("\rreplay paper_6dof_session [")
    last = drawn.split("\r")[-1]
    assert " 100.0% " in last and " msgs " in last and last.endswith("\n")
    assert "60 samples from 60 dwells" in capsys.readouterr().out
