"""The same fits timed in this tree and in an earlier checkout of it, interleaved.

A change to the core must not slow the fit: this runs one workload list in two source
trees (this one and ``BEFORE``, e.g. ``git worktree add /tmp/before <commit>``), both
with this venv's Python and libraries, in alternating rounds so that a busy spell of
the machine slows both alike, and writes the medians side by side.

Workloads (paper 6-DoF robot, strict truth, whitened with the known noise: the
paper's study): one call of the fit (``fit`` with a ``FitSpec``; before the core's
redesign ``identify`` with its ``Options``, the same single fit) by the free and the
constrained method at 100 poses; one Monte Carlo trial's fit by the free method at 100 poses, by the
constrained method (its free warm start included) at 100 poses, by the free method at
10 000 poses, each with the trial's sample generation and a 10-pose check (the same
in both trees); one whole trial of the paper's study (both fits, the four-point error
on 500 verification poses); and ``poe-calibrate simulate --trials 200 --methods
free,constrained``, the whole command on two workers.

    .venv/bin/python benchmarks/before_after.py /tmp/before [--rounds 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from datetime import date
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "BEFORE_AFTER.md"
CONFIG = "config/paper_6dof"

# Run in a tree (cwd, first on sys.path): times of each in-process workload, as JSON.
# Both layouts of the simulation module are tried: the tree before may predate the
# core's subpackages.
WORKER = """
import json, sys, time
from dataclasses import replace
try:
    from poe_calibration.core.planning.simulate import Setup, run_trial, trial_samples
except ImportError:
    from poe_calibration.core.simulate import Setup, run_trial, trial_samples
from poe_calibration.io.model_yaml import load_model

base = Setup(load_model("CONFIG/nominal.yaml"), load_model("CONFIG/strict.yaml"),
             verification_poses=10)
cases = {"a trial, free, 100 poses": (replace(base, methods=("free",)), 40),
         "a trial, constrained, 100 poses": (replace(base, methods=("constrained",)), 20),
         "a trial, free, 10 000 poses":
             (replace(base, methods=("free",), calibration_poses=10000), 3),
         "one Monte Carlo trial (free + constrained, 500 checks)":
             (replace(base, methods=("free", "constrained"), verification_poses=500), 40)}
try:  # one fully specified fit: fit() now, identify() with its Options before
    from poe_calibration.core.fit.fit import fit
    from poe_calibration.core.fit.spec import FitSpec as Spec
except ImportError:
    from poe_calibration.core.identify import Options as Spec, identify as fit
out = {}
for method in ("free", "constrained"):
    spec = Spec(method=method, noise="fixed")
    data = [trial_samples(base, 1, t) for t in range(101)]
    fit(base.nominal, data[100], spec)  # untimed
    times = []
    for x in data[:100]:
        start = time.perf_counter()
        fit(base.nominal, x, spec)
        times.append(time.perf_counter() - start)
    out[f"a fit call, {method}, 100 poses (scale check included)"] = times
for name, (setup, calls) in cases.items():
    run_trial(setup, 0, 999)  # untimed: imports, caches
    times = []
    for t in range(calls):
        start = time.perf_counter()
        run_trial(setup, 0, t)
        times.append(time.perf_counter() - start)
    out[name] = times
print(json.dumps(out))
""".replace("CONFIG", CONFIG)

MONTE_CARLO = "Monte Carlo: simulate, 200 trials, free + constrained"


def in_tree(tree: Path, args: list[str]) -> subprocess.CompletedProcess[str]:
    env = os.environ | {"PYTHONPATH": str(tree)}
    return subprocess.run([sys.executable, *args], cwd=tree, env=env, capture_output=True,
                          text=True, check=True)


def round_of(tree: Path) -> dict[str, list[float]]:
    """One round in ``tree``: the in-process fits, then the whole simulate command."""
    times: dict[str, list[float]] = json.loads(in_tree(tree, ["-c", WORKER]).stdout)
    start = time.perf_counter()
    in_tree(tree, ["-m", "poe_calibration.cli.main", "simulate",
                   "--nominal", f"{CONFIG}/nominal.yaml", "--truth", f"{CONFIG}/strict.yaml",
                   "--trials", "200", "--methods", "free,constrained", "--workers", "2"])
    times[MONTE_CARLO] = [time.perf_counter() - start]
    return times


def commit_of(tree: Path) -> str:
    run = subprocess.run(["git", "-C", str(tree), "log", "-1", "--format=%h %s"],
                         capture_output=True, text=True)
    return run.stdout.strip() or str(tree)


def table(before: dict[str, list[float]], after: dict[str, list[float]]) -> list[str]:
    rows = ["| workload | before | after | after / before |", "|---|---:|---:|---:|"]
    for name in after:
        b, a = statistics.median(before[name]), statistics.median(after[name])
        unit, scale = ("s", 1.0) if b > 1 else ("ms", 1e3)
        rows.append(f"| {name} | {b * scale:.2f} {unit} | {a * scale:.2f} {unit} "
                    f"| {a / b:.2f} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path, help="a checkout of the earlier commit")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    trees = {"before": args.before.resolve(), "after": ROOT}
    merged: dict[str, dict[str, list[float]]] = {"before": {}, "after": {}}
    load = os.getloadavg()
    for r in range(args.rounds):
        # alternate which tree goes first, so neither always meets a cold machine
        for side in (("before", "after") if r % 2 == 0 else ("after", "before")):
            for name, times in round_of(trees[side]).items():
                merged[side].setdefault(name, []).extend(times)
        print(f"round {r + 1}/{args.rounds}", file=sys.stderr)
    import numpy
    import scipy

    text = [
        "# Before and after: the same fits in two trees",
        "",
        f"Written by `benchmarks/before_after.py` on {date.today().isoformat()}: Python "
        f"{platform.python_version()}, numpy {numpy.__version__}, scipy {scipy.__version__}, "
        f"{os.cpu_count()} cores; load average before: "
        f"{' / '.join(f'{x:.2f}' for x in load)}. Before: `{commit_of(trees['before'])}`; "
        f"after: `{commit_of(ROOT)}`. Medians over {args.rounds} alternating rounds. A fit "
        "call is the API's single fit; a trial is one Monte Carlo trial (its sample "
        "generation, the fit, a 10-pose check, or the 500-pose check of the paper's "
        "study); the last row is the whole command, process start-up included. Ratios "
        "within about 5 % of 1 are the spread of this shared machine between rounds.",
        "",
        *table(merged["before"], merged["after"]),
        "",
    ]
    args.out.write_text("\n".join(text))
    print("\n".join(text))


if __name__ == "__main__":
    main()
