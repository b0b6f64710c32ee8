"""The session log holds whole rows only, and a sample whose write failed is kept.

- A write that fails part way (a file-size limit, EFBIG, standing in for a full disk:
  the row is written up to the limit, then the write fails) is undone: the file ends
  with its last whole row, the error names the file, and once there is room again the
  next append continues the log.
- A buffer whose log cannot be written keeps the samples in memory, pending, and writes
  them all, in order, with the next write that succeeds; samples a reset archived are
  never written twice.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from poe_calibration.io.sample_log import SampleLog
from poe_calibration.io.samples_csv import read_samples_csv
from poe_calibration.session.buffer import SampleBuffer

NAMES = ("a", "b")

FILL = """
import resource, sys
import numpy as np
from poe_calibration.io.sample_log import SampleLog
path, limit = sys.argv[1], int(sys.argv[2])
log = SampleLog(path, ("a", "b"), "mm")
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.RLIM_INFINITY))
written = 0
try:
    while True:
        log.append(np.array([written, 1.0]), np.eye(4), float(written))
        written += 1
except OSError as exc:
    print(written, exc.errno, exc.filename)
resource.setrlimit(resource.RLIMIT_FSIZE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
log.append(np.array([written, 1.0]), np.eye(4), float(written))
log.close()
"""


def test_a_failed_append_leaves_whole_rows_and_the_log_continues(tmp_path: Path) -> None:
    path = tmp_path / "samples.csv"
    run = subprocess.run([sys.executable, "-c", FILL, str(path), "2000"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    written, errno, filename = run.stdout.split()
    assert int(errno) == 27 and filename == str(path)  # EFBIG, naming the log
    text = path.read_text()
    assert text.endswith("\n")
    samples = read_samples_csv(path, NAMES, length_unit="mm")
    assert len(samples) == int(written) + 1  # the rows before the failure, then the next
    np.testing.assert_array_equal(samples.theta[:, 0], np.arange(int(written) + 1))


def test_samples_stay_pending_until_the_log_can_be_written(tmp_path: Path) -> None:
    path = tmp_path / "samples.csv"
    buffer = SampleBuffer(NAMES, sink=SampleLog(path, NAMES, "mm"))
    buffer.add_values([0.0, 1.0], np.eye(4), 0.0)
    buffer.save()
    buffer.sink.close()  # the log cannot be written (its writes fail)
    for k in (1, 2):
        buffer.add_values([float(k), 1.0], np.eye(4), float(k))
        try:
            buffer.save()
        except Exception as exc:  # the sink's error, raised; the sample kept
            assert "closed" in str(exc)
    assert len(buffer) == 3 and buffer.unsaved == 2
    buffer.sink = SampleLog(path, NAMES, "mm")  # writable again
    buffer.add_values([3.0, 1.0], np.eye(4), 3.0)
    buffer.save()
    assert buffer.unsaved == 0
    logged = read_samples_csv(path, NAMES, length_unit="mm")
    np.testing.assert_array_equal(logged.theta[:, 0], [0.0, 1.0, 2.0, 3.0])
    # a reset archives what was written: a stale write of those rows is ignored
    generation, start, rows = buffer.pending()
    buffer.add_values([4.0, 1.0], np.eye(4), 4.0)
    stale = buffer.pending()
    buffer.drop_first(4)
    buffer.written(stale[0], stale[1], len(stale[2]))
    assert len(buffer) == 1 and buffer.unsaved == 1
    assert (generation, start, rows) == (stale[0], 4, [])
