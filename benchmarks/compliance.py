"""Joint compliance under gravity on simulated arms: false positives, power, speed.

- False positives: the paper's 6-DoF "strict" robot (purely geometric) measured at 100
  random poses with tracker noise (0.02 mm, 0.0002 rad), one seed a trial; how often
  ``compliance: auto`` keeps the term (it must not, in at least 99 % of seeds), and how
  often the F-test alone would have.
- Power and accuracy: the same with config/paper_6dof/compliant.yaml (the strict
  geometry sagging under gravity on joints 2 and 3): how often auto keeps the term, the
  mean tool-position error against the truth on 300 verification poses with auto and
  with ``--compliance off``, and the coverage of the coefficients' 2σ intervals.
- Speed: one identification from 100 poses, noise auto; the fit with the term against
  the geometric fit (target at most 1.3x) and the defaults, compliance and method auto
  with their 5-fold checks, on sagging data (target at most 20x), medians of repeated
  calls in one process, the rows interleaved; then the fit with the term against the
  geometric one at 100, 300 and 1000 poses (its set-up is a fixed cost, its columns a
  proportional one).

Run: .venv/bin/python benchmarks/compliance.py [--seeds 200] [--output benchmarks/COMPLIANCE.md]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

from poe_calibration.core.choice.selection import LEVEL
from poe_calibration.core.fit.identify import Options, identify
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, random_theta
from poe_calibration.core.planning.simulate import measure
from poe_calibration.io.model_yaml import load_model

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "paper_6dof"


def samples_of(truth: Model, count: int, seed: int) -> Samples:
    rng = np.random.default_rng([seed, 7])
    theta = random_theta(truth, count, rng)
    return Samples(truth.joint_names, theta, measure(truth, theta, 0.02, 0.0002, rng))


def verification(model: Model, truth: Model, seed: int) -> float:
    theta = random_theta(truth, 300, np.random.default_rng([seed, 8]))
    a = Chain.from_model(model).forward(theta)[:, :3, 3]
    b = Chain.from_model(truth).forward(theta)[:, :3, 3]
    return float(np.mean(np.linalg.norm(a - b, axis=1)))


def false_positives(nominal: Model, truth: Model, seeds: int) -> list[str]:
    kept = f_only = 0
    for seed in range(seeds):
        sel = identify(nominal, samples_of(truth, 100, seed), Options(compliance="auto")
                       ).compliance
        assert sel is not None
        kept += sel.kept
        f_only += sel.p_value < LEVEL
    return [f"- geometric truth, {seeds} seeds: auto kept the term in **{kept}** "
            f"({100 * kept / seeds:.2f} %); the F-test alone at {LEVEL:g} would have in "
            f"{f_only} ({100 * f_only / seeds:.2f} %). Where it is not kept, auto returns the "
            "very geometric fit, so its held-out error equals --compliance off's."]


def power(nominal: Model, truth: Model, seeds: int) -> list[str]:
    kept, err_auto, err_off, inside, total = 0, [], [], 0, 0
    beta = truth.compliance.coefficients if truth.compliance is not None else np.zeros(0)
    for seed in range(seeds):
        samples = samples_of(truth, 100, seed)
        auto = identify(nominal, samples, Options(compliance="auto"))
        off = identify(nominal, samples, Options(compliance="off"))
        assert auto.compliance is not None
        kept += auto.compliance.kept
        err_auto.append(verification(auto.model, truth, seed))
        err_off.append(verification(off.model, truth, seed))
        comp = auto.model.compliance
        if comp is not None and comp.sigma is not None and comp.size == beta.size:
            inside += int(np.sum(np.abs(comp.coefficients - beta) < 2 * comp.sigma))
            total += beta.size
    return [f"- compliant truth, {seeds} seeds: auto kept the term in **{kept}** "
            f"({100 * kept / seeds:.0f} %).",
            f"- mean tool-position error against the truth on 300 verification poses "
            f"(median over seeds): auto **{np.median(err_auto):.4f} mm**, --compliance off "
            f"{np.median(err_off):.4f} mm ({np.median(err_off) / np.median(err_auto):.1f}x).",
            f"- coefficients inside their 2-sigma interval: {inside} of {total} "
            f"({100 * inside / max(total, 1):.1f} %; 95 % expected)."]


def _median_time(call: object, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        call()  # type: ignore[operator]
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def speed(nominal: Model, strict: Model, compliant: Model, repeats: int) -> list[str]:
    """Median times, interleaved so that a slow spell of the machine hits every row."""
    geometric, sagging = samples_of(strict, 100, 0), samples_of(compliant, 100, 0)
    rows = [("--compliance off --method free", geometric, Options(compliance="off")),
            ("--compliance on --method free", geometric, Options(compliance="on")),
            ("--compliance auto --method free, geometric data", geometric,
             Options(compliance="auto")),
            ("--compliance auto --method free, sagging data", sagging,
             Options(compliance="auto")),
            ("--compliance auto --method auto (the defaults), sagging data", sagging,
             Options(compliance="auto", method="auto"))]
    times: list[list[float]] = [[] for _ in rows]
    for _, samples, opt in rows:
        identify(nominal, samples, opt)  # warm
    for _ in range(repeats):
        for k, (_, samples, opt) in enumerate(rows):
            t0 = time.perf_counter()
            identify(nominal, samples, opt)
            times[k].append(time.perf_counter() - t0)
    median = [float(np.median(t)) for t in times]
    targets = ["", "<= 1.3x", "", "", "<= 20x"]
    out = ["| fit (100 poses, noise auto) | median | against the first | target |",
           "|---|---|---|---|"]
    out += [f"| {label} | {m * 1e3:.1f} ms | {m / median[0]:.2f}x | {t} |"
            for (label, _, _), m, t in zip(rows, median, targets, strict=True)]
    return [*out, "", *term_cost(nominal, strict, repeats)]


def term_cost(nominal: Model, strict: Model, repeats: int) -> list[str]:
    """The fit with the term against the geometric fit as the sample count grows: the
    term's set-up (candidate masses, regressors, pruning) is a fixed cost, its columns
    a proportional one."""
    out = ["| poses | --compliance off | --compliance on | ratio | target |",
           "|---|---|---|---|---|"]
    for count in (100, 300, 1000):
        samples = samples_of(strict, count, 0)
        opts = (Options(compliance="off"), Options(compliance="on"))
        for opt in opts:
            identify(nominal, samples, opt)  # warm
        times: list[list[float]] = [[], []]
        for _ in range(repeats):
            for k, opt in enumerate(opts):
                t0 = time.perf_counter()
                identify(nominal, samples, opt)
                times[k].append(time.perf_counter() - t0)
        off, on = (float(np.median(t)) for t in times)
        out.append(f"| {count} | {off * 1e3:.1f} ms | {on * 1e3:.1f} ms | {on / off:.2f}x "
                   f"| <= 1.3x |")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    nominal = load_model(CONFIG / "nominal.yaml")
    strict, compliant = load_model(CONFIG / "strict.yaml"), load_model(CONFIG / "compliant.yaml")
    lines = ["# Joint compliance under gravity: simulated checks", "",
             (__doc__ or "").split("\n\n", 1)[1].rsplit("Run:", 1)[0].strip(), "",
             f"Machine: {platform.machine()} {platform.system()}, Python "
             f"{sys.version.split()[0]}, numpy {np.__version__}; date "
             f"{time.strftime('%Y-%m-%d')}. Rerun: `.venv/bin/python benchmarks/compliance.py "
             f"--seeds {args.seeds} --output benchmarks/COMPLIANCE.md`.", "",
             "## False positives", "", *false_positives(nominal, strict, args.seeds), "",
             "## Power and accuracy", "", *power(nominal, compliant, max(args.seeds // 4, 10)),
             "", "## Speed", "", *speed(nominal, strict, compliant, args.repeats), ""]
    text = "\n".join(lines)
    if args.output:
        args.output.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
