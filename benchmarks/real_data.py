"""Validation on real measured data (read in place from ../shared/datasets/; the two
sets, their source and licence, and the loader: test/datasets.py and the datasets'
README).

Procedure, the same for both: a fixed split (every fourth sample, index % 4 == 3, held
out); base and tool frames estimated on the training samples (core.measurement.frames: closed form,
then polished with camera-level weights, 1 mm and 0.005 rad); free identification with
each noise setting of SETTINGS, the default (noise estimated, frame by likelihood) among
them; held-out errors of nominal+frames and of each calibrated model: mean/max position
(mm) and orientation (deg), RMS of both, and the position of the measurement frame's
origin seen from the tool (what a wrist camera measures). Robustness: the same over the
four folds (index % 4 == k held out, pooled RMS). Hand tuning: fixed noise over a grid
of orientation-to-position ratios, in both frames. Position-only variants: each set's
tool origin measured as a target point (T0), frames by point-set registration.

Run: .venv/bin/python benchmarks/real_data.py [--datasets DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.analysis.metrics import evaluate
from poe_calibration.core.choice.identify import identify
from poe_calibration.core.choice.options import Options
from poe_calibration.core.choice.result import Result, compliance_decision
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import Fit, FitSpec
from poe_calibration.core.measurement.frames import apply_frames, estimate_frames
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Target
from poe_calibration.errors import PoeCalibrationError

Array = NDArray[np.float64]
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test"))  # the data sets' loader, shared with the tests
from datasets import (  # noqa: E402
    DATASETS,
    SIGMA_ORIENTATION,
    SIGMA_POSITION,
    Errors,
    Problem,
    as_points,
    franka,
    positioner,
    split,
    start_model,
)

# the noise settings compared, the default last
SETTINGS: tuple[tuple[str, FitSpec], ...] = (
    ("fixed 0.02 mm, 0.0002 rad (the default before noise auto)", FitSpec(noise="fixed")),
    ("fixed 1 mm, 0.005 rad (the earlier hand choice)",
     FitSpec(noise="fixed", sigma_position=SIGMA_POSITION, sigma_orientation=SIGMA_ORIENTATION)),
    ("auto, measurement frame", FitSpec(noise_frame="measurement")),
    ("auto, tool frame", FitSpec(noise_frame="tool")),
    ("**auto, frame by likelihood (the default)**", FitSpec()),
)
DEFAULT = SETTINGS[-1][1]
RATIOS = tuple(float(r) for r in np.logspace(-2, 2, 17))  # σ_o/σ_p, rad per m


def run(problem: Problem, options: FitSpec = DEFAULT, fold: int = 3) -> dict[str, object]:
    """Frames, then free identification with ``options``; errors on both sets."""
    train, test = split(problem.samples, fold)
    t0 = time.perf_counter()
    start = start_model(problem, train)
    result = fit(start, train, options)
    seconds = time.perf_counter() - t0
    return {
        "name": problem.name, "samples": len(problem.samples), "train": len(train),
        "test": len(test), "joints": problem.model.n, "parameters": result.parameters,
        "rank": result.rank, "iterations": result.iterations, "converged": result.converged,
        "seconds": seconds, "check": problem.check, "result": result,
        "nominal_train": Errors.of(problem.model, train),
        "frames_train": Errors.of(start, train), "frames_test": Errors.of(start, test),
        "calibrated_train": Errors.of(result.model, train),
        "calibrated_test": Errors.of(result.model, test),
        "model": result.model,
    }


def cross_validated(problem: Problem, options: FitSpec) -> Errors:
    """Held-out errors pooled over the four folds (RMS of RMS, mean of means)."""
    return _pooled([run(problem, options, fold)["calibrated_test"]  # type: ignore[misc]
                    for fold in range(4)])


def hand_tuned(problem: Problem, frame: str, fold: int = 3) -> list[tuple[float, Errors]]:
    """Fixed noise over RATIOS (σ_o/σ_p) in ``frame``: held-out errors per ratio."""
    train, test = split(problem.samples, fold)
    start = start_model(problem, train)
    out = []
    for ratio in RATIOS:
        opt = FitSpec(noise="fixed", noise_frame=frame, sigma_position=1e-3,
                      sigma_orientation=ratio * 1e-3)
        out.append((ratio, Errors.of(fit(start, train, opt).model, test)))
    return out


def run_points(problem: Problem) -> dict[str, object]:
    """Point-set frames, then identification (noise auto), outlier rejection with the
    old default noise and with noise auto; target errors on the held-out samples (mm)."""
    train, test = split(problem.samples)
    est = estimate_frames(problem.model, train)
    start = apply_frames(problem.model, est)
    result = fit(start, train)
    mm = problem.model.metres_per_unit * 1e3
    out: dict[str, object] = {
        "name": problem.name, "train": len(train), "test": len(test),
        "frames_before": est.before.rms_position * mm,
        "frames_after": est.after.rms_position * mm, "result": result,
        "frames_test": evaluate(start, test).rms_position * mm,
        "calibrated_test": evaluate(result.model, test).rms_position * mm,
    }
    for label, opt in (("fixed", Options(method="free", compliance="off", noise="fixed")),
                       ("auto", Options(method="free", compliance="off"))):
        try:
            res = identify(start, train, opt)
            out[f"reject_{label}"] = (f"{len(res.outliers)} of {len(train)} set aside, held-out "
                                      f"RMS {evaluate(res.model, test).rms_position * mm:.3f} mm")
        except PoeCalibrationError as exc:
            out[f"reject_{label}"] = f"error (exit 2): {str(exc)[:110]}..."
    return out


SIM_P, SIM_O = 0.05, 1e-3  # mm, rad per axis: the simulated pose noise


def simulations(seeds: int = 10) -> list[str]:
    """Model error against a known truth: the paper's 6-DoF robot (strict) with 200
    noisy poses, noise drawn in either frame (SIM_P, SIM_O per axis); a laser tracker's
    200 points of 3 targets whose noise differs (0.01, 0.02, 0.04 mm); and a Franka-like
    wrist camera (the real set's joints, its calibrated model as the truth, camera noise
    at the level estimated on it). Four-point error against the truth on held-out
    joints (target error for the tracker), mean over the noise draws."""
    from poe_calibration.core.analysis.metrics import model_error
    from poe_calibration.core.measurement.noise import Noise
    from poe_calibration.core.model.model import random_theta
    from poe_calibration.core.planning.simulate import camera_noise, tracker_noise
    from poe_calibration.io.model_yaml import load_model

    config = Path(__file__).resolve().parents[1] / "config" / "paper_6dof"
    nominal, truth = load_model(config / "nominal.yaml"), load_model(config / "strict.yaml")
    noise = {"measurement": tracker_noise, "tool": camera_noise}
    lines = ["| setup | noise drawn in | fixed, true sigma and frame | fixed 0.02 mm, 0.0002 rad "
             "| auto, measurement | auto, tool | **default (auto, frame by likelihood)** | "
             "frame picked | sigma_p / true | sigma_o / true |", "|---" * 10 + "|"]
    for frame, draw in noise.items():
        errs: dict[str, list[float]] = {}
        picked, ratios = [], []
        for seed in range(seeds):
            rng = np.random.default_rng([seed, 7])
            theta, theta_v = random_theta(nominal, 200, rng), random_theta(nominal, 300, rng)
            samples = Samples(nominal.joint_names, theta, draw(
                Chain.from_model(truth).forward(theta), SIM_P, SIM_O, rng))
            for key, opt in (("oracle", FitSpec(noise="fixed", noise_frame=frame,
                                                sigma_position=SIM_P, sigma_orientation=SIM_O)),
                             ("old", FitSpec(noise="fixed")),
                             ("meas", FitSpec(noise_frame="measurement")),
                             ("tool", FitSpec(noise_frame="tool")), ("default", DEFAULT)):
                res = fit(nominal, samples, opt)
                errs.setdefault(key, []).append(float(model_error(res.model, truth,
                                                                  theta_v).mean()))
                if key == "default":
                    picked.append(res.noise.noise.frame)  # type: ignore[union-attr]
                    ratios.append((res.sigma_position / SIM_P, res.sigma_orientation / SIM_O))
        r = np.array(ratios)
        lines.append(f"| paper 6-DoF, 200 poses (mm) | {frame} | "
                     + " | ".join(f"{np.mean(errs[k]):.4f}" for k in
                                  ("oracle", "old", "meas", "tool", "default"))
                     + f" | {picked.count(frame)}/{seeds} {frame} | {r[:, 0].min():.3f}-"
                       f"{r[:, 0].max():.3f} | {r[:, 1].min():.3f}-{r[:, 1].max():.3f} |")
    # the tracker: per-target noise
    sigmas = np.array([0.01, 0.02, 0.04])
    targets = tuple(Target(f"T{i}", np.array(p)) for i, p in enumerate(
        [[0.0, -20.0, 40.0], [45.0, 10.0, 40.0], [-10.0, 30.0, 60.0]]))
    t_nom = dataclasses.replace(nominal, targets=targets)
    t_true = dataclasses.replace(truth, targets=targets)
    errs, ratios = {}, []
    for seed in range(seeds):
        rng = np.random.default_rng([seed, 9])
        theta = random_theta(nominal, 200, rng)
        markers = np.arange(200) % 3
        x = Chain.from_model(t_true).points(theta, markers)[0]
        x += rng.normal(size=x.shape) * sigmas[markers, None]
        samples = Samples.of_points(nominal.joint_names, theta, x, markers)
        theta_v = random_theta(nominal, 300, rng)
        m_v = np.arange(300) % 3
        want = Chain.from_model(t_true).points(theta_v, m_v)[0]
        oracle = Noise("measurement", np.repeat(sigmas[:, None], 3, axis=1), np.ones(3))
        for key, res in (("oracle", fit(t_nom, samples, FitSpec(noise="fixed"),
                                             noise=oracle)),
                         ("old", fit(t_nom, samples, FitSpec(noise="fixed"))),
                         ("default", fit(t_nom, samples))):
            got = Chain.from_model(res.model).points(theta_v, m_v)[0]
            errs.setdefault(key, []).append(float(np.linalg.norm(got - want, axis=1).mean()))
            if key == "default":
                est = np.sqrt(np.mean(res.noise.noise.position ** 2, axis=1))  # type: ignore[union-attr]
                ratios.append(est / sigmas)
    r = np.array(ratios)
    lines.append(f"| laser tracker, 3 targets, 200 points (mm) | measurement | "
                 f"{np.mean(errs['oracle']):.4f} | {np.mean(errs['old']):.4f} | "
                 f"{np.mean(errs['default']):.4f} | - | {np.mean(errs['default']):.4f} | "
                 f"(points) | {r.min():.3f}-{r.max():.3f} per target | - |")
    row, note = franka_like(2 * seeds)
    return [*lines, row, "", note]


def franka_like(seeds: int, root: Path = DATASETS) -> tuple[str, str]:
    """The Franka row of ``simulations``: truth = the set calibrated on all its samples
    (frames and default noise), camera noise of the level estimated on it, the real
    joints and split; errors in mm."""
    from poe_calibration.core.analysis.metrics import model_error
    from poe_calibration.core.planning.simulate import camera_noise

    problem = franka(root)
    truth = fit(start_model(problem, problem.samples), problem.samples).model
    sp, so = 5.15e-4, 2.21e-3  # m, rad: the estimate on the real set
    g = Chain.from_model(truth).forward(problem.samples.theta)
    errs: dict[str, list[float]] = {}
    held: dict[str, list[float]] = {}
    picked, ratios = [], []
    for seed in range(seeds):
        rng = np.random.default_rng([seed, 8])
        sim = dataclasses.replace(problem, samples=Samples(
            problem.samples.joint_names, problem.samples.theta, camera_noise(g, sp, so, rng)))
        train, test = split(sim.samples)
        start = start_model(sim, train)
        for key, opt in (("oracle", FitSpec(noise="fixed", noise_frame="tool",
                                            sigma_position=sp, sigma_orientation=so)),
                         ("old", FitSpec(noise="fixed")),
                         ("meas", FitSpec(noise_frame="measurement")),
                         ("tool", FitSpec(noise_frame="tool")), ("default", DEFAULT)):
            res = fit(start, train, opt)
            errs.setdefault(key, []).append(
                float(model_error(res.model, truth, test.theta).mean()) * 1e3)
            held.setdefault(key, []).append(Errors.of(res.model, test).rms_position)
            if key == "default":
                picked.append(res.noise.noise.frame)  # type: ignore[union-attr]
                ratios.append((res.sigma_position / sp, res.sigma_orientation / so))
    r = np.array(ratios)
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in held.items()}
    return ("| Franka-like wrist camera, 86 train poses (mm) | tool | "
            + " | ".join(f"{np.mean(errs[k]):.4f}" for k in
                         ("oracle", "old", "meas", "tool", "default"))
            + f" | {picked.count('tool')}/{seeds} tool | {r[:, 0].min():.3f}-"
              f"{r[:, 0].max():.3f} | {r[:, 1].min():.3f}-{r[:, 1].max():.3f} |",
            "Franka-like, the held-out RMS camera position against its noisy measurement "
            f"(the real set's metric): default {rms['default']:.3f} mm, auto measurement "
            f"{rms['meas']:.3f} mm, old default {rms['old']:.3f} mm.")


def _row(label: str, e: Errors) -> str:
    return (f"| {label} | {e.mean_position:.3f} | {e.max_position:.3f} | "
            f"{e.mean_orientation:.4f} | {e.max_orientation:.4f} | {e.rms_position:.3f} | "
            f"{e.rms_orientation:.4f} | {e.rms_seen_from_tool:.3f} |")


HEADER = ["| model | mean pos (mm) | max pos (mm) | mean rot (deg) | max rot (deg) | "
          "RMS pos (mm) | RMS rot (deg) | RMS seen from tool (mm) |",
          "|---|---|---|---|---|---|---|---|"]


def _noise(result: Fit) -> str:
    est = result.noise
    if est is None:
        return "-"
    nz = est.noise
    rot = "" if result.position_only else f", sigma_o {nz.sigma_orientation * 1e3:.4g} mrad"
    return (f"{est.mode}, {nz.frame}: sigma_p {nz.sigma_position * 1e3:.4g} mm{rot}, "
            f"{est.refits} fits, χ²/dof {est.chi2 / max(est.dof, 1):.4g}")


def report_set(problem: Problem) -> list[str]:
    """The tables of one data set."""
    runs = [(label, opt, run(problem, opt)) for label, opt in SETTINGS]
    first = runs[-1][2]
    lines = [f"### {problem.name}", "",
             f"{first['samples']} samples ({first['train']} train, {first['test']} held out), "
             f"{first['joints']} joints, {first['parameters']} parameters (rank "
             f"{first['rank']}), default: {first['iterations']} LM iterations over the refits, "
             f"{first['seconds']:.2f} s (frames + identification).", "",
             "Held out (fold 3, index % 4 == 3):", "", *HEADER,
             _row("nominal + frames", first["frames_test"])]  # type: ignore[arg-type]
    lines += [_row(label, r["calibrated_test"]) for label, _, r in runs]  # type: ignore[arg-type]
    lines += ["", "Noise per setting (estimated, or as stated):", ""]
    lines += [f"- {label}: {_noise(r['result'])}" for label, _, r in runs]  # type: ignore[arg-type]
    if problem.check:
        lines += ["", "Nominal check: " + ", ".join(f"{k} = {v:.4g}" for k, v in
                                                     problem.check.items())]
    lines += ["", "Four folds (each quarter held out once; pooled):", "", *HEADER]
    lines += [_row(label, cross_validated(problem, opt)) for label, opt in SETTINGS]
    default = first["calibrated_test"]
    for frame in ("measurement", "tool"):
        grid = hand_tuned(problem, frame)
        best_p = min(grid, key=lambda g: g[1].rms_position)
        best_o = min(grid, key=lambda g: g[1].rms_orientation)
        both = [r for r, e in grid if e.rms_position < default.rms_position  # type: ignore[attr-defined]
                and e.rms_orientation < default.rms_orientation]  # type: ignore[attr-defined]
        lines += ["", f"Hand tuning, fixed noise in the {frame} frame, sigma_o/sigma_p from "
                  f"{RATIOS[0]:g} to {RATIOS[-1]:g} rad/m ({len(RATIOS)} values), fold 3: "
                  f"best RMS position {best_p[1].rms_position:.3f} mm (at {best_p[0]:.3g}, "
                  f"RMS rot {best_p[1].rms_orientation:.4f}°), best RMS orientation "
                  f"{best_o[1].rms_orientation:.4f}° (at {best_o[0]:.3g}, RMS pos "
                  f"{best_o[1].rms_position:.3f} mm); better than the default in both: "
                  + (", ".join(f"{r:.3g}" for r in both) if both else "none") + "."]
    return [*lines, ""]


def report_points(problem: Problem) -> list[str]:
    r = run_points(as_points(problem))
    return [f"### {r['name']}", "",
            f"{r['train']} train, {r['test']} held out. Frames (point-set registration): "
            f"RMS {r['frames_before']:.2f} -> {r['frames_after']:.3f} mm (train). Held-out "
            f"target RMS: nominal + frames {r['frames_test']:.3f} mm, calibrated "
            f"{r['calibrated_test']:.3f} mm; noise {_noise(r['result'])}.",  # type: ignore[arg-type]
            "", f"- outliers auto, --noise fixed (0.02 mm): {r['reject_fixed']}",
            f"- outliers auto, noise auto (the default): {r['reject_auto']}", ""]


def report(problems: list[Problem]) -> str:
    """Markdown of every data set."""
    lines = [f"Machine: {platform.machine()} {platform.system()} {platform.release()}, "
             f"Python {sys.version.split()[0]}, numpy {np.__version__}; date "
             f"{time.strftime('%Y-%m-%d')}.", "",
             "### The default calibration, and few or dirty samples", "",
             "What `poe-calibrate calibrate` does with no option (method and compliance "
             "auto, outliers set aside, repeated rows fitted once) on the training samples, "
             "held-out errors on fold 3; then on 13 postures spread over the session (the "
             "free fit cannot check itself on them), with one training sample 50 mm off, "
             "and with 40 samples appended again.", "", *report_default(problems), ""]
    for p in problems:
        lines += report_set(p)
    for p in problems:
        lines += report_points(p)
    lines += ["### Simulations: model error against the truth (four-point, mean)", "",
              *simulations(), ""]
    return "\n".join(lines)


def calibrate(problem: Problem, options: Options | None = None, fold: int = 3,
              rows: slice | None = None, samples: Samples | None = None
              ) -> tuple[Result, Errors]:
    """The calibration as ``calibrate`` runs it (the defaults unless ``options``) on the
    training samples (or a slice of them) of ``samples`` (default the problem's), from
    the nominal moved onto their frames; the held-out errors."""
    train, test = split(samples if samples is not None else problem.samples, fold)
    if rows is not None:
        train = train.subset(rows)
    result = identify(start_model(problem, train), train, options)
    return result, Errors.of(result.model, test)


def report_default(problems: list[Problem]) -> list[str]:
    """The default calibration on each set, what it chose and set aside; then the same
    on few postures, with one gross outlier and with rows written twice."""
    lines = ["| data set | case | fitted | samples used | set aside | mean pos (mm) | "
             "RMS pos (mm) | mean rot (deg) |", "|---|---|---|---|---|---|---|---|"]

    def row(name: str, case: str, result: Result, e: Errors) -> str:
        aside = len(result.outliers) + len(result.duplicates)
        return (f"| {name} | {case} | {result.fitted} | {result.samples_used} | {aside} | "
                f"{e.mean_position:.3f} | {e.rms_position:.3f} | {e.mean_orientation:.4f} |")

    for p in problems:
        result, e = calibrate(p)
        lines.append(row(p.name, "all training samples", result, e))
        few = slice(0, 52, 4)  # 13 postures spread over the session
        for case, opt in (("13 postures, default", None),
                          ("13 postures, free forced", Options(
                              method="free", compliance="off", allow_few_samples=True)),
                          ("13 postures, frames only", Options(method="frames",
                                                               compliance="off"))):
            try:
                result, e = calibrate(p, opt, rows=few)
            except PoeCalibrationError as err:
                lines.append(f"| {p.name} | {case} | refused: {str(err)[:80]} | | | | | |")
                continue
            lines.append(row(p.name, case, result, e))
        poses = p.samples.poses.copy()
        poses[10, 2, 3] += 0.05  # m: one training sample 50 mm off
        dirty = dataclasses.replace(p.samples, poses=poses)
        for case, opt in (("one sample 50 mm off, default", None),
                          ("one sample 50 mm off, --outliers off", Options(outliers="off"))):
            result, e = calibrate(p, opt, samples=dirty)
            lines.append(row(p.name, case, result, e))
        train, test = split(p.samples)
        twice = Samples.concatenate([train, train.subset(np.arange(40))])
        result = identify(start_model(p, train), twice)
        lines.append(row(p.name, "40 training samples written twice", result,
                         Errors.of(result.model, test)))
    return lines


def report_compliance(problems: list[Problem]) -> str:
    """Held-out errors of the default calibration with the compliance term off, on and
    auto, each fold pooled, and what ``auto`` decided in each fold."""
    lines = ["| data set | compliance | " + HEADER[0].split("| model | ", 1)[1],
             "|---|---|---|---|---|---|---|---|---|---|"]
    decisions = []
    for p in problems:
        for mode in ("off", "on", "auto"):
            try:
                errs = [calibrate(p, Options(compliance=mode), fold)[1] for fold in range(4)]
            except PoeCalibrationError as err:
                lines.append(f"| {p.name} | {mode} | {err} |")
                continue
            lines.append(f"| {p.name} | {mode} " + _row("", _pooled(errs))[len("|  "):])
        for fold in range(4):
            result, _ = calibrate(p, Options(compliance="auto"), fold)
            decision = compliance_decision(result)
            decisions.append(f"- {p.name}, fold {fold}: {result.fitted}; "
                             f"{decision.get('reason', '-')}")
    return "\n".join([*lines, "", *decisions])


def _pooled(errs: list[Errors]) -> Errors:
    pooled = {f.name: float(np.mean([getattr(e, f.name) for e in errs]))
              for f in dataclasses.fields(Errors)}
    for f in ("rms_position", "rms_orientation", "rms_seen_from_tool"):
        pooled[f] = float(np.sqrt(np.mean([getattr(e, f) ** 2 for e in errs])))
    pooled["max_position"] = max(e.max_position for e in errs)
    pooled["max_orientation"] = max(e.max_orientation for e in errs)
    return Errors(**pooled)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datasets", type=Path, default=DATASETS)
    parser.add_argument("--compliance", action="store_true",
                        help="only the table with and without the joint-compliance term")
    args = parser.parse_args(argv)
    if not args.datasets.is_dir():
        print(f"datasets folder {args.datasets} not found", file=sys.stderr)
        return 2
    problems = [positioner(args.datasets), franka(args.datasets)]
    print(report_compliance(problems) if args.compliance else report(problems))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
