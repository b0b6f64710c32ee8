"""The model the data support: few postures, insignificant terms, gross outliers and
duplicates, all by default.

Truths: simulated robots near their nominal (a 7-axis arm from the published DH table of
a KUKA LBR iiwa 14, the paper's 6-DoF robot), measured with known noise, and scored on
poses no fit saw against the true robot; for duplicates, the fit of the distinct rows.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import paper, tracker_samples

from poe_calibration.core.choice.identify import identify
from poe_calibration.core.choice.options import Options
from poe_calibration.core.errors import InsufficientDataError, SampleError
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model import compliance as cm
from poe_calibration.core.model.detect import detect_relations
from poe_calibration.core.model.dh import model_from_dh
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import Measurement, Model, random_theta
from poe_calibration.core.planning.simulate import measure

PI = np.pi
# KUKA LBR iiwa 14 R820, standard DH (d, θ, a, α) in mm, flange 126 mm beyond joint 7
IIWA_DH = [(360.0, 0.0, 0.0, -PI / 2), (0.0, 0.0, 0.0, PI / 2), (420.0, 0.0, 0.0, PI / 2),
           (0.0, 0.0, 0.0, -PI / 2), (400.0, 0.0, 0.0, -PI / 2), (0.0, 0.0, 0.0, PI / 2),
           (126.0, 0.0, 0.0, 0.0)]
IIWA_LIMITS = [(-2.9, 2.9), (-2.0, 2.0), (-2.9, 2.9), (-2.0, 2.0), (-2.9, 2.9), (-2.0, 2.0),
               (-3.0, 3.0)]


def iiwa() -> Model:
    model = model_from_dh(IIWA_DH, "dh", length_unit="mm", limits=IIWA_LIMITS,
                          joint_names=[f"a{i + 1}" for i in range(7)], name="iiwa14")
    tool = np.eye(4)
    tool[:3, 3] = [0.0, 0.0, 100.0]  # a tool 100 mm out from the flange
    return replace(model, tool=model.tool @ tool)


def perturbed(model: Model, length: float, angle: float, seed: int) -> Model:
    """``model`` with every twist and the tool moved by random Adjoint errors of about
    ``length`` (model unit) and ``angle`` (rad): a real robot near its nominal."""
    rng = np.random.default_rng(seed)
    chain = Chain.from_model(model)
    n = chain.n
    scale = np.r_[np.full(3, length), np.full(3, angle)]
    return model.with_chain(chain.updated(rng.normal(0, 1, (n, 6)) * scale,
                                          rng.normal(0, 1, 6) * scale, np.zeros(n),
                                          np.zeros(n), np.zeros(n)))


def posed(truth: Model, count: int, seed: int, sigma_p: float, sigma_o: float) -> Samples:
    rng = np.random.default_rng(seed)
    theta = random_theta(truth, count, rng)
    return Samples(truth.joint_names, theta, measure(truth, theta, sigma_p, sigma_o, rng))


def held_out_error(model: Model, truth: Model, seed: int = 99) -> float:
    """Mean tool-position error against the truth on 300 poses no fit saw."""
    theta = random_theta(truth, 300, np.random.default_rng(seed))
    a = Chain.from_model(model).forward(theta)[:, :3, 3]
    b = Chain.from_model(truth).forward(theta)[:, :3, 3]
    return float(np.mean(np.linalg.norm(a - b, axis=1)))


def test_relations_across_a_seven_axis_arm_are_all_detected() -> None:
    """The iiwa's axes meet in threes at its shoulder, elbow and wrist (joints 1-2-3,
    3-4-5, 5-6-7), and each consecutive pair is perpendicular."""
    found = detect_relations(iiwa())
    meets = [c.joints for c in found if c.kind == "intersecting"]
    assert meets == [("a1", "a2", "a3"), ("a3", "a4", "a5"), ("a5", "a6", "a7")]
    assert len([c for c in found if c.kind == "perpendicular"]) == 6


# -------------------------------------------------------------------------- few postures

MOCAP = (0.5, 3e-3)  # mm, rad: a motion-capture system's pose noise


def test_thirteen_postures_get_the_best_model_they_support() -> None:
    """13 full poses of a 7-axis arm (78 equations for 34 free parameters): the free fit
    cannot check itself, and the default still calibrates, with a model the data
    support, better on poses it never saw than the free fit forced through and far
    better than the nominal."""
    nominal = replace(iiwa(), measurement=Measurement(*MOCAP))
    wins = 0
    for seed in range(3):
        truth = perturbed(nominal, 0.5, 1e-3, seed)  # a robot within its tolerances
        samples = posed(truth, 13, 10 + seed, *MOCAP)
        with pytest.raises(InsufficientDataError, match="13 samples are too few"):
            identify(nominal, samples, Options(method="free", compliance="off"))
        result = identify(nominal, samples)
        assert result.choice is not None and result.fitted == result.choice.chosen
        free = identify(nominal, samples, Options(method="free", compliance="off",
                                                  allow_few_samples=True))
        chosen = held_out_error(result.model, truth)
        assert chosen < 0.5 * held_out_error(nominal, truth)
        wins += chosen < held_out_error(free.model, truth)
    assert wins >= 2


def test_too_few_for_any_candidate_is_refused_naming_the_smallest() -> None:
    nominal = paper("6dof", "nominal")
    samples = posed(paper("6dof", "strict"), 3, 1, 0.02, 2e-4)
    with pytest.raises(InsufficientDataError, match=r"no candidate model can be fitted and "
                                                    r"checked.*the smallest, frames, needs"):
        identify(nominal, samples)


# ---------------------------------------------------------------------- compliance terms

def test_an_unphysical_term_is_dropped_and_said_why() -> None:
    """A truth whose joint 3 deflects against the torque (a negative coefficient, which
    some other error would imitate): that term is dropped as negative, the others kept
    positive and significant."""
    nominal = paper("6dof", "nominal")
    comp = cm.from_geometry(nominal)
    truth = replace(paper("6dof", "strict"),
                    compliance=comp.with_coefficients(np.array([3e-4, -1.5e-4, 0.0])))
    result = identify(nominal, posed(truth, 150, 3, 0.02, 2e-4),
                      Options(method="free", compliance="auto"))
    assert result.choice is not None
    dropped = {t.term: t.why for t in result.choice.dropped_terms}
    assert "negative" in dropped["joint_3<-wrist"]
    kept = result.model.compliance
    assert kept is not None and kept.sigma is not None
    assert "joint_2<-wrist" in kept.labels(nominal.joint_names)
    assert np.all(kept.coefficients > 2 * kept.sigma)


def test_a_joint_far_too_soft_is_reported_as_free_play() -> None:
    """Known masses and a wrist joint of 5 N·m/rad (play taken up by gravity, not an
    elastic joint): the fit keeps the term and reports it as free play with what to do."""
    nominal = paper("6dof", "nominal")
    links = [cm.PointMass("upper_arm", 1, np.array([150.0, 0.0, 735.0]), 40.0),
             cm.PointMass("forearm", 2, np.array([500.0, 0.0, 1170.0]), 25.0),
             cm.PointMass("tool", 5, np.array([1000.0, 0.0, 1170.0]), 2.0)]
    comp = cm.from_masses(nominal, links)
    stiffness = {1: 2e6, 2: 1e6, 3: 5e5, 4: 5.0}  # N·m/rad by joint; joint 5 is soft
    beta = np.array([1 / stiffness.get(t.joint, 5e5) for t in comp.terms])
    truth = replace(paper("6dof", "strict"), compliance=comp.with_coefficients(beta))
    result = identify(replace(nominal, compliance=comp), posed(truth, 150, 4, 0.02, 2e-4),
                      Options(method="free", compliance="on"))
    assert result.choice is not None
    play = {t.term.split("<-")[0]: t.why for t in result.choice.free_play}
    assert list(play) == ["joint_5"]
    assert "free play" in play["joint_5"] and "preload" in play["joint_5"]


# ----------------------------------------------------------------- outliers, duplicates

def target_error(model: Model, truth: Model) -> float:
    theta = random_theta(truth, 300, np.random.default_rng(5))
    markers = np.arange(300) % 3
    a = Chain.from_model(model).points(theta, markers)[0]
    return float(np.mean(np.linalg.norm(a - Chain.from_model(truth).points(theta, markers)[0],
                                        axis=1)))


def test_one_gross_outlier_changes_the_default_fit_by_under_five_percent() -> None:
    """One reflector point 50 mm off among 108: the default sets it aside, names it, and
    the held-out error is within 5 % of the clean data's; clean data lose nothing."""
    nominal, truth, samples = tracker_samples(21)
    clean = identify(nominal, samples)
    assert clean.outliers == ()
    x = samples.positions.copy()
    x[40, 2] += 50.0
    dirty = Samples.of_points(samples.joint_names, samples.theta, x, samples.markers)
    result = identify(nominal, dirty)
    assert [o.index for o in result.outliers] == [40]
    assert result.outliers[0].position_error > 40.0
    assert result.fitted == clean.fitted
    assert abs(target_error(result.model, truth) / target_error(clean.model, truth) - 1) < 0.05
    plain = identify(nominal, dirty, Options(outliers="off"))
    assert target_error(plain.model, truth) > 2 * target_error(clean.model, truth)


def test_rows_written_twice_are_named_and_change_nothing() -> None:
    """The first 40 of 100 poses appended again (a log resumed into a copy): named, each
    measurement fitted once, the very fit of the distinct rows; refused on request."""
    nominal = paper("6dof", "nominal")
    samples = posed(paper("6dof", "strict"), 100, 8, 0.02, 2e-4)
    twice = Samples.concatenate([samples, samples.subset(np.arange(40))])
    plain = Options(method="free", compliance="off")
    result = identify(nominal, twice, plain)
    assert [(d.index, d.first) for d in result.duplicates] == [(100 + k, k) for k in range(40)]
    assert result.samples_used == 100 and result.samples_given == 140
    once = identify(nominal, samples, plain)
    theta = random_theta(nominal, 50, np.random.default_rng(0))
    np.testing.assert_array_equal(Chain.from_model(result.model).forward(theta),
                                  Chain.from_model(once.model).forward(theta))
    with pytest.raises(SampleError, match=r"40 samples repeat earlier ones exactly \(sample "
                                          r"101 repeats sample 1 exactly"):
        identify(nominal, twice, replace(plain, duplicates="refuse"))


# ----------------------------------------------------------------------- one definition

def test_the_api_default_is_the_calibrate_default(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``identify(model, samples)`` and ``poe-calibrate calibrate`` with no option give
    the same choice, the same compliance terms and the same twists."""
    import subprocess
    import sys

    from poe_calibration.io.model_yaml import load_model
    from poe_calibration.io.samples_csv import read_samples_csv, write_samples_csv

    nominal = paper("6dof", "nominal")
    samples = posed(paper("6dof", "compliant"), 80, 2, 0.02, 2e-4)
    path = tmp_path / "s.csv"
    write_samples_csv(path, samples, nominal.length_unit)
    samples = read_samples_csv(path, nominal.joint_names, length_unit="mm")
    api = identify(nominal, samples)
    subprocess.run([sys.executable, "-m", "poe_calibration.cli.main", "calibrate",
                    str(paper_path("6dof", "nominal")), str(path), "--output",
                    str(tmp_path / "r.yaml")], check=True, capture_output=True)
    cli = load_model(tmp_path / "r.yaml")
    section = cli.extra["calibration"]
    assert section["fitted"] == api.fitted  # type: ignore[index]
    assert (cli.compliance is None) == (api.model.compliance is None)
    if api.model.compliance is not None:
        assert cli.compliance is not None
        assert cli.compliance.labels(cli.joint_names) == api.model.compliance.labels(
            nominal.joint_names)
    np.testing.assert_allclose([j.twist for j in cli.joints], [j.twist for j in api.model.joints],
                               atol=1e-9)


def paper_path(robot: str, name: str):  # type: ignore[no-untyped-def]
    from pathlib import Path

    return Path(__file__).resolve().parents[1] / "config" / f"paper_{robot}" / f"{name}.yaml"


def test_a_fit_asked_for_by_name_is_one_fit() -> None:
    """method and compliance given: the calibration is the one fit of core.fit, with an
    empty table."""
    nominal = paper("6dof", "nominal")
    samples = posed(paper("6dof", "strict"), 60, 9, 0.02, 2e-4)
    result = identify(nominal, samples, Options(method="constrained", compliance="off"))
    single = fit(nominal, samples, FitSpec(method="constrained"))
    assert result.choice is not None and not result.choice.compared
    assert result.fitted == "constrained" and result.after == single.after
