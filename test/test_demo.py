"""``make demo``'s closing line names the work folder and only the files written in it
(a failed run writes no RESULT.yaml, and the line must not send the user looking)."""

from __future__ import annotations

from pathlib import Path

from poe_calibration.ros.demo import kept


def test_the_closing_line_names_only_the_files_written(tmp_path: Path) -> None:
    assert kept(tmp_path) == f"kept {tmp_path}: nothing was written"
    (tmp_path / "calibration_node.log").write_text("...")
    (tmp_path / "sim_robot.log").write_text("...")
    (tmp_path / "session").mkdir()
    (tmp_path / "session" / "samples.csv").write_text("...")
    assert kept(tmp_path) == (f"kept {tmp_path}: session/samples.csv, calibration_node.log, "
                              "sim_robot.log")
    (tmp_path / "session" / "RESULT.yaml").write_text("...")
    assert "session/samples.csv, session/RESULT.yaml, calibration_node.log" in kept(tmp_path)
