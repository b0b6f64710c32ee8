"""Files written whole or not at all (``poe_calibration.io.atomic``), checked by killing
the writer: a process rewriting a large file over and over is SIGKILLed while the new
content is half written, and the file under the target's name must then be one of the
two contents, whole. The same kill during a plain ``Path.write_text`` leaves a torn file
(the check can fail). A write that fails (a file-size limit standing in for a full disk)
keeps the previous file, leaves no temporary, and ``poe-calibrate`` exits 2 naming it.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import CONFIG

from poe_calibration.io.atomic import atomic_file, write_atomic

SIZE = 16 * 1024 * 1024  # bytes a version: long enough to be killed in the middle
GUARD = 60.0

WRITER = """
import sys
from pathlib import Path
from poe_calibration.io.atomic import write_atomic
target, how, size = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
versions = [b"A" * size, b"B" * size]
k = 0
while True:
    data = versions[k % 2]
    if how == "atomic":
        write_atomic(target, data)
    else:
        target.write_bytes(data)
    k += 1
"""


def _size(path: Path) -> int:
    """The file's size; 0 once it is gone (renamed over the target meanwhile)."""
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def _kill_mid_write(target: Path, how: str) -> bytes:
    """Start the writer, SIGKILL it once a version is partly written (the temporary of
    an atomic write, the target itself of a plain one); the target's bytes after."""
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(target), how, str(SIZE)])
    try:
        deadline = time.monotonic() + GUARD
        while time.monotonic() < deadline:
            files = ([target] if how == "plain"
                     else list(target.parent.glob(f".{target.name}.*.tmp")))
            sizes = [_size(f) for f in files]
            if target.exists() and any(0 < s < SIZE for s in sizes):
                break
        else:
            raise AssertionError("never saw a write in the middle")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=GUARD)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return target.read_bytes()


@pytest.mark.parametrize("attempt", range(3))
def test_a_kill_in_the_middle_leaves_a_whole_version(tmp_path: Path, attempt: int) -> None:
    target = tmp_path / "RESULT.yaml"
    data = _kill_mid_write(target, "atomic")
    assert data in (b"A" * SIZE, b"B" * SIZE), (len(data), data[:1], data[-1:])


def test_the_same_kill_tears_a_plain_write(tmp_path: Path) -> None:
    target = tmp_path / "RESULT.yaml"
    data = _kill_mid_write(target, "plain")
    assert data not in (b"A" * SIZE, b"B" * SIZE) and 0 < len(data) < SIZE


def _limit_file_size(limit: int) -> None:
    """In the child: files larger than ``limit`` bytes cannot be written (EFBIG; Python
    ignores SIGXFSZ): a full disk for the writer, with no root and no mount."""
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))


def test_a_failed_write_keeps_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "model.yaml"
    write_atomic(target, "old\n")
    with pytest.raises(RuntimeError), atomic_file(target) as stream:
        stream.write("half of the new")
        raise RuntimeError("the writer failed")
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.yaml"]
    code = ("import sys; from poe_calibration.io.atomic import write_atomic\n"
            "try:\n    write_atomic(sys.argv[1], 'x' * 100000)\n"
            "except OSError as exc:\n    print(exc.filename, exc.errno); sys.exit(3)\n")
    run = subprocess.run([sys.executable, "-c", code, str(target)], capture_output=True,
                         text=True, preexec_fn=lambda: _limit_file_size(4096), timeout=GUARD)
    assert run.returncode == 3, run.stderr
    assert run.stdout.split() == [str(target), str(27)]  # EFBIG, naming the target
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.yaml"]


def test_the_cli_exits_2_naming_the_file_it_cannot_write(tmp_path: Path) -> None:
    out = tmp_path / "result.yaml"
    out.write_text("previous\n")
    run = subprocess.run(
        [sys.executable, "-m", "poe_calibration.cli.main", "calibrate",
         str(CONFIG / "paper_6dof" / "nominal.yaml"),
         str(CONFIG / "paper_6dof" / "samples_example.csv"), "--output", str(out)],
        capture_output=True, text=True, preexec_fn=lambda: _limit_file_size(2048),
        timeout=10 * GUARD, env=os.environ | {"PYTHONWARNINGS": "ignore"})
    assert run.returncode == 2, run.stdout + run.stderr
    assert f"error: {out}: File too large" in run.stderr, run.stderr
    assert "Traceback" not in run.stderr
    assert out.read_text() == "previous\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.yaml"]
