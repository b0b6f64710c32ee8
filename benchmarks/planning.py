"""Planned vs random calibration poses: how many samples reach a given accuracy.

For each seed: 2000 candidate joint vectors uniform within the joint limits and 500
held-out verification poses of the paper robot; for each pose count N, the N poses
chosen by D-optimality (``core.planning.poses.plan_poses``, greedy + exchange, at the
nominal model) and N poses drawn at random from the same candidates are measured on
the true robot with the paper's noise (0.02 mm, 0.0002 rad), the nominal model is
identified from each, and the calibrated model is scored against the truth with the
four-point metric of section III.E (max over the verification poses). The table gives
the median over seeds, and the fewest N whose median reaches the threshold.

Run: .venv/bin/python benchmarks/planning.py [--seeds 10] [--workers 2]
     [--methods free,constrained] [--output benchmarks/PLANNING.md]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import scipy

from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import Model, random_theta
from poe_calibration.core.planning.poses import (
    candidates_within_limits,
    criterion_value,
    plan_poses,
    pose_jacobians,
)
from poe_calibration.core.planning.simulate import measure, pool_context
from poe_calibration.errors import PoeCalibrationError
from poe_calibration.io.model_yaml import load_model

ROOT = Path(__file__).resolve().parents[1]
COUNTS = (8, 10, 12, 15, 20, 25, 30, 40, 50, 60, 80, 100, 130, 160)
NOTES = [
    "## Reading",
    "",
    "- O1 = (s₁⋯s_p)^(1/p)/√m over the singular values s of J equals "
    "exp(log det(JᵀJ)/2p)/√m: it ranks pose sets of one size "
    "as log det does, so `--criterion O1` selects the same poses as D; no separate table.",
    "- D-optimality shrinks the parameter confidence volume: Δ log det ≈ 6-8 (free, N ≥ 30, "
    "30 parameters) means the geometric mean of the parameter standard deviations is smaller "
    "by exp(Δ/2p) ≈ 1.1-1.15. For N ≥ 30 the planned/random error ratio is about "
    "1/exp(Δ/2p) or a little better; the larger gains at small N come from random sets "
    "that are poorly conditioned (a few near-degenerate directions dominate the max error).",
    "- The criterion is the parameter volume, not the workspace error the table scores; "
    "a criterion aimed at the metric (the predicted variance of the four points over the "
    "workspace, from `core.analysis.uncertainty`, i.e. I- or G-optimality) is the natural next "
    "step. Planning happens at the nominal model (about 5 mm and 5° off the truth); the "
    "Jacobian there is close enough that the gain survives.",
    "- Medians over 10 seeds move by roughly ±10 % between neighbouring N; read the trend, "
    "not single rows.",
    "",
]


def _models(robot: str, variant: str) -> tuple[Model, Model]:
    folder = ROOT / "config" / f"paper_{robot}"
    return load_model(folder / "nominal.yaml"), load_model(folder / f"{variant}.yaml")


def _error(nominal: Model, truth: Model, theta: np.ndarray, method: str,
           rng: np.random.Generator, theta_v: np.ndarray) -> float:
    meas = nominal.default_measurement()
    samples = Samples(nominal.joint_names, theta,
                      measure(truth, theta, meas.sigma_position, meas.sigma_orientation, rng))
    try:
        res = fit(nominal, samples, FitSpec(method=method, noise="fixed"))  # known noise
    except PoeCalibrationError:
        return float("inf")
    return float(model_error(res.model, truth, theta_v).max())


def run_seed(args: tuple[str, str, str, int, tuple[int, ...], int, int]) -> list[dict]:
    """Every count for one (method, seed): planned and random errors, log dets, times."""
    robot, variant, method, seed, counts, n_cand, n_ver = args
    nominal, truth = _models(robot, variant)
    rng = np.random.default_rng([seed, 0])
    cand = candidates_within_limits(nominal, n_cand, rng)
    theta_v = random_theta(nominal, n_ver, rng)
    rows = []
    for count in counts:
        sub = np.random.default_rng([seed, count])
        t0 = time.perf_counter()
        plan = plan_poses(nominal, cand, count, "D", method, seed=seed)
        t_plan = time.perf_counter() - t0
        rnd = sub.choice(n_cand, count, replace=False)
        rows.append({
            "method": method, "seed": seed, "count": count, "plan_time": t_plan,
            "planned": _error(nominal, truth, cand[plan.indices], method, sub, theta_v),
            "random": _error(nominal, truth, cand[rnd], method, sub, theta_v),
            "logdet_planned": plan.log_det,
            "logdet_random": criterion_value(pose_jacobians(nominal, cand[rnd], method)),
        })
    return rows


def _fewest(counts: list[int], medians: list[float], threshold: float) -> str:
    for c, m in zip(counts, medians, strict=True):
        if m <= threshold:
            return str(c)
    return f"> {counts[-1]}"


def report(rows: list[dict], args: argparse.Namespace, elapsed: float) -> str:
    date = datetime.date.today().isoformat()
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if "model name" in line)
    except (OSError, StopIteration):
        pass
    lines = [
        "# Pose planning: planned vs random calibration poses",
        "",
        "Produced by `benchmarks/planning.py` (tests: `test/test_planning.py`).",
        "",
        f"- Date: {date}. Machine: {os.cpu_count()}-core {cpu}, {platform.system()} "
        f"{platform.release()}, Python {platform.python_version()}, numpy {np.__version__}, "
        f"scipy {scipy.__version__}. Wall time {elapsed:.0f} s on {args.workers} worker(s).",
        f"- Robot: paper_{args.robot} nominal → {args.variant} truth; noise 0.02 mm / "
        "0.0002 rad (the paper's, III.E); whitened identification.",
        f"- Per seed ({args.seeds} seeds): {args.candidates} candidates uniform within the "
        f"joint limits, {args.verification} held-out verification poses. Planned: "
        "D-optimal choice (greedy + Fedorov exchange, `core.planning.poses.plan_poses`) at the "
        "nominal model, in the method's error basis. Random: as many candidates drawn "
        "without replacement. Both measured with fresh noise and identified from the "
        "nominal model.",
        "- Error: the four-point metric of III.E (largest distance of the tool points "
        "(0,0,0), (100,0,0), (0,100,0), (0,0,100) mm between calibrated and true model), "
        "max over the verification poses; the table gives its median (and 25-75 % range) "
        "over seeds. Δ log det: median log det(JᵀJ) of planned minus random.",
        "",
    ]
    summary = []
    for method in args.methods:
        sel = [r for r in rows if r["method"] == method]
        counts = sorted({r["count"] for r in sel})
        lines += [f"## {method} method", "",
                  "| N | planned median (mm) | planned p25-p75 | random median (mm) | "
                  "random p25-p75 | planned/random | Δ log det | plan time (s) |",
                  "|---|---|---|---|---|---|---|---|"]
        med_p, med_r = [], []
        for c in counts:
            rc = [r for r in sel if r["count"] == c]
            p = np.array([r["planned"] for r in rc])
            q = np.array([r["random"] for r in rc])
            dl = np.median([r["logdet_planned"] - r["logdet_random"] for r in rc])
            med_p.append(float(np.median(p)))
            med_r.append(float(np.median(q)))
            pp, qq = np.percentile(p, [25, 75]), np.percentile(q, [25, 75])
            lines.append(
                f"| {c} | {med_p[-1]:.4f} | {pp[0]:.4f}-{pp[1]:.4f} | {med_r[-1]:.4f} | "
                f"{qq[0]:.4f}-{qq[1]:.4f} | {med_p[-1] / med_r[-1]:.2f} | {dl:.1f} | "
                f"{np.mean([r['plan_time'] for r in rc]):.2f} |")
        lines.append("")
        summary.append(f"| {method} | {_fewest(counts, med_p, args.threshold)} | "
                       f"{_fewest(counts, med_r, args.threshold)} |")
    lines += [f"## Fewest poses whose median error is ≤ {args.threshold} mm", "",
              "(among the N of the tables)", "",
              "| method | planned | random |", "|---|---|---|", *summary, "", *NOTES]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="6dof", choices=("6dof", "scara"))
    ap.add_argument("--variant", default="strict", choices=("strict", "relax"))
    ap.add_argument("--methods", default="free,constrained",
                    type=lambda s: tuple(s.split(",")))
    ap.add_argument("--counts", default=",".join(map(str, COUNTS)),
                    type=lambda s: tuple(int(v) for v in s.split(",")))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--candidates", type=int, default=2000)
    ap.add_argument("--verification", type=int, default=500)
    ap.add_argument("--threshold", type=float, default=0.03, help="mm")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--output", default=str(ROOT / "benchmarks" / "PLANNING.md"))
    args = ap.parse_args(argv)
    jobs = [(args.robot, args.variant, m, s, args.counts, args.candidates, args.verification)
            for m in args.methods for s in range(args.seeds)]
    t0 = time.perf_counter()
    rows: list[dict] = []
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=pool_context()) as pool:
        for i, part in enumerate(pool.map(run_seed, jobs), start=1):
            rows += part
            print(f"{i}/{len(jobs)} done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    text = report(rows, args, time.perf_counter() - t0)
    Path(args.output).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
