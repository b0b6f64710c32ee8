"""The test suite under load: ``make test`` while busy processes keep every core busy.

A shared CI machine is rarely idle; the suite must pass there too. This runs the suite
``--runs`` times in a row (stopping at the first failure), each time alongside one busy
process per core (``os.cpu_count()``, at normal priority). The busy processes stop
themselves: when the suite ends (they are terminated), when this script dies (their
parent changes), and at the latest after ``--max-seconds``. Each run's wall time,
exit status and the load average are printed and, with ``--record FILE``, appended to
a Markdown table (``benchmarks/TESTS.md``).

Run: ``make test-under-load`` (three runs, recorded), or
``.venv/bin/python benchmarks/test_under_load.py --runs 1 -- make test``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

# Spins until terminated, until its parent changes (the runner died) or until a deadline.
HOG = """
import os, sys, time
parent, end = os.getppid(), time.monotonic() + float(sys.argv[1])
x = 1
while time.monotonic() < end and os.getppid() == parent:
    for _ in range(20000):
        x = (x * 7 + 1) % 1000003
"""


def start_hogs(count: int, max_seconds: float) -> list[subprocess.Popen[bytes]]:
    """``count`` busy processes that end by themselves after ``max_seconds``."""
    return [subprocess.Popen([sys.executable, "-c", HOG, str(max_seconds)])
            for _ in range(count)]


def stop_hogs(hogs: list[subprocess.Popen[bytes]]) -> None:
    for hog in hogs:
        hog.terminate()
    for hog in hogs:
        try:
            hog.wait(timeout=10)
        except subprocess.TimeoutExpired:
            hog.kill()
            hog.wait()


def run_once(command: list[str], hogs: int, max_seconds: float) -> tuple[int, float, str]:
    """(exit code, wall seconds, load averages seen) of one loaded run of ``command``."""
    busy = start_hogs(hogs, max_seconds)
    start = time.monotonic()
    try:
        code = subprocess.run(command, check=False).returncode
    finally:
        elapsed = time.monotonic() - start
        load = "/".join(f"{x:.1f}" for x in os.getloadavg())
        stop_hogs(busy)
    return code, elapsed, load


def record(path: Path, rows: list[str]) -> None:
    """Append rows to the Markdown table in ``path`` (created with its header)."""
    if not path.exists():
        path.write_text("# Test suite times\n\n"
                        "Written by `benchmarks/test_under_load.py` (`make test-under-load`: "
                        "the suite with one busy process per core) and by hand for quiet "
                        "runs. Wall time of `make test` (pytest and ruff).\n\n"
                        "| date (UTC) | machine | command | load | busy processes | result | "
                        "wall time |\n|---|---|---|---|---|---|---|\n")
    with path.open("a") as out:
        out.writelines(row + "\n" for row in rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs in a row that must pass")
    parser.add_argument("--hogs", type=int, default=os.cpu_count() or 2,
                        help="busy processes (default: one per core)")
    parser.add_argument("--max-seconds", type=float, default=1200.0,
                        help="the busy processes stop by themselves after this long")
    parser.add_argument("--record", type=Path, help="append the times to this Markdown file")
    parser.add_argument("--note", default="", help="recorded with the command (e.g. the "
                        "pytest arguments)")
    parser.add_argument("command", nargs="*", default=["make", "test"],
                        help="the suite (default: make test)")
    args = parser.parse_args()
    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    rows, code = [], 0
    for run in range(1, args.runs + 1):
        print(f"== loaded run {run}/{args.runs}: {' '.join(args.command)} with {args.hogs} "
              "busy processes", flush=True)
        code, elapsed, load = run_once(args.command, args.hogs, args.max_seconds)
        result = "passed" if code == 0 else f"FAILED (exit {code})"
        print(f"== loaded run {run}/{args.runs}: {result} in {elapsed:.0f} s (load {load})",
              flush=True)
        date = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M")
        note = f" {args.note}" if args.note else ""
        rows.append(f"| {date} | {machine} | `{' '.join(args.command)}`{note} | {load} | "
                    f"{args.hogs} | {result} | {elapsed // 60:.0f} min {elapsed % 60:.0f} s |")
        if code != 0:
            break
    if args.record is not None:
        record(args.record, rows)
    return code


if __name__ == "__main__":
    sys.exit(main())
