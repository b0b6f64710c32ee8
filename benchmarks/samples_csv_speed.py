"""Sample CSV speed: writing and reading 100,000 samples (io.samples_csv).

The test suite checks that a 100,000-row file reads back exactly
(test_samples_csv.py::test_large_file_round_trips); this benchmark measures how fast,
as the median of several runs (the machine may be shared).

Run: .venv/bin/python benchmarks/samples_csv_speed.py [--rows N] [--repeats K]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from poe_calibration.core.measurement.samples import Samples
from poe_calibration.io.samples_csv import read_samples_csv, write_samples_csv

NAMES = ("shoulder", "elbow", "wrist")


def random_samples(m: int, seed: int = 0) -> Samples:
    """m random samples of a 3-joint robot (mm)."""
    rng = np.random.default_rng(seed)
    poses = np.zeros((m, 4, 4))
    poses[:, :3, :3] = Rotation.random(m, random_state=seed).as_matrix()
    poses[:, :3, 3] = rng.normal(0.0, 500.0, (m, 3))
    poses[:, 3, 3] = 1.0
    return Samples(NAMES, rng.uniform(-np.pi, np.pi, (m, 3)), poses, np.arange(m) * 0.5)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    samples = random_samples(args.rows)
    writes, reads = [], []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.csv"
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            write_samples_csv(path, samples, "mm")
            t1 = time.perf_counter()
            back = read_samples_csv(path, NAMES)
            t2 = time.perf_counter()
            assert len(back) == args.rows
            writes.append(t1 - t0)
            reads.append(t2 - t1)
    print(f"{args.rows} rows, median of {args.repeats} (Python {platform.python_version()}, "
          f"numpy {np.__version__}): write {statistics.median(writes):.3f} s, "
          f"read {statistics.median(reads):.3f} s (min {min(reads):.3f} s, "
          f"max {max(reads):.3f} s)")


if __name__ == "__main__":
    main()
