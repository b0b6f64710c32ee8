"""Measurement noise: whitening in the frame where the noise lives, variance
components estimated from the residuals, per-sample covariances from SAMPLES.csv.

The truth is a simulated robot with noise drawn in a known frame: a tracker's
(``simulate.tracker_noise``, measurement frame) or a wrist camera's seeing a fixed board
(``simulate.camera_noise``, the board's pose in the camera perturbed along the camera's
axes, noise frame ``tool``).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import paper

from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.fit import jacobian
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement import noise as noise_model
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Measurement, Model, Target, random_theta
from poe_calibration.core.planning.simulate import camera_noise, tracker_noise
from poe_calibration.errors import ConfigError, ModelError, SampleError
from poe_calibration.io.model_yaml import load_model, model_from_dict, model_to_dict, save_model
from poe_calibration.io.result import save_result
from poe_calibration.io.samples_csv import (
    covariance_columns,
    read_samples_csv,
    write_points_csv,
    write_samples_csv,
)

NOISE = {"measurement": tracker_noise, "tool": camera_noise}
SIGMA_P, SIGMA_O = 0.05, 5e-4  # mm, rad: a camera-like level, 2.5x the paper's


def noisy(truth: Model, m: int, seed: int, frame: str, sigma_p: object = SIGMA_P,
          sigma_o: object = SIGMA_O) -> Samples:
    rng = np.random.default_rng(seed)
    theta = random_theta(truth, m, rng)
    g = Chain.from_model(truth).forward(theta)
    return Samples(truth.joint_names, theta, NOISE[frame](g, sigma_p, sigma_o, rng))


@pytest.mark.parametrize("drawn", ["measurement", "tool"])
def test_whitening_in_the_noise_frame_gives_unit_covariance(drawn: str) -> None:
    """The derivation of core.measurement.noise checked by simulation: at the true model, spatial
    errors whitened in the frame the noise was drawn in (anisotropic sigmas) have unit
    covariance; whitened in the other frame they do not."""
    truth = paper("6dof", "strict")
    sp, so = np.array([0.02, 0.05, 0.12]), np.array([2e-4, 6e-4, 3e-4])
    samples = noisy(truth, 20_000, 0, drawn, sp, so)
    y = jacobian.spatial_error(samples.poses, Chain.from_model(truth).forward(samples.theta))
    for frame in ("measurement", "tool"):
        w = noise_model.whitening(noise_model.Noise(frame, sp, so), samples)
        z = np.einsum("mij,mj->mi", w, y)
        cov = z.T @ z / len(z)
        if frame == drawn:  # 20 000 samples: the sample covariance within ~3 %
            np.testing.assert_allclose(cov, np.eye(6), atol=0.04)
        else:
            assert np.abs(cov - np.eye(6)).max() > 1.0


@pytest.mark.parametrize("drawn", ["measurement", "tool"])
@pytest.mark.parametrize("seed", [1, 2])
def test_auto_recovers_the_simulated_sigmas(drawn: str, seed: int) -> None:
    """200 samples, noise 2.5x the stated: auto finds it within 10 %, and the frame by
    likelihood; the model is then as accurate as with the true noise stated."""
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = noisy(truth, 200, seed, drawn)
    res = fit(nominal, samples)  # the default: noise auto, frame chosen
    est = res.noise
    assert est is not None and est.mode == "auto" and est.converged
    assert est.noise.frame == drawn and est.frame_choice.startswith("likelihood")
    assert res.sigma_position == pytest.approx(SIGMA_P, rel=0.1)
    assert res.sigma_orientation == pytest.approx(SIGMA_O, rel=0.1)
    assert est.chi2 == pytest.approx(est.dof, rel=1e-3)  # χ² = redundancy at convergence
    given = fit(nominal, samples, FitSpec(noise_frame=drawn))
    # the same estimate from another start, to the refit tolerance (0.1 % a step)
    assert given.sigma_position == pytest.approx(res.sigma_position, rel=3e-3)
    assert given.noise is not None and given.noise.frame_choice == "given"
    theta = random_theta(nominal, 300, np.random.default_rng(seed + 50))
    known = fit(nominal, samples, FitSpec(noise="fixed", noise_frame=drawn,
                                               sigma_position=SIGMA_P,
                                               sigma_orientation=SIGMA_O))
    e_auto = model_error(res.model, truth, theta).max()
    e_known = model_error(known.model, truth, theta).max()
    assert e_auto < 1.05 * e_known


def test_redundancy_numbers_are_one_minus_the_hat_matrix_diagonal() -> None:
    """noise.redundancies (one solve for every component) against the hat matrix
    H = J (JᵀJ)⁻¹ Jᵀ written out: Σ_c (1 − hᵢᵢ) over each component's rows, also for
    columns scaled 1e-2 to 1e3 apart (the Jacobi scaling must leave the traces)."""
    rng = np.random.default_rng(8)
    jac = rng.normal(size=(60, 7)) * np.array([1.0, 10.0, 1e3, 1e-2, 1.0, 1.0, 5.0])
    comp = rng.integers(0, 3, size=(10, 6))
    hat = jac @ np.linalg.solve(jac.T @ jac, jac.T)
    expected = np.bincount(comp.ravel(), weights=1.0 - np.diag(hat), minlength=3)
    np.testing.assert_allclose(noise_model.redundancies(jac, comp, 3), expected, rtol=1e-12)
    np.testing.assert_allclose(noise_model.redundancies(jac, np.zeros_like(comp), 1),
                               [60 - 7], rtol=1e-12)


@pytest.mark.parametrize("method", ["free", "constrained"])
def test_auto_counts_the_redundancy_of_the_method(method: str) -> None:
    """The constrained fit steps in the tangent space of the relations (21 of the free
    basis's 30 directions for the 6-DoF robot): the noise estimate's degrees of
    freedom are 6m − 21 there, 6m − 30 free, and χ² settles at them."""
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = noisy(truth, 150, 4, "measurement")
    res = fit(nominal, samples, FitSpec(method=method, noise_frame="measurement"))
    est = res.noise
    assert est is not None and est.converged and res.parameters == {"free": 30,
                                                                    "constrained": 21}[method]
    assert est.dof == 6 * len(samples) - res.parameters
    assert est.chi2 == pytest.approx(est.dof, rel=1e-3)
    assert res.sigma_position == pytest.approx(SIGMA_P, rel=0.15)


def test_tool_frame_noise_whitened_in_its_frame_calibrates_better() -> None:
    """A wrist camera's anisotropic noise (depth 4x lateral): whitened in the tool frame,
    the model is more accurate than whitened in the measurement frame."""
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    sp, so = (0.03, 0.03, 0.12), (6e-4, 6e-4, 1.5e-4)
    samples = noisy(truth, 200, 3, "tool", sp, so)
    theta = random_theta(nominal, 300, np.random.default_rng(4))
    meas = Measurement(0.07, 4e-4, None, sp, so)
    shaped = replace(nominal, measurement=meas)
    errors = {f: model_error(fit(shaped, samples, FitSpec(noise_frame=f)).model, truth,
                             theta).mean() for f in ("measurement", "tool")}
    assert errors["tool"] < 0.8 * errors["measurement"]
    # the per-axis shape is kept, its scale estimated
    res = fit(replace(shaped, measurement=replace(meas, position_axes=(0.3, 0.3, 1.2),
                                                        orientation_axes=(6e-3, 6e-3, 1.5e-3))),
                   samples, FitSpec(noise_frame="tool"))
    assert res.noise is not None
    np.testing.assert_allclose(res.noise.noise.position, sp, rtol=0.1)
    np.testing.assert_allclose(res.noise.noise.orientation, so, rtol=0.1)


def test_auto_per_target_for_points() -> None:
    """A tracker's reflectors of different quality: one σ per target, within 10 %."""
    sigmas = np.array([0.01, 0.02, 0.04])  # mm
    targets = tuple(Target(f"T{i}", np.array([30.0 * i, -20.0 + 10 * i, 40.0 + 5 * i]))
                    for i in range(3))
    nominal = replace(paper("6dof", "nominal"), targets=targets)
    truth = replace(paper("6dof", "strict"), targets=targets)
    rng = np.random.default_rng(7)
    theta = random_theta(truth, 600, rng)
    markers = np.arange(600) % 3
    x = Chain.from_model(truth).points(theta, markers)[0]
    x += rng.normal(size=x.shape) * sigmas[markers, None]
    res = fit(nominal, Samples.of_points(truth.joint_names, theta, x, markers))
    assert res.noise is not None and res.noise.noise.frame == "measurement"
    per_target = np.sqrt(np.mean(res.noise.noise.position ** 2, axis=1))
    np.testing.assert_allclose(per_target, sigmas, rtol=0.1)


def test_few_samples_and_noise_free_data() -> None:
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    few = noisy(truth, 7, 8, "measurement")  # 42 rows, 30 parameters: 12 dof for 2 sigmas
    res = fit(nominal, few)
    assert res.noise is not None and res.noise.mode == "fixed"
    assert "too few degrees of freedom" in res.noise.note
    assert res.sigma_position == pytest.approx(0.02)  # the model's stated noise
    exact = noisy(truth, 60, 9, "measurement", 0.0, 0.0)
    res = fit(nominal, exact)
    assert res.noise is not None and res.noise.converged and res.noise.refits <= 6
    assert model_error(res.model, truth, exact.theta).max() < 1e-7


def test_bad_noise_options_are_refused() -> None:
    """A bad option value is a configuration error; a bad noise of the model's own is
    the model's."""
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = noisy(truth, 40, 10, "measurement")
    with pytest.raises(ConfigError, match="unknown noise 'guess'"):
        fit(nominal, samples, FitSpec(noise="guess"))
    with pytest.raises(ConfigError, match="unknown noise frame 'camera'"):
        fit(nominal, samples, FitSpec(noise_frame="camera"))
    with pytest.raises(ConfigError, match="sigma_position must be one positive number or three"):
        fit(nominal, samples, FitSpec(sigma_position=(0.1, 0.2)))
    points = Samples.of_points(nominal.joint_names, samples.theta, samples.positions,
                               np.zeros(len(samples), dtype=int))
    tracked = replace(nominal, targets=(Target("T0", np.zeros(3)),))
    with pytest.raises(ConfigError, match="noise frame 'tool' needs full poses"):
        fit(tracked, points, FitSpec(noise_frame="tool"))
    unstated = replace(nominal, measurement=Measurement(-0.02, 2e-4))
    with pytest.raises(ModelError, match=r"measurement\.sigma_position must be one positive"):
        fit(unstated, samples, FitSpec(noise="fixed"))


def test_model_yaml_states_the_noise_frame_and_per_axis_sigmas(tmp_path: Path) -> None:
    raw = model_to_dict(paper("6dof", "nominal"))
    raw["measurement"] = {"sigma_position": [0.1, 0.1, 0.4], "sigma_orientation": 0.001,
                          "noise_frame": "tool"}
    model = model_from_dict(raw, "m.yaml")
    meas = model.measurement
    assert meas is not None and meas.noise_frame == "tool"
    np.testing.assert_allclose(meas.position_sigmas(), [0.1, 0.1, 0.4])
    assert meas.sigma_position == pytest.approx(np.sqrt(np.mean([0.01, 0.01, 0.16])))
    save_model(tmp_path / "m.yaml", model)
    assert load_model(tmp_path / "m.yaml").measurement == meas
    raw["measurement"]["noise_frame"] = "camera"
    with pytest.raises(ModelError, match=r"m.yaml: field measurement.noise_frame: expected one "
                                         r"of measurement, tool, got 'camera'"):
        model_from_dict(raw, "m.yaml")
    raw["measurement"] = {"sigma_position": [0.1, -0.1, 0.4], "sigma_orientation": 0.001}
    with pytest.raises(ModelError, match=r"measurement\.sigma_position: expected three positive"):
        model_from_dict(raw, "m.yaml")
    # the model's frame is used when no option says otherwise
    samples = noisy(paper("6dof", "strict"), 60, 11, "tool")
    res = fit(model, samples)
    assert res.noise is not None and res.noise.noise.frame == "tool"
    assert res.noise.frame_choice == "the model's measurement.noise_frame"


def test_result_yaml_reports_the_noise(tmp_path: Path) -> None:
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    res = fit(nominal, noisy(truth, 100, 12, "tool"))
    save_result(tmp_path / "r.yaml", res)
    noise = load_model(tmp_path / "r.yaml").extra["calibration"]["noise"]  # type: ignore[index]
    assert noise["mode"] == "auto" and noise["frame"] == "tool"
    assert noise["sigma_position"] == pytest.approx(res.sigma_position)
    assert noise["refits"] == res.noise.refits > 1  # type: ignore[union-attr]
    assert noise["chi2"] == pytest.approx(noise["dof"], rel=1e-3)
    assert noise["unit"] == "mm, rad" and noise["converged"] is True


def test_per_sample_covariances_round_trip_and_whiten(tmp_path: Path) -> None:
    """Covariance columns: written and read back, validated with the file line named,
    and used: an instrument reporting its noise per sample (here anisotropic, varying
    over the samples) calibrates better than a single stated sigma."""
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    rng = np.random.default_rng(13)
    theta = random_theta(truth, 150, rng)
    g = Chain.from_model(truth).forward(theta)
    scale = rng.uniform(0.2, 3.0, (150, 1))  # noise that varies from sample to sample
    sp, so = scale * np.array([0.02, 0.02, 0.08]), scale * np.array([2e-4, 2e-4, 5e-4])
    measured = tracker_noise(g, sp, so, rng)
    cov = np.zeros((150, 6, 6))
    cov[:, np.arange(6), np.arange(6)] = np.hstack([sp, so]) ** 2
    samples = Samples(truth.joint_names, theta, measured, covariance=cov)
    write_samples_csv(tmp_path / "s.csv", samples, "mm")
    text = (tmp_path / "s.csv").read_text()
    assert ",".join(covariance_columns(6)) in text and "mm^2, rad^2" in text
    back = read_samples_csv(tmp_path / "s.csv", nominal.joint_names, length_unit="mm")
    np.testing.assert_allclose(back.covariance, cov, rtol=1e-12)
    theta_v = random_theta(nominal, 300, np.random.default_rng(14))
    with_cov = fit(nominal, back)
    assert with_cov.noise is not None and with_cov.noise.noise.factor == pytest.approx(1, rel=0.1)
    plain = fit(nominal, replace(back, covariance=None))
    assert (model_error(with_cov.model, truth, theta_v).mean()
            < 0.8 * model_error(plain.model, truth, theta_v).mean())
    lines = text.splitlines()
    header = lines[2].split(",")
    row = lines[5].split(",")
    row[header.index("cov_x_y")] = "1.0"  # not positive definite: |xy| > sqrt(xx yy)
    (tmp_path / "bad.csv").write_text("\n".join([*lines[:5], ",".join(row), *lines[6:]]))
    with pytest.raises(SampleError, match=r"bad.csv:6: covariance is not positive definite"):
        read_samples_csv(tmp_path / "bad.csv", nominal.joint_names)
    (tmp_path / "part.csv").write_text(text.replace(",cov_rz_rz", ",cov_rz_rx"))
    with pytest.raises(SampleError, match="covariance columns must be all of"):
        read_samples_csv(tmp_path / "part.csv", nominal.joint_names)
    # target positions: 6 columns
    points = Samples.of_points(nominal.joint_names, theta[:10], measured[:10, :3, 3],
                               np.zeros(10, dtype=int), covariance=cov[:10, :3, :3])
    write_points_csv(tmp_path / "p.csv", points, "mm", ["T0"])
    back = read_samples_csv(tmp_path / "p.csv", nominal.joint_names, target_names=["T0"])
    np.testing.assert_allclose(back.covariance, cov[:10, :3, :3], rtol=1e-12)
    asym = cov[:10, :3, :3].copy()
    asym[3, 0, 1] = 1e-4
    with pytest.raises(SampleError, match="sample 3: covariance is not symmetric"):
        noise_model.validate_covariance(asym)
