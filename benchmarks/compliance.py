"""Joint compliance under gravity on simulated arms: false positives, power, speed.

- False positives: the paper's 6-DoF "strict" robot (purely geometric) measured at 100
  random poses with tracker noise (0.02 mm, 0.0002 rad), one seed a trial; how often
  ``compliance: auto`` keeps a term (it must not, in at least 99 % of seeds), and how
  often terms reach the table at all (the nested F-test of every term passed and one
  survived the significance and sign screen; the held-out check decides the rest).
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

from poe_calibration.core.choice.heldout import LEVEL
from poe_calibration.core.choice.identify import identify
from poe_calibration.core.choice.options import Options
from poe_calibration.core.choice.result import Result, compliance_decision
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.compliance import candidate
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


FREE_AUTO = Options(method="free", compliance="auto")


def _kept(result: Result) -> bool:
    return bool(compliance_decision(result)["kept"])


def false_positives(nominal: Model, truth: Model, seeds: int) -> list[str]:
    kept = screened = 0
    for seed in range(seeds):
        result = identify(nominal, samples_of(truth, 100, seed), FREE_AUTO)
        kept += _kept(result)
        assert result.choice is not None
        screened += any(r.label.endswith("+ compliance") for r in result.choice.rows)
    return [f"- geometric truth, {seeds} seeds: auto kept a term in **{kept}** "
            f"({100 * kept / seeds:.2f} %); terms reached the table (the nested F-test of "
            f"every term at {LEVEL:g} passed and one was positive and significant) in "
            f"{screened} ({100 * screened / seeds:.2f} %), the held-out check deciding the "
            "rest. Where none is kept, auto returns the very geometric fit, so its held-out "
            "error equals --compliance off's."]


def power(nominal: Model, truth: Model, seeds: int) -> list[str]:
    kept, err_auto, err_off, inside, total = 0, [], [], 0, 0
    comp_true = truth.compliance
    assert comp_true is not None
    beta = dict(zip(comp_true.labels(truth.joint_names), comp_true.coefficients, strict=True))
    for seed in range(seeds):
        samples = samples_of(truth, 100, seed)
        auto = identify(nominal, samples, FREE_AUTO)
        off = identify(nominal, samples, Options(method="free", compliance="off"))
        kept += _kept(auto)
        err_auto.append(verification(auto.model, truth, seed))
        err_off.append(verification(off.model, truth, seed))
        comp = auto.model.compliance
        if comp is not None and comp.sigma is not None:
            for label, b, s in zip(comp.labels(truth.joint_names), comp.coefficients,
                                   comp.sigma, strict=True):
                inside += int(abs(b - beta[label]) < 2 * s)
                total += 1
    return [f"- compliant truth, {seeds} seeds: auto kept the term in **{kept}** "
            f"({100 * kept / seeds:.0f} %).",
            f"- mean tool-position error against the truth on 300 verification poses "
            f"(median over seeds): auto **{np.median(err_auto):.4f} mm**, --compliance off "
            f"{np.median(err_off):.4f} mm ({np.median(err_off) / np.median(err_auto):.1f}x).",
            f"- coefficients kept inside their 2-sigma interval: {inside} of {total} "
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
    with_term = candidate(nominal, geometric.theta)
    rows = [("one geometric fit (core.fit), free", lambda: fit(nominal, geometric)),
            ("one fit with the term (core.fit), free", lambda: fit(with_term, geometric)),
            ("--compliance auto --method free, geometric data",
             lambda: identify(nominal, geometric, FREE_AUTO)),
            ("--compliance auto --method free, sagging data",
             lambda: identify(nominal, sagging, FREE_AUTO)),
            ("the defaults (method and compliance auto), geometric data",
             lambda: identify(nominal, geometric)),
            ("the defaults (method and compliance auto), sagging data",
             lambda: identify(nominal, sagging))]
    times: list[list[float]] = [[] for _ in rows]
    for _, call in rows:
        call()  # warm
    for _ in range(repeats):
        for k, (_, call) in enumerate(rows):
            t0 = time.perf_counter()
            call()
            times[k].append(time.perf_counter() - t0)
    median = [float(np.median(t)) for t in times]
    targets = ["", "<= 1.3x", "", "", "<= 20x", "<= 20x"]
    out = ["| calibration (100 poses, noise auto) | median | against the first | target |",
           "|---|---|---|---|"]
    out += [f"| {label} | {m * 1e3:.1f} ms | {m / median[0]:.2f}x | {t} |"
            for (label, _), m, t in zip(rows, median, targets, strict=True)]
    return [*out, "", *term_cost(nominal, strict, repeats)]


def term_cost(nominal: Model, strict: Model, repeats: int) -> list[str]:
    """The fit with the term against the geometric fit as the sample count grows: the
    term's set-up (regressors) is a fixed cost, its columns a proportional one."""
    out = ["| poses | geometric fit | fit with the term | ratio | target |",
           "|---|---|---|---|---|"]
    for count in (100, 300, 1000):
        samples = samples_of(strict, count, 0)
        models = (nominal, candidate(nominal, samples.theta))
        for model in models:
            fit(model, samples)  # warm
        times: list[list[float]] = [[], []]
        for _ in range(repeats):
            for k, model in enumerate(models):
                t0 = time.perf_counter()
                fit(model, samples)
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
