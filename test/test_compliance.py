"""Joint compliance under gravity: regressors, Jacobian columns, recovery, the auto choice.

Truths: the gravity torque of a point mass worked out by hand for the paper's 6-DoF
robot, finite differences of the forward kinematics, and a simulated compliant robot
(the paper's "strict" geometry with known coefficients) whose coefficients and
verification error the fit must recover.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from poe_calibration.core.choice.identify import identify
from poe_calibration.core.choice.options import Options
from poe_calibration.core.choice.result import compliance_decision
from poe_calibration.core.errors import ConfigError
from poe_calibration.core.fit import jacobian
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model import compliance as cm
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Model, Target, random_theta
from poe_calibration.core.planning.simulate import measure, measure_points
from poe_calibration.core.spatial import se3
from poe_calibration.io.model_yaml import load_model

CONFIG = Path(__file__).resolve().parents[1] / "config"
BETA = np.array([2e-4, 1.5e-4, 1e-4])  # rad/m: about 0.2 mm at the tool


@pytest.fixture(scope="module")
def nominal() -> Model:
    return load_model(CONFIG / "paper_6dof" / "nominal.yaml")


@pytest.fixture(scope="module")
def truth(nominal: Model) -> Model:
    strict = load_model(CONFIG / "paper_6dof" / "strict.yaml")
    return replace(strict, compliance=cm.from_geometry(nominal).with_coefficients(BETA))


def _samples(model: Model, count: int, seed: int) -> Samples:
    rng = np.random.default_rng(seed)
    theta = random_theta(model, count, rng)
    return Samples(model.joint_names, theta, measure(model, theta, 0.02, 0.0002, rng))


def _verification(model: Model, truth: Model, seed: int = 99) -> float:
    theta = random_theta(truth, 300, np.random.default_rng(seed))
    a = Chain.from_model(model).forward(theta)[:, :3, 3]
    b = Chain.from_model(truth).forward(theta)[:, :3, 3]
    return float(np.mean(np.linalg.norm(a - b, axis=1)))


def test_geometric_terms_of_a_six_axis_arm(nominal: Model) -> None:
    comp = cm.from_geometry(nominal)
    assert comp.labels(nominal.joint_names) == [
        "joint_2<-wrist", "joint_3<-wrist", "joint_2<-elbow"]
    np.testing.assert_allclose(comp.masses[0].position, [800, 0, 1170])  # wrist centre
    np.testing.assert_allclose(comp.gravity, [0, 0, -1])


def test_gravity_torque_by_hand(nominal: Model) -> None:
    """With joint 1 at zero the arm moves in the x-z plane: a unit weight at the wrist
    loads joint 2 (axis y through x = 150, z = 450 mm) with its horizontal lever
    cos θ₂ · 650 + sin θ₂ · 720 mm (the wrist at x = 800, z = 1170 at zero)."""
    comp = cm.from_geometry(nominal)
    theta = np.zeros((5, 6))
    theta[:, 1] = np.linspace(-1.0, 1.0, 5)
    phi = comp.regressors(theta)
    lever = np.cos(theta[:, 1]) * 650 + np.sin(theta[:, 1]) * 720
    np.testing.assert_allclose(phi[:, 0], lever * 1e-3, rtol=1e-12)
    # the elbow (joint 3's axis, x = 150, z = 1020 at zero) about joint 2: 0·cos + 570·sin
    np.testing.assert_allclose(phi[:, 2], np.sin(theta[:, 1]) * 570e-3, atol=1e-15)


def test_vertical_arm_has_no_term() -> None:
    scara = load_model(CONFIG / "paper_scara" / "nominal.yaml")
    theta = random_theta(scara, 30, np.random.default_rng(0))
    kept, _ = cm.active(cm.from_geometry(scara), theta)
    assert kept.size == 0
    samples = Samples(scara.joint_names, theta, measure(scara, theta, 0.02, 2e-4,
                                                         np.random.default_rng(1)))
    with pytest.raises(ConfigError, match="gravity torque"):
        identify(scara, samples, Options(method="free", compliance="on"))
    auto = identify(scara, samples, Options(method="free", compliance="auto"))
    decision = compliance_decision(auto)
    assert not decision["kept"] and "no candidate term" in decision["reason"]
    assert auto.model.compliance is None


def _fd_twist(chain: Chain, theta: np.ndarray, c: int, h: float = 1e-7) -> np.ndarray:
    comp = chain.compliance
    assert comp is not None
    step = np.zeros(comp.size)
    step[c] = h
    up = replace(chain, compliance=comp.with_coefficients(comp.coefficients + step))
    down = replace(chain, compliance=comp.with_coefficients(comp.coefficients - step))
    return se3.log(up.forward(theta) @ se3.inverse(down.forward(theta))) / (2 * h)


def test_jacobian_columns_match_finite_differences(truth: Model) -> None:
    chain = Chain.from_model(truth)
    theta = random_theta(truth, 7, np.random.default_rng(3))
    weights = jacobian.compliance_weights(chain, theta)
    assert weights is not None
    cols = jacobian.jacobian_times(chain, theta, np.zeros((jacobian.Layout.of(chain).size, 0)),
                                   joint_weights=weights)
    assert cols.shape == (7, 6, 3)
    for c in range(3):
        fd = _fd_twist(chain, theta, c)
        np.testing.assert_allclose(cols[:, :, c], fd, atol=1e-6 * np.abs(fd).max())


def test_point_columns_match_finite_differences(truth: Model) -> None:
    model = replace(truth, targets=(Target("a", np.array([10.0, 20.0, 30.0])),
                                    Target("b", np.array([-40.0, 5.0, 60.0]))))
    chain = Chain.from_model(model)
    theta = random_theta(model, 6, np.random.default_rng(4))
    markers = np.arange(6) % 2
    weights = jacobian.compliance_weights(chain, theta)
    lay = jacobian.Layout.of(chain)
    a = jacobian.jacobian_times(chain, theta, np.zeros((lay.size, 0)), joint_weights=weights)
    g = chain.forward(theta)
    rows, _ = jacobian.point_jacobian(a, g, chain, markers, np.zeros((lay.size, 3)))
    comp = chain.compliance
    assert comp is not None
    for c in range(3):
        step = np.zeros(3)
        step[c] = 1e-7
        up = replace(chain, compliance=comp.with_coefficients(comp.coefficients + step))
        down = replace(chain, compliance=comp.with_coefficients(comp.coefficients - step))
        fd = (up.points(theta, markers)[0] - down.points(theta, markers)[0]) / 2e-7
        np.testing.assert_allclose(rows[:, :, c], fd, atol=1e-6 * np.abs(fd).max())


@pytest.mark.parametrize("method", ["free", "constrained", "projection"])
def test_coefficients_recovered_within_sigma(nominal: Model, truth: Model, method: str) -> None:
    samples = _samples(truth, 100, seed=11)
    on = identify(nominal, samples, Options(method=method, compliance="on"))
    off = identify(nominal, samples, Options(method=method, compliance="off"))
    comp = on.model.compliance
    assert comp is not None and comp.sigma is not None
    assert on.parameters == off.parameters + 3
    z = (comp.coefficients - BETA) / comp.sigma
    assert np.all(np.abs(z) < 3.5), z
    assert np.all(comp.sigma[:2] < 0.5 * BETA[:2])  # the wrist terms significant
    with_term, without = _verification(on.model, truth), _verification(off.model, truth)
    # mm: the noise level of a 0.02 mm tracker (the paper's projection method loses a
    # little accuracy against the other two, with or without the term)
    assert with_term < (0.03 if method == "projection" else 0.02)
    assert without > 4 * with_term


def test_target_points_recover_the_term(nominal: Model, truth: Model) -> None:
    targets = (Target("a", np.array([50.0, 0.0, 100.0])), Target("b", np.array([0, 60.0, 80])),
               Target("c", np.array([-50.0, -30.0, 90.0])))
    truth_t = replace(truth, targets=targets)
    nominal_t = replace(nominal, targets=targets)
    rng = np.random.default_rng(21)
    theta = random_theta(truth_t, 150, rng)
    x, markers = measure_points(truth_t, theta, 0.02, rng)
    poses = np.tile(np.eye(4), (len(theta), 1, 1))
    poses[:, :3, 3] = x
    samples = Samples(truth_t.joint_names, theta, poses, markers=markers)
    on = identify(nominal_t, samples, Options(method="free", compliance="on"))
    comp = on.model.compliance
    assert comp is not None and comp.sigma is not None
    assert np.all(np.abs((comp.coefficients - BETA) / comp.sigma) < 3.5)


def test_auto_keeps_the_term_on_compliant_data(nominal: Model, truth: Model) -> None:
    result = identify(nominal, _samples(truth, 100, seed=5),
                      Options(method="free", compliance="auto"))
    decision = compliance_decision(result)
    assert decision["kept"], decision
    assert result.choice is not None and result.fitted == "free + compliance"
    rows = {r.label: r for r in result.choice.rows}
    chosen, twin = rows["free + compliance"], rows["free"]
    assert chosen.against == "free" and chosen.p_value < 1e-6
    # the geometric fit is not checked when its own error is above the term's held-out one
    assert not twin.held_out_chi2 < chosen.held_out_chi2
    comp = result.model.compliance
    assert comp is not None and comp.sigma is not None
    assert comp.labels(nominal.joint_names)[:2] == ["joint_2<-wrist", "joint_3<-wrist"]
    # every term kept is positive and significant; any other is listed with why
    assert np.all(comp.coefficients > 2.0 * comp.sigma)
    assert {t.term for t in result.choice.dropped_terms} <= {"joint_2<-elbow"}


def test_auto_drops_the_term_on_geometric_data(nominal: Model) -> None:
    """On a geometric robot the terms come out negative or within their σ of zero: each
    is dropped, with why, and the fit is the geometric one."""
    strict = load_model(CONFIG / "paper_6dof" / "strict.yaml")
    samples = _samples(strict, 100, seed=6)
    auto = identify(nominal, samples, Options(method="free", compliance="auto"))
    off = identify(nominal, samples, Options(method="free", compliance="off"))
    decision = compliance_decision(auto)
    assert not decision["kept"] and auto.model.compliance is None
    assert auto.choice is not None
    # the nested test of every term does not favour them, or each is dropped with why
    notes = auto.choice.dropped_terms
    assert ("nested F-test of every candidate term" in decision["reason"]
            or {t.term for t in notes} == {"joint_2<-wrist", "joint_3<-wrist",
                                           "joint_2<-elbow"}), decision
    assert all("negative" in t.why or "zero" in t.why for t in notes if t.term)
    assert auto.after == off.after  # the very geometric fit


def test_projection_takes_the_decision_of_the_free_fits(nominal: Model, truth: Model) -> None:
    """A projected fit is no least-squares minimum, so the term is judged on the free
    fits: kept on sagging data, dropped on geometric target points where the projection
    stalls (which the test on projected fits took for compliance)."""
    sag = identify(nominal, _samples(truth, 100, seed=5),
                   Options(method="projection", compliance="auto"))
    assert compliance_decision(sag)["kept"] and sag.choice is not None
    assert sag.choice.reason == "projection, with the compliance terms the free fits support"
    assert sag.model.compliance is not None and sag.method == "projection"
    layout = tuple(Target(f"T{i}", np.array([30.0 * i, -20.0 + 10 * i, 40.0 + 5 * i]))
                   for i in range(3))
    strict = load_model(CONFIG / "paper_6dof" / "strict.yaml")
    geometric = replace(strict, targets=tuple(replace(t, position=t.position + 0.4)
                                              for t in layout))
    rng = np.random.default_rng(1)
    theta = random_theta(geometric, 60, rng)
    markers = np.arange(60) % 3
    x = Chain.from_model(geometric).points(theta, markers)[0]
    points = Samples.of_points(geometric.joint_names, theta,
                               x + rng.normal(0, 0.02, x.shape), markers)
    model = replace(nominal, targets=layout)
    free = identify(model, points, Options(method="free", compliance="auto"))
    proj = identify(model, points, Options(method="projection", compliance="auto"))
    assert compliance_decision(proj)["kept"] == compliance_decision(free)["kept"] is False
    assert proj.model.compliance is None


def test_known_masses_give_stiffness(nominal: Model) -> None:
    """Link masses (kg) and a payload: one stiffness a loaded joint, K = 1/β."""
    links = [cm.PointMass("upper_arm", 1, np.array([150.0, 0.0, 735.0]), 40.0),
             cm.PointMass("forearm", 2, np.array([500.0, 0.0, 1170.0]), 25.0),
             cm.PointMass("payload", 5, np.array([1000.0, 0.0, 1170.0]), 20.0)]
    comp = cm.from_masses(nominal, links)
    assert comp.labels(nominal.joint_names)[:2] == [
        "joint_2<-upper_arm+forearm+payload", "joint_3<-forearm+payload"]
    stiffness = np.array([2e6, 1e6] + [5e5] * (comp.size - 2))  # N·m/rad
    strict = load_model(CONFIG / "paper_6dof" / "strict.yaml")
    truth = replace(strict, compliance=comp.with_coefficients(1 / stiffness))
    on = identify(replace(nominal, compliance=comp), _samples(truth, 120, seed=8),
                  Options(method="free", compliance="on"))
    fit = on.model.compliance
    assert fit is not None and fit.sigma is not None and fit.source == "masses"
    k = fit.stiffness()
    sigma_k = fit.sigma / fit.coefficients ** 2  # first order: σ_K = σ_β / β²
    true_k = {t.joint: stiffness[i] for i, t in enumerate(comp.terms)}
    assert [t.joint for t in fit.terms][:2] == [1, 2]
    for i, term in enumerate(fit.terms):
        assert abs(k[i] - true_k[term.joint]) < 3.5 * sigma_k[i], (term, k[i], sigma_k[i])
    assert sigma_k[0] < 0.1 * k[0] and sigma_k[1] < 0.1 * k[1]
    low, high = fit.stiffness_interval()
    np.testing.assert_allclose(low, 1 / (fit.coefficients + 1.96 * fit.sigma))
    assert np.all((low < k) & (k < high))


def test_identifiability_counts_the_terms(nominal: Model) -> None:
    from poe_calibration.core.analysis.identifiability import study

    theta = random_theta(nominal, 60, np.random.default_rng(2))
    report = study(nominal, theta)
    assert report.compliance_rank == 3 and len(report.compliance_terms) == 3
    assert "3 of 3 coefficients identifiable" in report.text()
    scara = load_model(CONFIG / "paper_scara" / "nominal.yaml")
    flat = study(scara, random_theta(scara, 40, np.random.default_rng(2)))
    assert flat.compliance_rank == 0 and not flat.compliance_terms


def test_result_file_reproduces_the_predictions(nominal: Model, truth: Model,
                                                tmp_path: Path) -> None:
    """RESULT.yaml's compliance section is self-contained: the model read back predicts
    the same tool poses as the fitted one, deflection included."""
    from poe_calibration.io.result import save_result

    result = identify(nominal, _samples(truth, 100, seed=12),
                      Options(method="free", compliance="on"))
    save_result(tmp_path / "r.yaml", result)
    back = load_model(tmp_path / "r.yaml")
    assert back.compliance is not None and back.compliance.sigma is not None
    theta = random_theta(nominal, 50, np.random.default_rng(7))
    np.testing.assert_allclose(Chain.from_model(back).forward(theta),
                               Chain.from_model(result.model).forward(theta), atol=1e-9)
    geometric = replace(back, compliance=None)
    moved = Chain.from_model(back).forward(theta)[:, :3, 3] - Chain.from_model(
        geometric).forward(theta)[:, :3, 3]
    assert np.abs(moved).max() > 0.05  # mm: the term is really applied


def test_cli_keeps_the_term_and_says_why(tmp_path: Path) -> None:
    import json
    import subprocess
    import sys

    cli = [sys.executable, "-m", "poe_calibration.cli.main"]
    nominal, compliant = CONFIG / "paper_6dof" / "nominal.yaml", CONFIG / "paper_6dof" / (
        "compliant.yaml")
    samples = tmp_path / "s.csv"
    subprocess.run([*cli, "simulate", "--nominal", str(nominal), "--truth", str(compliant),
                    "--trials", "1", "--workers", "1", "--methods", "free",
                    "--samples-out", str(samples)], check=True, capture_output=True)
    out = subprocess.run([*cli, "calibrate", str(nominal), str(samples), "--json",
                          "--output", str(tmp_path / "r.yaml")], check=True,
                         capture_output=True, text=True)
    data = json.loads(out.stdout)
    assert data["compliance"]["kept"] is True and data["compliance"]["mode"] == "auto"
    chosen = next(r for r in data["model_choice"]["candidates"]
              if r["fit"] == data["model_choice"]["chosen"])
    assert chosen["fit"].endswith("+ compliance") and chosen["test"]["p_value"] < 1e-6
    kept = set(data["compliance"]["coefficients"])
    dropped = {t["term"] for t in data["compliance"].get("dropped", [])}
    assert {"joint_2<-wrist", "joint_3<-wrist"} <= kept
    assert kept | dropped == {"joint_2<-wrist", "joint_3<-wrist", "joint_2<-elbow"}
    off = subprocess.run([*cli, "calibrate", str(nominal), str(samples), "--compliance",
                          "off", "--output", str(tmp_path / "off.yaml")], check=True,
                         capture_output=True, text=True)
    assert "compliance" not in off.stdout
    assert load_model(tmp_path / "off.yaml").compliance is None


@pytest.mark.parametrize("d1", [1, 2, 3, 7])
@pytest.mark.parametrize("d2", [1, 5, 40, 567, 20000])
def test_f_test_is_the_nested_statistic_with_scipys_tail(d1: int, d2: int) -> None:
    """F = ((χ²₀ − χ²₁)/d1) / (χ²₁/d2), its tail scipy.stats' F distribution's; never
    negative, p = 1 where the larger fit is no better."""
    from scipy.stats import f

    from poe_calibration.core.choice.heldout import f_test

    for chi1 in (0.5 * d2, 3.0 * d2):
        for gain in (1e-3, 0.3, 2.5, 250.0):
            chi0 = chi1 + gain * d1 * chi1 / d2
            stat, p = f_test(chi0, chi1, d1, d2)
            assert stat == ((chi0 - chi1) / d1) / (chi1 / d2)
            np.testing.assert_allclose(stat, gain, rtol=1e-6)  # chi0 - chi1 loses digits
            np.testing.assert_allclose(p, f.sf(stat, d1, d2), rtol=1e-9, atol=1e-300)
    assert f_test(10.0, 12.0, d1, d2) == (0.0, 1.0)


def test_calibrated_model_message_carries_the_term(nominal: Model, truth: Model) -> None:
    """CalibratedModel's compliance fields, SI: the model read back from the message
    predicts the fitted model's tool positions (m against mm), deflection included."""
    from poe_calibration.ros.conversions import model_to_msg, msg_to_model

    result = identify(nominal, _samples(truth, 100, seed=13),
                      Options(method="free", compliance="auto"))
    msg = model_to_msg(result.model, result)
    assert result.model.compliance is not None
    assert msg.compliance_source == "geometry"
    assert len(msg.compliance_coefficients) == result.model.compliance.size >= 2
    assert msg.compliance_decision.startswith("kept")
    back = msg_to_model(msg, nominal)
    theta = random_theta(nominal, 40, np.random.default_rng(9))
    np.testing.assert_allclose(Chain.from_model(back).forward(theta)[:, :3, 3] * 1e3,
                               Chain.from_model(result.model).forward(theta)[:, :3, 3],
                               atol=1e-8)


def test_convert_writes_the_term_beside_a_urdf(nominal: Model, truth: Model,
                                               tmp_path: Path) -> None:
    import subprocess
    import sys

    from poe_calibration.io.result import save_result
    from poe_calibration.io.urdf import urdf_forward

    result = identify(nominal, _samples(truth, 100, seed=14),
                      Options(method="free", compliance="on"))
    save_result(tmp_path / "r.yaml", result, nominal=nominal)
    out = subprocess.run([sys.executable, "-m", "poe_calibration.cli.main", "convert",
                          str(tmp_path / "r.yaml"), str(tmp_path / "robot.urdf"),
                          "--measurement-is-base"],  # the paper's models: measurement frame
                         check=True, capture_output=True, text=True).stdout
    assert "URDF cannot express joint compliance" in out
    beside = tmp_path / "robot.compliance.yaml"
    import yaml

    section = yaml.safe_load(beside.read_text())["compliance"]
    np.testing.assert_allclose([t["coefficient"] for t in section["terms"]],
                               result.model.compliance.coefficients)
    theta = random_theta(nominal, 20, np.random.default_rng(1))
    geometric = Chain.from_model(replace(result.model, compliance=None)).forward(theta)
    urdf = urdf_forward((tmp_path / "robot.urdf").read_text(), "base_link", "tool0", theta)
    np.testing.assert_allclose(urdf[:, :3, 3] * 1e3, geometric[:, :3, 3], atol=1e-6)


def test_replay_report_shows_the_term(tmp_path: Path) -> None:
    """The bag replay fits the term when asked, prints the coefficients and draws each
    joint's deflection in the HTML report."""
    import subprocess
    import sys

    bag = Path(__file__).resolve().parents[1] / "bags" / "paper_6dof_session"
    out = subprocess.run([sys.executable, "-m", "poe_calibration.cli.main", "replay", str(bag),
                          str(CONFIG / "paper_6dof" / "nominal.yaml"), "--compliance", "on",
                          "--report", str(tmp_path / "report")], check=True,
                         capture_output=True, text=True).stdout
    assert "joint_2<-wrist:" in out
    page = (tmp_path / "report" / "index.html").read_text()
    assert "<h2>Joint compliance under gravity</h2>" in page
    assert "joint_3&lt;-wrist" in page and page.count("data:image/png") >= 2


def test_plan_determines_the_compliance_coefficients(nominal: Model) -> None:
    """The plan's information includes the candidate terms' columns: planned poses
    determine them better than as many random ones (D-optimal over all 33)."""
    from poe_calibration.core.planning.poses import (
        candidates_within_limits,
        criterion_value,
        plan_poses,
        pose_jacobians,
        with_candidate_compliance,
    )

    rng = np.random.default_rng(0)
    cand = candidates_within_limits(nominal, 600, rng)
    model = with_candidate_compliance(nominal, cand)
    assert model.compliance is not None and model.compliance.size == 3
    plan = plan_poses(model, cand, 40, seed=0)
    planned = pose_jacobians(model, plan.theta)
    assert planned.shape[2] == 33
    random = pose_jacobians(model, cand[rng.choice(len(cand), 40, replace=False)])
    assert criterion_value(planned) > criterion_value(random)
    info = np.einsum("cip,ciq->pq", planned, planned)
    sigma_planned = np.sqrt(np.diag(np.linalg.inv(info)))[-3:]
    info_r = np.einsum("cip,ciq->pq", random, random)
    assert np.all(np.isfinite(sigma_planned)) and np.all(np.diag(np.linalg.inv(info_r)) > 0)


ARM_URDF = """<robot name="arm">
  <link name="base"/>
  <link name="upper"><inertial><origin xyz="0.5 0 0"/><mass value="10"/></inertial></link>
  <link name="fore"><inertial><origin xyz="0.4 0 0"/><mass value="5"/></inertial></link>
  <link name="tip"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="1 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="flange" type="fixed"><parent link="fore"/><child link="tip"/>
    <origin xyz="0.8 0 0"/></joint>
</robot>"""


def test_urdf_inertials_give_link_masses(tmp_path: Path) -> None:
    """<inertial> masses and centres of mass load each joint with m g times its
    horizontal lever: 10 kg at 0.5 m and 5 kg at 1.4 m about the shoulder, 5 kg at
    0.4 m about the elbow (in the arm's plane, gravity −z)."""
    from poe_calibration.io.model_yaml import save_model
    from poe_calibration.io.urdf import model_from_urdf

    model = model_from_urdf(ARM_URDF, "base", "tip", length_unit="mm")
    comp = model.compliance
    assert comp is not None and comp.source == "masses"
    assert comp.labels(model.joint_names) == ["shoulder<-upper+fore", "elbow<-fore"]
    theta = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, -0.7], [0.4, 0.5]])
    phi = comp.regressors(theta)
    g = 9.80665
    c1, c12 = np.cos(theta[:, 0]), np.cos(theta[:, 0] + theta[:, 1])
    np.testing.assert_allclose(phi[:, 0], g * (10 * 0.5 * c1 + 5 * (c1 + 0.4 * c12)))
    np.testing.assert_allclose(phi[:, 1], g * 5 * 0.4 * c12)
    save_model(tmp_path / "arm.yaml", model)
    back = load_model(tmp_path / "arm.yaml").compliance
    assert back is not None
    np.testing.assert_allclose(back.regressors(theta), phi)


def test_detected_relations_are_the_papers(nominal: Model, tmp_path: Path) -> None:
    """The relations between consecutive joints the paper declares for its robots are
    exactly those their nominal tables satisfy; removed, calibrate offers them."""
    import subprocess
    import sys

    from poe_calibration.core.model.detect import detect_relations, undeclared

    scara = load_model(CONFIG / "paper_scara" / "nominal.yaml")
    for model in (nominal, scara):
        found = {(c.kind, frozenset(c.joints)) for c in detect_relations(model)}
        assert found == {(c.kind, frozenset(c.joints)) for c in model.constraints}
        assert undeclared(model) == ()
    bare = replace(nominal, constraints=())
    assert len(undeclared(bare)) == 6
    from poe_calibration.io.model_yaml import save_model

    save_model(tmp_path / "bare.yaml", bare)
    out = subprocess.run([sys.executable, "-m", "poe_calibration.cli.main", "calibrate",
                          str(tmp_path / "bare.yaml"),
                          str(CONFIG / "paper_6dof" / "samples_example.csv"), "--output",
                          str(tmp_path / "r.yaml"), "--compliance", "off"], check=True,
                         capture_output=True, text=True).stdout
    assert "satisfies relations it does not declare: perpendicular joint_1, joint_2" in out
    assert len(load_model(tmp_path / "r.yaml").extra["calibration"][
        "undeclared_relations"]) == 6  # type: ignore[index]
    strict = load_model(CONFIG / "paper_6dof" / "strict.yaml")  # moved onto them exactly
    assert detect_relations(strict) == detect_relations(nominal)
    relax = load_model(CONFIG / "paper_6dof" / "relax.yaml")  # breaks them by design
    assert len(detect_relations(relax)) < 6


def test_gravity_of_the_base_frame_with_estimated_frames(nominal: Model) -> None:
    """A nominal in the robot's base frame moved onto estimated frames: the candidate
    term placed from its geometry takes gravity −z of the base frame, turned into the
    measurement frame, and the same torques at every pose."""
    from poe_calibration.core.measurement.frames import (
        FramesEstimate,
        apply_frames,
        gravity_in_measurement_frame,
    )

    x = se3.exp(np.array([100.0, -50.0, 20.0, 0.3, -0.2, 0.5]))
    moved = apply_frames(nominal, (x, np.eye(4)))
    assert moved.compliance is None  # a term is placed by the calibration, if at all
    stats = None
    est = FramesEstimate(x, np.eye(4), stats, stats, stats, True)  # type: ignore[arg-type]
    gravity = gravity_in_measurement_frame(est)
    np.testing.assert_allclose(gravity, x[:3, :3] @ [0, 0, -1])
    theta = random_theta(nominal, 20, np.random.default_rng(3))
    placed = cm.candidate(moved, theta, gravity).compliance
    assert placed is not None
    np.testing.assert_allclose(placed.regressors(theta),
                               cm.from_geometry(nominal).regressors(theta), atol=1e-12)
