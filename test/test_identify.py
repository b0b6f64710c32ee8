"""Identification against simulated true robots."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import paper, random_chain

from poe_calibration.core.analysis.metrics import model_error
from poe_calibration.core.choice.identify import identify
from poe_calibration.core.choice.options import Options
from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.problem import linearised
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.constraints import Relations, violation
from poe_calibration.core.model.kinematics import Chain
from poe_calibration.core.model.model import random_theta
from poe_calibration.core.planning.simulate import Setup, simulated_samples
from poe_calibration.core.spatial import se3
from poe_calibration.errors import ConfigError, InsufficientDataError


def exact_samples(truth, m: int, seed: int) -> Samples:
    theta = random_theta(truth, m, np.random.default_rng(seed))
    return Samples(truth.joint_names, theta, Chain.from_model(truth).forward(theta))


@pytest.mark.parametrize("robot", ["6dof", "scara"])
@pytest.mark.parametrize("method", ["free", "constrained", "projection"])
def test_noise_free_identification_recovers_the_truth(robot: str, method: str) -> None:
    nominal, truth = paper(robot, "nominal"), paper(robot, "strict")
    res = fit(nominal, exact_samples(truth, 60, 1), FitSpec(method=method))
    assert res.converged and res.rank == res.parameters
    theta_v = random_theta(nominal, 200, np.random.default_rng(2))
    # the nominal model is tens of mm off; the calibrated one agrees to ~1e-9 mm
    assert model_error(nominal, truth, theta_v).max() > 10
    assert model_error(res.model, truth, theta_v).max() < 1e-8
    if robot == "scara":  # ratios and the screw pitch are recovered too (IV.A-C)
        for got, want in zip(res.model.joints, truth.joints, strict=True):
            assert got.ratio == pytest.approx(want.ratio, rel=1e-10)
        assert res.model.joints[3].pitch == pytest.approx(truth.joints[3].pitch, rel=1e-9)


@pytest.mark.parametrize("robot", ["6dof", "scara"])
def test_constrained_fit_keeps_the_relations_exactly(robot: str) -> None:
    nominal, relax = paper(robot, "nominal"), paper(robot, "relax")
    rel = Relations.from_model(nominal)
    assert violation(Chain.from_model(relax), rel) > 1e-5  # the relax robot breaks them
    samples = simulated_samples(Setup(nominal, relax), np.random.default_rng(4))
    for method in ("constrained", "projection"):
        res = fit(nominal, samples, FitSpec(method=method))
        assert violation(Chain.from_model(res.model), rel) < 1e-10, method
        assert res.constraint_violation < 1e-10
    free = fit(nominal, samples, FitSpec(method="free"))
    assert violation(Chain.from_model(free.model), rel) > 1e-5


def test_random_chains_with_prismatic_and_screw_joints() -> None:
    nominal = random_chain("rrphr", seed=11, screw=True, ratios=True)
    rng = np.random.default_rng(0)
    # truth: every twist moved by a small rigid motion, ratios and pitch changed
    chain = Chain.from_model(nominal)
    eta = rng.normal(scale=[0.005] * 3 + [0.02] * 3, size=(chain.n, 6))
    true_chain = chain.updated(eta, rng.normal(scale=0.01, size=6), np.zeros(chain.n),
                               rng.normal(scale=0.01, size=chain.n),
                               np.where(chain.screw_of >= 0, 0.003, 0.0))
    truth = nominal.with_chain(true_chain)
    res = fit(nominal, exact_samples(truth, 80, 5))
    theta_v = random_theta(nominal, 100, rng)
    assert model_error(res.model, truth, theta_v).max() < 1e-10


def test_whitening_protects_position_accuracy_from_orientation_noise() -> None:
    """Unweighted, orientation noise times the lever arm (p × δω) swamps the position."""
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = simulated_samples(Setup(nominal, truth), np.random.default_rng(8))
    theta_v = random_theta(nominal, 300, np.random.default_rng(9))
    white = fit(nominal, samples, FitSpec(weighting="whiten"))
    plain = fit(nominal, samples, FitSpec(weighting="none"))
    e_white = model_error(white.model, truth, theta_v).max()
    e_plain = model_error(plain.model, truth, theta_v).max()
    assert e_white < 0.05  # mm: tens of micrometres
    assert e_plain > 3 * e_white


def test_too_few_samples_say_how_many_more() -> None:
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    with pytest.raises(InsufficientDataError, match=r"need at least 5 samples \(2 more\)") as e:
        fit(nominal, exact_samples(truth, 3, 0))
    assert e.value.needed == 5 and e.value.have == 3
    samples = exact_samples(truth, 40, 0)
    frozen = Samples(samples.joint_names, samples.theta.copy(), samples.poses)
    frozen.theta[:, 2] = 0.3
    frozen = Samples(frozen.joint_names, frozen.theta, Chain.from_model(truth).forward(
        frozen.theta))
    with pytest.raises(InsufficientDataError, match="poorly excited joints: joint_3"):
        fit(nominal, frozen)


def test_bad_options_are_refused() -> None:
    nominal = paper("6dof", "nominal")
    samples = exact_samples(nominal, 10, 0)
    with pytest.raises(ConfigError, match="unknown method 'magic'; expected one of free, "
                       "constrained, projection, offsets, frames"):
        fit(nominal, samples, FitSpec(method="magic"))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="unknown method 'magic'; expected one of auto, "
                       "free, constrained, projection, offsets, frames"):
        identify(nominal, samples, Options(method="magic"))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="unknown compliance 'sometimes'"):
        identify(nominal, samples, Options(compliance="sometimes"))


def test_whitened_jacobian_is_the_whitening_matrices_times_the_jacobian() -> None:
    """The fit whitens inside the Jacobian product (measurement frame): the same numbers
    as the matrices [[I, -p̂], [0, I]] / σ, written out here sample by sample, applied
    to the unweighted rows."""
    nominal, truth = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = simulated_samples(Setup(nominal, truth), np.random.default_rng(12))
    white, basis = linearised(nominal, samples, "free", "whiten")
    plain, _ = linearised(nominal, samples, "free", "none")
    m, p = len(samples), basis.size
    rows = plain.reshape(m, 6, p)
    expected = np.empty_like(rows)
    for i, x in enumerate(samples.poses[:, :3, 3]):
        w = np.zeros((6, 6))
        w[:3, :3] = np.eye(3) / 0.02
        w[:3, 3:] = -np.array([[0, -x[2], x[1]], [x[2], 0, -x[0]], [-x[1], x[0], 0]]) / 0.02
        w[3:, 3:] = np.eye(3) / 0.0002
        expected[i] = w @ rows[i]
    np.testing.assert_allclose(white, expected.reshape(-1, p), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("robot", ["6dof", "scara"])
@pytest.mark.parametrize("method", ["free", "constrained"])
def test_stopping_on_the_extrapolated_gain_loses_nothing(robot: str, method: str) -> None:
    """The fit stops without relinearising once the remaining gain, extrapolated from
    the last two decreases, is negligible, and keeps its free basis while it still
    complements the kernel. Iterating on from its result with ftol = 0 (down to
    round-off) must neither lower the cost nor move the model measurably."""
    nominal, truth = paper(robot, "nominal"), paper(robot, "strict")
    samples = simulated_samples(Setup(nominal, truth), np.random.default_rng(21))
    # the stated noise in both fits: the test is about the stopping rule, not the noise
    res = fit(nominal, samples, FitSpec(method=method, noise="fixed"))
    assert res.converged
    again = fit(res.model, samples, FitSpec(method=method, ftol=0.0, warm_start=False,
                                                 noise="fixed"))
    cost, polished = res.cost_history[-1], again.cost_history[-1]
    assert polished == pytest.approx(cost, rel=1e-9)
    theta_v = random_theta(nominal, 200, np.random.default_rng(22))
    # the polish moves the model by far less than its noise-level accuracy (~0.02 mm)
    assert model_error(res.model, again.model, theta_v).max() < 1e-5


def test_the_frames_fit_is_a_registration_and_offsets_add_the_inner_joints() -> None:
    """Noise-free: a truth that is the nominal seen from another measurement frame with
    another tool mount is fitted exactly by ``frames`` (12 parameters); one with zero
    offsets on the inner joints as well needs ``offsets`` (12 + n - 2), which recovers
    it exactly where ``frames`` cannot."""
    from poe_calibration.core.fit.bases import independent_offsets
    from poe_calibration.core.measurement.frames import apply_frames

    nominal = paper("6dof", "nominal")
    x = se3.exp(np.array([300.0, -200.0, 50.0, 0.2, -0.1, 0.3]))
    y = se3.exp(np.array([5.0, -3.0, 8.0, 0.01, 0.02, -0.01]))
    moved = apply_frames(nominal, (x, y))
    theta = random_theta(nominal, 40, np.random.default_rng(4))
    samples = Samples(nominal.joint_names, theta, Chain.from_model(moved).forward(theta))
    frames = fit(nominal, samples, FitSpec(method="frames", noise="fixed"))
    assert frames.parameters == frames.rank == 12
    assert frames.after.max_position < 1e-6 and frames.after.max_orientation < 1e-9
    chain = Chain.from_model(moved)
    assert independent_offsets(chain) == [1, 2, 3, 4]  # the first's is X, the last's Y
    offset = np.array([0.0, 0.01, -0.02, 0.015, 0.01, 0.0])
    shifted = Samples(nominal.joint_names, theta, chain.forward(theta + offset))
    assert fit(nominal, shifted, FitSpec(method="frames", noise="fixed")
               ).after.max_position > 1.0  # mm: frames cannot follow the offsets
    offsets = fit(nominal, shifted, FitSpec(method="offsets", noise="fixed"))
    assert offsets.parameters == offsets.rank == 16
    assert offsets.after.max_position < 1e-6 and offsets.after.max_orientation < 1e-9


def test_a_scara_has_no_independent_offset_of_its_lift() -> None:
    """The SCARA's prismatic joint moves along the axes of the revolute joints before
    it: its offset is a shift of the measurement frame, not an offset of its own."""
    from poe_calibration.core.fit.bases import independent_offsets

    scara = Chain.from_model(paper("scara", "nominal"))
    assert 2 not in independent_offsets(scara)  # joint 3, the lift


def test_offsets_of_several_joints_update_the_chain_exactly() -> None:
    """A step's joint offsets on several joints at once give the chain whose forward
    kinematics is the old one's at θ + δ (eq. 7 applied joint by joint, exactly)."""
    chain = Chain.from_model(paper("6dof", "strict"))
    n = chain.n
    offsets = np.array([0.03, 0.01, -0.02, 0.015, 0.01, -0.04])
    moved = chain.updated(np.zeros((n, 6)), np.zeros(6), offsets, np.zeros(n), np.zeros(n))
    theta = random_theta(paper("6dof", "strict"), 20, np.random.default_rng(1))
    scale = np.abs(chain.forward(theta)[:, :3, 3]).max()
    np.testing.assert_allclose(moved.forward(theta), chain.forward(theta + offsets),
                               atol=1e-12 * scale)
