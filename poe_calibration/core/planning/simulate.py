"""The paper's simulations (III.E, IV.C): Monte Carlo calibration of a nominal model
against a known true robot.

Each trial draws calibration poses uniformly within the joint limits, measures the
true robot's tool pose with Gaussian noise (position σ_p per coordinate, orientation a
spatial rotation vector with σ_o per component), identifies the nominal model with
every method, and scores each result on fresh noise-free verification poses with the
four-point metric (``metrics``). Trials are seeded by (seed, trial index), so results do
not depend on how trials are spread over processes.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from poe_calibration.core.analysis.metrics import arm_of, four_point_error
from poe_calibration.core.blas import single_blas_thread
from poe_calibration.core.errors import PoeCalibrationError
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import PAPER_METHODS, FitSpec, Method, NoiseMode, Weighting
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.measurement.sanity import check_scale
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, random_theta
from poe_calibration.core.spatial import se3

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Setup:
    """One Monte Carlo study (the paper's: 100 / 500 poses, 0.02 mm, 0.0002 rad)."""

    nominal: Model
    truth: Model
    methods: tuple[Method, ...] = PAPER_METHODS
    weighting: Weighting = "whiten"
    calibration_poses: int = 100
    verification_poses: int = 500
    sigma_position: float | None = None  # model units; default: the nominal's measurement
    sigma_orientation: float | None = None
    noise: NoiseMode = "fixed"  # the paper whitens with the known noise; "auto" estimates it
    compliance: str = "off"  # the paper's model is geometric; on/auto add the gravity term

    def sigmas(self) -> tuple[float, float]:
        meas = self.nominal.default_measurement()
        return (self.sigma_position or meas.sigma_position,
                self.sigma_orientation or meas.sigma_orientation)


def tracker_noise(g: Array, sigma_p: float | Array, sigma_o: float | Array,
                  rng: np.random.Generator) -> Array:
    """``g`` (…, 4, 4) as a tracker measures it: a spatial rotation-vector error with
    ``sigma_o`` per component, then ``sigma_p`` per position coordinate (one number, or
    three per axis of the measurement frame; a zero sigma draws nothing). The one noise
    model of the simulations, the simulator node and the node tests (noise frame
    ``measurement``, ``core.measurement.noise``)."""
    out = np.array(g, dtype=float)
    shape = (*out.shape[:-2], 3)
    if np.any(np.asarray(sigma_o) > 0):
        rot = Rotation.from_rotvec(rng.normal(0.0, sigma_o, shape).reshape(-1, 3))
        out[..., :3, :3] = rot.as_matrix().reshape(*shape, 3) @ out[..., :3, :3]
    if np.any(np.asarray(sigma_p) > 0):
        out[..., :3, 3] += rng.normal(0.0, sigma_p, shape)
    return out


def camera_noise(g: Array, sigma_p: float | Array, sigma_o: float | Array,
                 rng: np.random.Generator) -> Array:
    """``g`` (…, 4, 4) as a camera on the tool measures it, seeing a fixed board (the
    measurement frame): the board's pose in the camera, g⁻¹, gets a rotation-vector
    error (``sigma_o``) and a position error (``sigma_p``), one number or three along
    the camera's (the tool's) axes, as ``tracker_noise`` draws them; g_meas is its
    inverse (noise frame ``tool``, ``core.measurement.noise``)."""
    return se3.inverse(tracker_noise(se3.inverse(np.asarray(g, dtype=float)), sigma_p,
                                     sigma_o, rng))


def measure(truth: Model, theta: Array, sigma_p: float, sigma_o: float,
            rng: np.random.Generator) -> Array:
    """Noisy measured tool poses of the true robot at ``theta``."""
    return tracker_noise(Chain.from_model(truth).forward(theta), sigma_p, sigma_o, rng)


def measure_points(truth: Model, theta: Array, sigma_p: float,
                   rng: np.random.Generator) -> tuple[Array, NDArray[np.int_]]:
    """Noisy positions of the true robot's targets, each pose seeing one target in
    turn (a laser tracker following one reflector at a time)."""
    markers = np.arange(theta.shape[0]) % len(truth.targets)
    x, _ = Chain.from_model(truth).points(theta, markers)
    return x + rng.normal(0.0, sigma_p, x.shape), markers


def simulated_samples(setup: Setup, rng: np.random.Generator) -> Samples:
    """One trial's calibration samples."""
    theta = random_theta(setup.nominal, setup.calibration_poses, rng)
    sigma_p, sigma_o = setup.sigmas()
    return Samples(setup.nominal.joint_names, theta,
                   measure(setup.truth, theta, sigma_p, sigma_o, rng))


def trial_samples(setup: Setup, seed: int, trial: int) -> Samples:
    """The calibration samples trial ``trial`` of a study seeded ``seed`` fits."""
    return simulated_samples(setup, np.random.default_rng([seed, trial]))


@single_blas_thread
def run_trial(setup: Setup, seed: int, trial: int) -> Array:
    """(1 + methods, 2): per-trial (max, mean) verification error, nominal first."""
    rng = np.random.default_rng([seed, trial])
    samples = simulated_samples(setup, rng)  # = trial_samples(setup, seed, trial)
    theta_v = random_theta(setup.nominal, setup.verification_poses, rng)
    sigma_p, sigma_o = setup.sigmas()
    out = np.full((1 + len(setup.methods), 2), np.nan)
    true_poses = Chain.from_model(setup.truth).forward(theta_v)
    arm = arm_of(setup.nominal)

    def error(model: Model) -> Array:
        return four_point_error(Chain.from_model(model).forward(theta_v), true_poses, arm)

    err = error(setup.nominal)
    out[0] = err.max(), err.mean()
    free = None  # the free fit warm-starts the constrained one (fit would redo it)
    for i, method in enumerate(setup.methods, start=1):
        try:
            model = _fitted(setup, samples, method, sigma_p, sigma_o, free)
        except PoeCalibrationError:
            continue
        if method == "free":
            free = model
        err = error(model)
        out[i] = err.max(), err.mean()
    return out


def _fitted(setup: Setup, samples: Samples, method: Method, sigma_p: float, sigma_o: float,
            free: Model | None) -> Model:
    """The nominal fitted by ``method``: one fit of the geometric model (the paper's), or
    with compliance the calibration's choice of terms (``core.choice``), every sample
    kept (the simulated noise is Gaussian)."""
    if setup.compliance == "off":
        # the scale and frame check is made once a study (monte_carlo): every trial
        # measures the same truth
        spec = FitSpec(method=method, weighting=setup.weighting, sigma_position=sigma_p,
                       sigma_orientation=sigma_o, noise=setup.noise, check_scale=False)
        return fit(replace(setup.nominal, compliance=None), samples, spec,
                   start=free if method == "constrained" else None).model
    from poe_calibration.core.choice.identify import identify
    from poe_calibration.core.choice.options import Options

    return identify(setup.nominal, samples, Options(
        method=method, weighting=setup.weighting, sigma_position=sigma_p,
        sigma_orientation=sigma_o, noise=setup.noise, compliance=setup.compliance,
        outliers="off", check_orientation=False)).model


def _chunk(args: tuple[Setup, int, Sequence[int]]) -> Array:
    setup, seed, trials = args
    return np.array([run_trial(setup, seed, t) for t in trials])


@dataclass(frozen=True)
class Study:
    """Per-trial errors: ``max_error[name]`` and ``mean_error[name]`` (trials,)."""

    names: tuple[str, ...]
    max_error: dict[str, Array]
    mean_error: dict[str, Array]

    def summary(self) -> dict[str, dict[str, dict[str, Any]]]:
        """p5 / p50 / p95 over trials of the per-trial max and mean errors, plus values."""
        def pct(x: Array) -> dict[str, Any]:
            p5, p50, p95 = np.nanpercentile(x, [5, 50, 95])
            return {"p5": float(p5), "p50": float(p50), "p95": float(p95),
                    "trials": [float(v) for v in x]}
        return {n: {"max_error": pct(self.max_error[n]), "mean_error": pct(self.mean_error[n])}
                for n in self.names}


def pool_context() -> multiprocessing.context.BaseContext:
    """Worker processes started from a clean server process (``forkserver``, else
    ``spawn``), never forked from this one: a process with BLAS or DDS threads running
    can deadlock a forked child (Python 3.12 warns, 3.14 changes the default)."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def monte_carlo(setup: Setup, trials: int, seed: int = 0, workers: int | None = None,
                progress: Callable[[int, int], None] | None = None) -> Study:
    """Run ``trials`` seeded trials over ``workers`` processes (default: all cores).
    Raises SampleError first when the truth's measurements cannot be the nominal's
    (another length unit or a far frame: ``core.measurement.sanity``)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    check_scale(setup.nominal, trial_samples(setup, seed, 0))

    workers = workers or os.cpu_count() or 1
    size = max(1, min(25, trials // (4 * workers) or 1))
    chunks = [range(i, min(i + size, trials)) for i in range(0, trials, size)]
    results: list[Array] = [np.zeros((0, 1 + len(setup.methods), 2))] * len(chunks)
    done = 0
    if workers == 1:
        for ci, chunk in enumerate(chunks):
            results[ci] = _chunk((setup, seed, chunk))
            done += len(chunk)
            if progress:
                progress(done, trials)
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=pool_context()) as pool:
            futures = {pool.submit(_chunk, (setup, seed, c)): ci for ci, c in enumerate(chunks)}
            for fut in as_completed(futures):
                ci = futures[fut]
                results[ci] = fut.result()
                done += len(chunks[ci])
                if progress:
                    progress(done, trials)
    data = np.concatenate(results)  # (trials, names, 2)
    names = ("nominal", *setup.methods)
    return Study(names, {n: data[:, i, 0] for i, n in enumerate(names)},
                 {n: data[:, i, 1] for i, n in enumerate(names)})
