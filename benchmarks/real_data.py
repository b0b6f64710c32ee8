"""Validation on real measured data (read in place from ../shared/datasets/).

Two data sets measured by other projects (credit and licences: benchmarks/REAL_DATA.md
and the datasets' README):

- two_axis_positioner (ROS-Industrial industrial_calibration, Apache-2.0): a 2-joint
  positioner carrying a target seen by a fixed camera. Measurement frame: the camera;
  tool: the target. Nominal: the example's standard-DH rows and initial guesses.
- franka_fr3_wrist_camera (PhilNad/robot-arm-kinematic-calibration, MIT): a Franka FR3
  with a wrist camera looking at a fixed board. Measurement frame: the board; tool: the
  camera. Nominal: the published modified-DH table, flange 0.107 m, camera-mount guess.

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
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from poe_calibration.core.analysis.metrics import evaluate
from poe_calibration.core.choice.robust import fit_without_outliers
from poe_calibration.core.fit.identify import Options, Result, identify
from poe_calibration.core.measurement.frames import apply_frames, estimate_frames
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.dh import model_from_dh
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, Target
from poe_calibration.core.spatial import se3
from poe_calibration.errors import PoeCalibrationError

Array = NDArray[np.float64]
ROOT = Path(__file__).resolve().parents[1]
DATASETS = Path(os.environ.get("POE_DATASETS", ROOT.parent / "shared" / "datasets"))
SIGMA_POSITION = 1e-3  # m: a camera's board/target pose, millimetre level
SIGMA_ORIENTATION = 5e-3  # rad (~0.3°)
PI = np.pi


@dataclass(frozen=True)
class Problem:
    name: str
    model: Model  # nominal, in the robot's base frame (metres)
    samples: Samples  # in the measurement frame
    check: dict[str, float]  # sanity checks of the nominal model, if any


# the noise settings compared, the default last
SETTINGS: tuple[tuple[str, Options], ...] = (
    ("fixed 0.02 mm, 0.0002 rad (the default before noise auto)", Options(noise="fixed")),
    ("fixed 1 mm, 0.005 rad (the earlier hand choice)",
     Options(noise="fixed", sigma_position=SIGMA_POSITION, sigma_orientation=SIGMA_ORIENTATION)),
    ("auto, measurement frame", Options(noise_frame="measurement")),
    ("auto, tool frame", Options(noise_frame="tool")),
    ("**auto, frame by likelihood (the default)**", Options()),
)
DEFAULT = SETTINGS[-1][1]
RATIOS = tuple(float(r) for r in np.logspace(-2, 2, 17))  # σ_o/σ_p, rad per m


@dataclass(frozen=True)
class Errors:
    """Pose errors over a sample set: position (mm) and orientation (deg) mean, max and
    RMS, and the RMS position of the measurement frame's origin seen from the tool."""

    mean_position: float
    max_position: float
    mean_orientation: float
    max_orientation: float
    rms_position: float = float("nan")
    rms_orientation: float = float("nan")
    rms_seen_from_tool: float = float("nan")

    @staticmethod
    def of(model: Model, samples: Samples) -> Errors:
        g = Chain.from_model(model).forward(samples.theta)
        mm = model.metres_per_unit * 1e3
        dp = np.linalg.norm(samples.poses[:, :3, 3] - g[:, :3, 3], axis=1) * mm
        rel = np.einsum("mji,mjk->mik", g[:, :3, :3], samples.poses[:, :3, :3])
        ang = np.degrees(Rotation.from_matrix(rel).magnitude())
        seen = np.linalg.norm(se3.inverse(g)[:, :3, 3] - se3.inverse(samples.poses)[:, :3, 3],
                              axis=1) * mm
        return Errors(float(dp.mean()), float(dp.max()), float(ang.mean()), float(ang.max()),
                      _rms(dp), _rms(ang), _rms(seen))


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def positioner(root: Path = DATASETS) -> Problem:
    """two_axis_positioner: DH rows (d, θ, r, α) = (0, 0, 0, −π/2), (−0.475, −π/2, 0, 0),
    base offset (2.2, 0, 1.6) m rotated +π/2 about x in the world; the camera's guess at
    world (2.2, 0.7, 1.075), identity; the target guess from pose_initial_guesses.yaml."""
    folder = root / "two_axis_positioner"
    raw = yaml.safe_load((folder / "measurements.yaml").read_text())
    guesses = yaml.safe_load((folder / "pose_initial_guesses.yaml").read_text())
    keys = sorted(raw)  # capture stamps: a fixed, reproducible order
    theta = np.array([raw[k]["target_joints"] for k in keys], dtype=float)
    pos = np.array([[raw[k]["pose"][c] for c in "xyz"] for k in keys], dtype=float)
    quat = np.array([[raw[k]["pose"][c] for c in ("qx", "qy", "qz", "qw")] for k in keys])
    poses = se3.from_pose(pos, quat / np.linalg.norm(quat, axis=1, keepdims=True))

    def guess(name: str) -> Array:
        g = guesses[name]
        return se3.from_pose([g["x"], g["y"], g["z"]], [g["qx"], g["qy"], g["qz"], g["qw"]])

    base = np.eye(4)
    base[:3, :3] = Rotation.from_euler("x", PI / 2).as_matrix()
    base[:3, 3] = [2.2, 0.0, 1.6]
    camera = guess("camera_mount_to_camera_guess")  # world → camera
    model = model_from_dh([(0.0, 0.0, 0.0, -PI / 2), (-0.475, -PI / 2, 0.0, 0.0)], "dh",
                          base=se3.inverse(camera) @ base,
                          tool=guess("target_mount_to_target_guess"),
                          limits=[(-PI, PI), (-2 * PI, 2 * PI)],
                          name="two_axis_positioner_nominal",
                          source="industrial_calibration example DH")
    return Problem("two_axis_positioner", model,
                   Samples(model.joint_names, theta, poses), {})


def franka(root: Path = DATASETS) -> Problem:
    """franka_fr3_wrist_camera: the published FR3 MDH table, flange 0.107 m along z7,
    camera mount guess (94.5, −9, 40.55) mm rotated 90° about z of the flange. The
    controller's own flange poses (tcp_poses) check the table."""
    with np.load(root / "franka_fr3_wrist_camera" / "calib_data.npz") as z:
        theta, cams, tcp = z["joint_positions"], z["camera_poses"], z["tcp_poses"]
    a = (0, 0, 0, 0.0825, -0.0825, 0, 0.088)
    d = (0.333, 0, 0.316, 0, 0.384, 0, 0)
    alpha = (0, -PI / 2, PI / 2, PI / 2, -PI / 2, PI / 2, PI / 2)
    flange = np.eye(4)
    flange[2, 3] = 0.107
    mount = np.eye(4)
    mount[:3, :3] = Rotation.from_euler("z", PI / 2).as_matrix()
    mount[:3, 3] = [0.0945, -0.009, 0.04055]
    rows = [(d[i], 0.0, a[i], alpha[i]) for i in range(7)]
    limits = [(-2.7437, 2.7437), (-1.7837, 1.7837), (-2.9007, 2.9007), (-3.0421, -0.1518),
              (-2.8065, 2.8065), (0.5445, 4.5169), (-3.0159, 3.0159)]
    flange_model = model_from_dh(rows, "mdh", tool=flange)
    g = Chain.from_model(flange_model).forward(theta)
    # tcp_poses: the controller's flange pose turned 45° about z (its EE convention)
    rel = se3.inverse(g) @ tcp
    check = {"tcp_vs_mdh_position_mm": float(np.abs(rel[:, :3, 3]).max() * 1e3),
             "tcp_vs_mdh_tilt_deg": float(np.degrees(np.abs(np.arccos(np.clip(
                 rel[:, 2, 2], -1, 1))).max())),
             "tcp_about_z_deg": float(np.degrees(np.median(np.arctan2(rel[:, 1, 0],
                                                                      rel[:, 0, 0]))))}
    model = model_from_dh(rows, "mdh", tool=flange @ mount, limits=limits,
                          name="franka_fr3_nominal", source="Franka FR3 published MDH")
    return Problem("franka_fr3_wrist_camera", model,
                   Samples(model.joint_names, theta, cams), check)


def split(samples: Samples, fold: int = 3) -> tuple[Samples, Samples]:
    """(training, held-out): every fourth sample (index % 4 == fold, default 3) held out."""
    held = np.arange(len(samples)) % 4 == fold
    return samples.subset(~held), samples.subset(held)


def start_model(problem: Problem, train: Samples) -> Model:
    """The nominal model moved onto the frames estimated on ``train``."""
    est = estimate_frames(problem.model, train, sigma_position=SIGMA_POSITION,
                          sigma_orientation=SIGMA_ORIENTATION)
    return apply_frames(problem.model, est)


def run(problem: Problem, options: Options = DEFAULT, fold: int = 3) -> dict[str, object]:
    """Frames, then free identification with ``options``; errors on both sets."""
    train, test = split(problem.samples, fold)
    t0 = time.perf_counter()
    start = start_model(problem, train)
    result = identify(start, train, options)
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


def cross_validated(problem: Problem, options: Options) -> Errors:
    """Held-out errors pooled over the four folds (RMS of RMS, mean of means)."""
    errs = [run(problem, options, fold)["calibrated_test"] for fold in range(4)]
    pooled = {f.name: float(np.mean([getattr(e, f.name) for e in errs]))
              for f in dataclasses.fields(Errors)}
    for f in ("rms_position", "rms_orientation", "rms_seen_from_tool"):
        pooled[f] = float(np.sqrt(np.mean([getattr(e, f) ** 2 for e in errs])))
    pooled["max_position"] = max(e.max_position for e in errs)
    pooled["max_orientation"] = max(e.max_orientation for e in errs)
    return Errors(**pooled)


def hand_tuned(problem: Problem, frame: str, fold: int = 3) -> list[tuple[float, Errors]]:
    """Fixed noise over RATIOS (σ_o/σ_p) in ``frame``: held-out errors per ratio."""
    train, test = split(problem.samples, fold)
    start = start_model(problem, train)
    out = []
    for ratio in RATIOS:
        opt = Options(noise="fixed", noise_frame=frame, sigma_position=1e-3,
                      sigma_orientation=ratio * 1e-3)
        out.append((ratio, Errors.of(identify(start, train, opt).model, test)))
    return out


def as_points(problem: Problem) -> Problem:
    """The set as a tracker would see it: the tool origin as a target point T0."""
    model = dataclasses.replace(problem.model, targets=(Target("T0", np.zeros(3)),))
    s = problem.samples
    return Problem(problem.name + " (positions only)", model,
                   Samples.of_points(s.joint_names, s.theta, s.positions,
                                     np.zeros(len(s), dtype=int)), {})


def run_points(problem: Problem) -> dict[str, object]:
    """Point-set frames, then identification (noise auto), outlier rejection with the
    old default noise and with noise auto; target errors on the held-out samples (mm)."""
    train, test = split(problem.samples)
    est = estimate_frames(problem.model, train)
    start = apply_frames(problem.model, est)
    result = identify(start, train)
    mm = problem.model.metres_per_unit * 1e3
    out: dict[str, object] = {
        "name": problem.name, "train": len(train), "test": len(test),
        "frames_before": est.before.rms_position * mm,
        "frames_after": est.after.rms_position * mm, "result": result,
        "frames_test": evaluate(start, test).rms_position * mm,
        "calibrated_test": evaluate(result.model, test).rms_position * mm,
    }
    for label, opt in (("fixed", Options(noise="fixed")), ("auto", DEFAULT)):
        try:
            res, dropped = fit_without_outliers(start, train, opt)
            out[f"reject_{label}"] = (f"{len(dropped)} of {len(train)} dropped, held-out RMS "
                                      f"{evaluate(res.model, test).rms_position * mm:.3f} mm")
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
            for key, opt in (("oracle", Options(noise="fixed", noise_frame=frame,
                                                sigma_position=SIM_P, sigma_orientation=SIM_O)),
                             ("old", Options(noise="fixed")),
                             ("meas", Options(noise_frame="measurement")),
                             ("tool", Options(noise_frame="tool")), ("default", DEFAULT)):
                res = identify(nominal, samples, opt)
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
        for key, res in (("oracle", identify(t_nom, samples, Options(noise="fixed"),
                                             noise=oracle)),
                         ("old", identify(t_nom, samples, Options(noise="fixed"))),
                         ("default", identify(t_nom, samples))):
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
    truth = identify(start_model(problem, problem.samples), problem.samples).model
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
        for key, opt in (("oracle", Options(noise="fixed", noise_frame="tool",
                                            sigma_position=sp, sigma_orientation=so)),
                         ("old", Options(noise="fixed")),
                         ("meas", Options(noise_frame="measurement")),
                         ("tool", Options(noise_frame="tool")), ("default", DEFAULT)):
            res = identify(start, train, opt)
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


def _noise(result: Result) -> str:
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
            "", f"- --reject-outliers, --noise fixed (0.02 mm): {r['reject_fixed']}",
            f"- --reject-outliers, default (noise auto): {r['reject_auto']}", ""]


def report(problems: list[Problem]) -> str:
    """Markdown of every data set."""
    lines = [f"Machine: {platform.machine()} {platform.system()} {platform.release()}, "
             f"Python {sys.version.split()[0]}, numpy {np.__version__}; date "
             f"{time.strftime('%Y-%m-%d')}.", ""]
    for p in problems:
        lines += report_set(p)
    for p in problems:
        lines += report_points(p)
    lines += ["### Simulations: model error against the truth (four-point, mean)", "",
              *simulations(), ""]
    return "\n".join(lines)


def report_compliance(problems: list[Problem]) -> str:
    """Held-out errors with and without the joint-compliance term (core.model.compliance), the
    default noise, each fold, and what ``auto`` decided in each."""
    lines = ["| data set | compliance | " + HEADER[0].split("| model | ", 1)[1],
             "|---|---|---|---|---|---|---|---|---|---|"]
    decisions = []
    for p in problems:
        for mode in ("off", "on", "auto"):
            opt = dataclasses.replace(DEFAULT, compliance=mode)
            try:
                e = cross_validated(p, opt)
            except PoeCalibrationError as err:
                lines.append(f"| {p.name} | {mode} | {err} |")
                continue
            lines.append(f"| {p.name} | {mode} " + _row("", e)[len("|  "):])
        for fold in range(4):
            r = run(p, dataclasses.replace(DEFAULT, compliance="auto"), fold)["result"]
            sel = r.compliance  # type: ignore[attr-defined]
            decisions.append(f"- {p.name}, fold {fold}: {sel.reason if sel else '-'}")
    return "\n".join([*lines, "", *decisions])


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
