"""The error hierarchy: one base, each bad input its class, the cause kept, exit 2 bare."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import yaml
from conftest import CONFIG, paper

from poe_calibration import errors
from poe_calibration.cli.main import main as cli_main
from poe_calibration.core import errors as core_errors
from poe_calibration.core.choice.identify import identify
from poe_calibration.core.choice.options import Options
from poe_calibration.core.planning.poses import candidates_within_limits, select_poses
from poe_calibration.core.planning.simulate import Setup, simulated_samples
from poe_calibration.errors import (
    BagError,
    ConfigError,
    IdentificationError,
    InsufficientDataError,
    ModelError,
    PoeCalibrationError,
    RecordingError,
    SampleError,
    SettingError,
)
from poe_calibration.io import errors as io_errors
from poe_calibration.io.bags import BagStreams, open_bag, replay_bag
from poe_calibration.io.dh import load_dh
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.poses_csv import read_poses_csv
from poe_calibration.io.samples_csv import read_samples_csv, write_samples_csv
from poe_calibration.io.urdf import model_from_urdf
from poe_calibration.session import CalibrationSession, SampleCollector, SessionConfig
from poe_calibration.session import config as session_config
from poe_calibration.session import errors as session_errors
from poe_calibration.session.replay import replay

NOMINAL = CONFIG / "paper_6dof" / "nominal.yaml"


def test_every_error_is_a_poe_calibration_error() -> None:
    classes = [getattr(errors, name) for name in errors.__all__]
    assert len(classes) == 9 and all(issubclass(c, PoeCalibrationError) for c in classes)
    assert issubclass(SettingError, ConfigError)
    assert issubclass(BagError, RecordingError)  # a bag is a recording
    assert issubclass(InsufficientDataError, IdentificationError)
    # the five kinds of bad input are five distinct branches
    kinds = (ConfigError, ModelError, SampleError, RecordingError, IdentificationError)
    assert all(not issubclass(a, b) for a in kinds for b in kinds if a is not b)
    with pytest.raises(AttributeError):
        errors.NoSuchError  # noqa: B018


def test_each_layer_defines_its_own_errors_and_the_root_re_exports_them() -> None:
    assert errors.ModelError is core_errors.ModelError
    assert set(core_errors.__all__) == set(errors.__all__) - {
        "SettingError", "RecordingError", "BagError"}
    assert not hasattr(core_errors, "BagError")  # a bag is the io layer's
    assert BagError is io_errors.BagError and io_errors.__all__ == ["BagError"]
    assert SettingError is session_errors.SettingError is session_config.SettingError
    assert RecordingError is session_errors.RecordingError
    assert set(session_errors.__all__) == {"SettingError", "RecordingError"}


def test_importing_the_errors_loads_neither_numpy_nor_rosbags() -> None:
    code = ("import json, sys\n"
            "from poe_calibration.errors import BagError, RecordingError, SettingError\n"
            "print(json.dumps(sorted(sys.modules)))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    modules = set(json.loads(run.stdout))
    assert {"poe_calibration.io.errors", "poe_calibration.session.errors"} <= modules
    assert not {m for m in modules if m.split(".")[0] in ("numpy", "scipy", "rosbags", "yaml")}


def test_the_source_prefixes_the_message() -> None:
    err = ModelError("expected a list", source="robot.yaml:3")
    assert str(err) == "robot.yaml:3: expected a list" and err.source == "robot.yaml:3"
    short = InsufficientDataError("too few", needed=6, have=2)
    assert (short.needed, short.have, short.source, str(short)) == (6, 2, None, "too few")


def raised(call, kind: type[PoeCalibrationError]) -> PoeCalibrationError:
    with pytest.raises(kind) as info:
        call()
    assert type(info.value) is kind
    return info.value


def test_a_model_file_that_cannot_be_read_keeps_the_os_error(tmp_path: Path) -> None:
    err = raised(lambda: load_model(tmp_path / "absent.yaml"), ModelError)
    assert "absent.yaml" in str(err) and isinstance(err.__cause__, FileNotFoundError)


def test_a_model_file_that_is_not_yaml_keeps_the_parse_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\njoints: [a, b\n")
    err = raised(lambda: load_model(bad), ModelError)
    assert f"{bad}:" in str(err) and isinstance(err.__cause__, yaml.YAMLError)


def test_a_model_field_that_is_not_numbers_keeps_the_value_error(tmp_path: Path) -> None:
    raw = yaml.safe_load(NOMINAL.read_text())
    raw["joints"][1]["twist"][2] = "x"
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(raw))
    err = raised(lambda: load_model(bad), ModelError)
    assert "joints[1].twist" in str(err) and "'x'" in str(err)
    assert isinstance(err.__cause__, ValueError)


def test_a_urdf_that_is_not_xml_keeps_the_parse_error() -> None:
    err = raised(lambda: model_from_urdf("<robot><link", "base", "tool", source="r.urdf"),
                 ModelError)
    assert str(err).startswith("r.urdf: not valid XML") and isinstance(
        err.__cause__, ET.ParseError)


def test_a_dh_row_that_is_not_numbers_keeps_the_value_error(tmp_path: Path) -> None:
    bad = tmp_path / "robot.dh.yaml"
    bad.write_text("name: r\nconvention: dh\nunits: {length: m}\njoints:\n"
                   "  - {name: j1, type: revolute, d: 0.1, theta: 0, a: 0, alpha: 0}\n"
                   "tool: {position: [0, zero, 0.1], quaternion: [0, 0, 0, 1]}\n")
    err = raised(lambda: load_dh(bad), ModelError)
    assert "tool.position" in str(err) and "zero" in str(err)
    assert isinstance(err.__cause__, ValueError)
    err = raised(lambda: load_dh(tmp_path / "absent.dh.yaml"), ModelError)
    assert isinstance(err.__cause__, FileNotFoundError)


def test_a_sample_row_that_is_not_a_number_keeps_the_value_error(tmp_path: Path) -> None:
    nominal = paper("6dof", "nominal")
    samples = simulated_samples(Setup(nominal, nominal, calibration_poses=3),
                                np.random.default_rng(5))
    path = tmp_path / "s.csv"
    write_samples_csv(path, samples, "mm")
    lines = path.read_text().splitlines()
    row = len(lines) - 1  # the last sample
    fields = lines[row].split(",")
    fields[1] = "1.2.3"
    lines[row] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
    err = raised(lambda: read_samples_csv(path, nominal.joint_names, length_unit="mm"),
                 SampleError)
    assert f"{path}:{row + 1}" in str(err) and "'1.2.3'" in str(err)
    assert isinstance(err.__cause__, ValueError)


def test_a_pose_row_names_its_file_line_and_keeps_the_value_error(tmp_path: Path) -> None:
    names = load_model(NOMINAL).joint_names
    path = tmp_path / "POSES.csv"
    # line 1 a comment, line 2 blank: the bad row is line 5 of the file
    path.write_text("# planned\n\n" + ",".join(names) + "\n" + ",".join(["0.1"] * 6)
                    + "\n" + ",".join(["0.1"] * 5 + ["x"]) + "\n")
    with pytest.raises(SampleError, match=r"POSES\.csv: line 5: expected numbers") as info:
        read_poses_csv(path, names)
    assert isinstance(info.value.__cause__, ValueError)


def test_a_corrupt_bag_keeps_the_reader_error(tmp_path: Path) -> None:
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes(64))

    def read() -> None:
        with open_bag(bad):
            pass

    err = raised(read, BagError)
    assert "broken.mcap" in str(err) and err.__cause__ is not None


def test_what_the_replay_finds_in_a_bag_is_a_bag_error_naming_it(
        mb: ModuleType, tmp_path: Path) -> None:
    """The session's replay raises its own RecordingError; replay_bag raises it again as
    a BagError with the same text, the session's error kept as the cause."""
    model = load_model(NOMINAL)
    bag = tmp_path / "nojoint"
    mb.write_bag(bag, model, mb.SimSpec(dwells=3, drop_joints=("joint_5",)))
    err = raised(lambda: replay_bag(bag, model), BagError)
    assert str(err).startswith(f"{bag}: joint-state messages on /joint_states lack model "
                               "joint(s) joint_5")
    assert type(err.__cause__) is RecordingError and err.__cause__.message == err.message
    streams = BagStreams(bag)
    err = raised(lambda: replay(streams, model), RecordingError)
    assert err.source == str(bag) and "joint_5" in err.message


def test_a_bad_session_setting_is_a_config_error() -> None:
    err = raised(lambda: SessionConfig(window=-1.0), SettingError)
    assert isinstance(err, ConfigError) and err.setting == "window"


# -- a bad option or setting value is a configuration error ---------------------------


@pytest.mark.parametrize(("options", "named"), [
    (Options(method="best"), "unknown method 'best'"),
    (Options(weighting="equal"), "unknown weighting 'equal'"),
    (Options(noise="guess"), "unknown noise 'guess'"),
    (Options(noise_frame="camera"), "unknown noise frame 'camera'"),
    (Options(compliance="maybe"), "unknown compliance 'maybe'"),
    (Options(sigma_orientation=-1.0), "sigma_orientation must be one positive number"),
    (Options(gravity=(0.0, 0.0, 0.0)), "gravity must be a non-zero 3-vector"),
])
def test_a_bad_fit_option_is_a_config_error_naming_it(options: Options, named: str) -> None:
    nominal = paper("6dof", "nominal")
    samples = simulated_samples(Setup(nominal, nominal, calibration_poses=8),
                                np.random.default_rng(3))
    err = raised(lambda: identify(nominal, samples, options), ConfigError)
    assert named in str(err)


def test_a_bad_session_or_planning_value_is_a_config_error() -> None:
    model = load_model(NOMINAL)
    err = raised(lambda: SessionConfig.for_model(model, false_motion=2.0), ConfigError)
    assert err.source == "SessionConfig.for_model.false_motion"
    err = raised(lambda: CalibrationSession(model.joint_names, targets=("T0",),
                                            point_target="T9"), ConfigError)
    assert err.source == "CalibrationSession.point_target" and "'T9'" in str(err)
    err = raised(lambda: SampleCollector(model.joint_names, prismatic_joints=("slide",)),
                 ConfigError)
    assert "slide" in str(err)
    cand = candidates_within_limits(model, 20, 1)
    assert "unknown criterion 'A'" in str(raised(
        lambda: select_poses(model, cand, 6, criterion="A"),  # type: ignore[arg-type]
        ConfigError))
    assert "at least 1, got 0" in str(raised(lambda: candidates_within_limits(model, 0),
                                             ConfigError))


@pytest.mark.parametrize(("argv", "named"), [
    (["plan", str(NOMINAL), "--count", "50", "--candidates", "10"], "--count"),
    (["plan", str(NOMINAL), "--count", "5", "--candidates", "0"], "--candidates"),
])
def test_the_cli_exits_2_naming_a_bad_option(argv: list[str], named: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"poe-calibrate {argv[0]}: error: {named} ") and "Traceback" not in err


def test_the_replay_names_a_point_target_the_model_lacks(
        mb: ModuleType, tmp_path: Path) -> None:
    bag = tmp_path / "poses"
    mb.write_bag(bag, load_model(NOMINAL), mb.SimSpec(dwells=2))
    run = subprocess.run([sys.executable, "-m", "poe_calibration.cli.main", "replay",
                          str(bag), str(NOMINAL), "--point-target", "T9"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, run.stderr
    assert run.stderr.startswith("poe-calibrate replay: error: --point-target 'T9' is not "
                                 "a target of the model")
    assert "Traceback" not in run.stderr


def test_the_cli_prints_the_message_never_the_chain(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [\n")
    run = subprocess.run([sys.executable, "-m", "poe_calibration.cli.main", "evaluate",
                          str(bad), str(tmp_path / "s.csv")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, run.stderr
    assert run.stderr.startswith("poe-calibrate evaluate: error: ") and str(bad) in run.stderr
    for chain in ("Traceback", "direct cause", "During handling"):
        assert chain not in run.stderr
