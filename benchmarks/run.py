"""`make bench`: speed and accuracy of the calibration core, written to RESULTS.md.

- one identification per method of the paper's 6-DoF robot from 100 noisy poses
  (median wall time of repeats, in-process, after a warm-up);
- scaling of the free method to 1,000 and 10,000 poses;
- constrained against free on the same samples at 100 and 10,000 poses, calls
  interleaved, one fit (stated noise) and the default noise estimation;
- the paper's Monte Carlo (III.E, IV.C): 1,000 trials x 3 methods on the strict and
  relax robots, 6-DoF and SCARA, on every core, with histograms like Figs. 4 and 6.

Usage: benchmarks/run.py [--trials N] [--out benchmarks/RESULTS.md] [--ratio-only]
The other benchmark files (node, replay, real data, planning, peers) write their own
Markdown; RESULTS.md links to them and copies their tables in.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import scipy

from poe_calibration.core.blas import single_blas_thread
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.planning.simulate import Setup, monte_carlo, simulated_samples
from poe_calibration.io.model_yaml import load_model
from poe_calibration.io.plots import error_histograms

HERE = Path(__file__).resolve().parent
CONFIG = HERE.parent / "config"
INCLUDED = ("STARTUP.md", "NODE.md", "NODE_STARTUP.md", "REPLAY.md", "REAL_DATA.md",
            "PLANNING.md", "peers/RESULTS.md")


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{os.cpu_count()} cores ({cpu}), {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}, numpy {np.__version__}, "
            f"scipy {scipy.__version__}")


WARM_UP = 1.0  # s of untimed calls before each timed batch


def timed(func, repeats: int) -> tuple[list[float], object]:
    """Wall times (s) of ``repeats`` back-to-back calls after a second of untimed calls,
    and the last result. Back to back and warmed up on purpose: the first calls after a
    pause run slower (a virtual CPU or caches gone cold), which measures the host rather
    than the code."""
    out = func()
    start = time.perf_counter()
    while time.perf_counter() - start < WARM_UP:
        out = func()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = func()
        times.append(time.perf_counter() - t)
    return times, out


@single_blas_thread
def reference_workload() -> float:
    """Median wall time (us) of a fixed workload of the kind an identification is made
    of (batched 4 x 4 products, ufuncs on 100-sample arrays, a 600 x 30 Gram matrix),
    300 calls: a gauge of the machine's speed at the moment. A shared host can make
    everything slower for minutes at a time; read beside the times, the gauge tells a
    slower machine from slower code (RESULTS.md gives its readings)."""
    rng = np.random.default_rng(0)
    factors, x, j = rng.normal(size=(6, 100, 4, 4)), rng.normal(size=100), rng.normal(
        size=(600, 30))

    def work() -> None:
        g = factors[0]
        for f in factors[1:]:
            g = g @ f
        np.arctan2(np.sin(x), np.cos(x))
        j.T @ j

    times, _ = timed(work, 300)
    return float(np.median(times) * 1e6)


def spread(times: list[float]) -> str:
    """Median over the calls, and the 10th-90th percentile range."""
    p10, p50, p90 = np.percentile(np.array(times) * 1e3, [10, 50, 90])
    return f"{p50:.2f} ms | {p10:.2f}-{p90:.2f} ms"


def speed_table() -> list[str]:
    nominal = load_model(CONFIG / "paper_6dof" / "nominal.yaml")
    strict = load_model(CONFIG / "paper_6dof" / "strict.yaml")
    rows = ["| case | poses | median | p10-p90 | calls | iterations | rank |",
            "|---|---:|---:|---:|---:|---:|---:|"]
    for method in ("free", "constrained", "projection"):
        samples = simulated_samples(Setup(nominal, strict), np.random.default_rng(0))
        calls = 300 if method == "free" else 60
        t, res = timed(lambda s=samples, m=method: fit(nominal, s, FitSpec(
            method=m, noise="fixed")), calls)  # one fit, with the stated noise
        rows.append(f"| 6-DoF, {method} | 100 | {spread(t)} | {calls} | {res.iterations} | "
                    f"{res.rank}/{res.parameters} |")
    for m in (1000, 10000):
        samples = simulated_samples(Setup(nominal, strict, calibration_poses=m),
                                    np.random.default_rng(1))
        calls = 30 if m == 1000 else 10
        t, res = timed(lambda s=samples: fit(nominal, s, FitSpec(noise="fixed")), calls)
        rows.append(f"| 6-DoF, free | {m} | {spread(t)} | {calls} | {res.iterations} | "
                    f"{res.rank}/{res.parameters} |")
    return rows


def interleaved(funcs: dict[str, object], calls: int) -> dict[str, list[float]]:
    """Wall times (s) of ``calls`` rounds, each calling every function once in turn, after
    a second of untimed rounds: a slower moment of the machine slows all of them alike."""
    start = time.perf_counter()
    while time.perf_counter() - start < WARM_UP:
        for func in funcs.values():
            func()  # type: ignore[operator]
    times: dict[str, list[float]] = {name: [] for name in funcs}
    for _ in range(calls):
        for name, func in funcs.items():
            t = time.perf_counter()
            func()  # type: ignore[operator]
            times[name].append(time.perf_counter() - t)
    return times


def ratio_table() -> list[str]:
    """Constrained against free on the same samples, calls interleaved: one fit at the
    stated noise (``noise="fixed"``, what the target is about) and the default
    ``noise="auto"`` (refits until the estimate settles, both noise frames tried)."""
    nominal = load_model(CONFIG / "paper_6dof" / "nominal.yaml")
    strict = load_model(CONFIG / "paper_6dof" / "strict.yaml")
    rows = ["| noise | poses | free median | constrained median | constrained / free | "
            "median of per-round ratios | rounds | iterations (free, constrained) | fits |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for m, calls in ((100, 200), (10000, 12)):
        samples = simulated_samples(Setup(nominal, strict, calibration_poses=m),
                                    np.random.default_rng(0 if m == 100 else 1))
        fits = {(noise, method): (lambda s=samples, k=method, n=noise: fit(
            nominal, s, FitSpec(method=k, noise=n)))
            for noise in ("fixed", "auto") for method in ("free", "constrained")}
        times = interleaved(fits, calls)  # all four in each round
        for noise in ("fixed", "auto"):
            free, cons = (np.median(times[noise, k]) for k in ("free", "constrained"))
            pairs = np.median(np.array(times[noise, "constrained"])
                              / np.array(times[noise, "free"]))
            res = [fits[noise, k]() for k in ("free", "constrained")]
            refits = ", ".join(str(r.noise.refits) for r in res if r.noise is not None)
            rows.append(f"| {noise} | {m} | {free * 1e3:.2f} ms | {cons * 1e3:.2f} ms | "
                        f"{cons / free:.2f} | {pairs:.2f} | {calls} | {res[0].iterations}, "
                        f"{res[1].iterations} | {refits} |")
    return rows


def ratio_section() -> list[str]:
    """The constrained-against-free section of RESULTS.md, measured now (also run alone:
    ``benchmarks/run.py --ratio-only`` prints it)."""
    ratio_load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    table = single_blas_thread(ratio_table)()
    gauge_ratio = reference_workload()
    return [
        "## Constrained against free (same samples, calls interleaved)",
        "",
        "Each round calls the free and the constrained identification of the same samples "
        "(paper 6-DoF robot, strict truth), each with the stated noise (fixed: one fit) "
        "and estimating it (auto, the default: refits until it settles, the tool frame "
        "tried by likelihood), after a second of untimed rounds, so that a busy spell of "
        "the machine slows all alike; the ratio is of the medians, and beside it the "
        "median of the per-round ratios. The constrained call includes its free warm "
        "start; iterations are summed over fits. Measured on "
        f"{dt.date.today().isoformat()} with Python {platform.python_version()}, numpy "
        f"{np.__version__}, scipy {scipy.__version__}; load average before: "
        f"{ratio_load}; speed gauge after: {gauge_ratio:.0f} us. Target (one fit, "
        "fixed): constrained / free <= 2 at 100 and 10,000 poses.",
        "",
        *table,
        "",
    ]


def monte_carlo_section(trials: int, figures: Path) -> tuple[list[str], float]:
    rows = ["| robot | truth | method | max error p5 / p50 / p95 (mm) | "
            "mean error p50 (mm) |", "|---|---|---|---|---:|"]
    total = 0.0
    for robot in ("6dof", "scara"):
        nominal = load_model(CONFIG / f"paper_{robot}" / "nominal.yaml")
        panels: dict[str, dict[str, np.ndarray]] = {}
        for variant in ("strict", "relax"):
            truth = load_model(CONFIG / f"paper_{robot}" / f"{variant}.yaml")
            t = time.perf_counter()
            study = monte_carlo(Setup(nominal, truth), trials, seed=2024)
            elapsed = time.perf_counter() - t
            if robot == "6dof":
                total += elapsed
            summary = study.summary()
            print(f"  {robot} {variant}: {trials} trials in {elapsed:.1f} s", file=sys.stderr)
            for name, s in summary.items():
                if name == "nominal" and variant == "relax":
                    continue
                mx, mn = s["max_error"], s["mean_error"]
                rows.append(f"| {robot} | {'-' if name == 'nominal' else variant} | {name} | "
                            f"{mx['p5']:.4f} / {mx['p50']:.4f} / {mx['p95']:.4f} | "
                            f"{mn['p50']:.4f} |")
            if variant == "strict":
                panels["(a) nominal"] = {"nominal": study.max_error["nominal"]}
            panels[f"({'b' if variant == 'strict' else 'c'}) {variant}"] = {
                m: study.max_error[m] for m in ("free", "constrained", "projection")}
        figure = "4" if robot == "6dof" else "6"
        error_histograms(panels, figures / f"fig{figure}_{robot}.png", "mm",
                         f"{robot}: {trials} trials (like the paper's Fig. {figure})")
    return rows, total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=1000)
    parser.add_argument("--out", type=Path, default=HERE / "RESULTS.md")
    parser.add_argument("--ratio-only", action="store_true",
                        help="print the constrained-against-free section only")
    parser.add_argument("--gauge-quiet", type=float, metavar="US",
                        help="the speed gauge's reading on this machine when it is quiet, "
                             "from earlier runs (default: the lowest reading of this run)")
    args = parser.parse_args()
    if args.ratio_only:
        print("\n".join(ratio_section()))
        return
    figures = HERE / "figures"
    figures.mkdir(exist_ok=True)
    print("speed ...", file=sys.stderr)
    load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    gauge = reference_workload()
    speed = speed_table()
    gauge_after = reference_workload()
    ratio = ratio_section()
    print("Monte Carlo ...", file=sys.stderr)
    mc, mc_time = monte_carlo_section(args.trials, figures)
    gauge_end = reference_workload()
    quiet_text = (f"{args.gauge_quiet:.0f} us when the machine is quiet (given)"
                  if args.gauge_quiet else
                  f"the lowest reading, {min(gauge, gauge_after, gauge_end):.0f} us, is "
                  "this run's quietest moment")
    lines = [
        "# Benchmark results",
        "",
        f"Made by `make bench` (benchmarks/run.py) on {dt.date.today().isoformat()}: "
        f"{machine()}.",
        "",
        "## Identification speed (paper 6-DoF robot, noise 0.02 mm / 0.0002 rad, whitened)",
        "",
        "Wall time of back-to-back calls in one process, after a second of untimed calls "
        "(the first calls after a pause run slower): the median and the 10th-90th "
        f"percentile range over the calls. Load average before the run: {load}. Speed gauge "
        f"(`reference_workload`, a fixed numpy workload of the same kind): {gauge:.0f} us "
        f"before the table, {gauge_after:.0f} us after, {gauge_end:.0f} us after the Monte "
        f"Carlo; {quiet_text}: the times scale roughly with the gauge. Targets: free 100 "
        "poses <= 3 ms, 10,000 poses <= 0.3 s.",
        "",
        *speed,
        "",
        *ratio,
        f"## Monte Carlo ({args.trials} trials, 100 calibration / 500 verification poses)",
        "",
        "Four-point error (tool points 0 and 100 mm along each axis) between the true and "
        "the calibrated model: per trial the max over the verification poses, then "
        f"percentiles over trials. The 6-DoF study (3 methods x strict/relax) took "
        f"{mc_time:.1f} s on {os.cpu_count()} cores (target: < 60 s). Targets: whitened free "
        "on strict p50 <= 0.03 mm, constrained lower still.",
        "",
        *mc,
        "",
        "![6-DoF](figures/fig4_6dof.png)",
        "![SCARA](figures/fig6_scara.png)",
        "",
    ]
    for name in INCLUDED:
        path = HERE / name
        if path.exists():
            body = path.read_text().strip().splitlines()
            lines += [f"## From benchmarks/{name}", "", *[
                ("#" + line if line.startswith("#") else line) for line in body[1:]], ""]
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
