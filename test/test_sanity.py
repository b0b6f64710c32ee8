"""Unit and frame sanity before fitting: a planted m-vs-mm mistake or
samples in another frame are refused with the likely cause named, not fitted."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import paper

from poe_calibration.core.fit.fit import fit
from poe_calibration.core.fit.spec import FitSpec
from poe_calibration.core.measurement.frames import apply_frames, estimate_frames
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.measurement.sanity import scale_ratio
from poe_calibration.core.model.model import Model, Target
from poe_calibration.core.planning.simulate import Setup, simulated_samples
from poe_calibration.errors import SampleError


def in_metres(model: Model) -> Model:
    """The same robot with lengths in m (twists' v and the tool's translation / 1000)."""
    joints = tuple(replace(j, twist=np.r_[np.asarray(j.twist[:3]) / 1000, j.twist[3:]])
                   for j in model.joints)
    tool = np.array(model.tool)
    tool[:3, 3] /= 1000
    return replace(model, joints=joints, tool=tool, length_unit="m", measurement=None)


def scaled(samples: Samples, factor: float) -> Samples:
    poses = samples.poses.copy()
    poses[:, :3, 3] *= factor
    return replace(samples, poses=poses)


def test_a_planted_unit_mistake_is_refused() -> None:
    nominal, strict = paper("6dof", "nominal"), paper("6dof", "strict")
    samples = simulated_samples(Setup(nominal, strict), np.random.default_rng(1))
    assert scale_ratio(nominal, samples) == pytest.approx(1.0, abs=0.1)
    in_m = scaled(samples, 1e-3)  # the tracker exported metres, the model is in mm
    with pytest.raises(SampleError, match="look like they are in m while the model is in mm"):
        fit(nominal, in_m)
    with pytest.raises(SampleError, match=r"spread 0\.00"):
        estimate_frames(nominal, in_m)
    metres = in_metres(nominal)
    with pytest.raises(SampleError, match="look like they are in mm while the model is in m"):
        fit(metres, samples)
    # right units: the metre model fits the samples converted to m
    assert fit(metres, in_m).converged
    # the override: the check is skipped (what the fit makes of it is the user's)
    try:
        fit(nominal, in_m, FitSpec(check_scale=False, max_iter=3))
    except SampleError:  # pragma: no cover - the check must not run
        pytest.fail("check_scale=False still checked the scale")
    with pytest.raises(SampleError, match="inches"):
        fit(nominal, scaled(samples, 1 / 25.4))


def test_target_positions_in_the_wrong_unit_are_refused() -> None:
    from poe_calibration.core.planning.simulate import measure_points

    targets = (Target("T0", np.array([0.0, 0, 50])), Target("T1", np.array([40.0, 20, 30])))
    nominal = replace(paper("6dof", "nominal"), targets=targets)
    truth = replace(paper("6dof", "strict"), targets=targets)
    rng = np.random.default_rng(2)
    theta = simulated_samples(Setup(nominal, truth), rng).theta
    x, markers = measure_points(truth, theta, 0.02, rng)
    with pytest.raises(SampleError, match="look like they are in m"):
        fit(nominal, Samples.of_points(nominal.joint_names, theta, x / 1000, markers))


def test_samples_far_from_the_model_are_refused_until_the_frames_are_estimated() -> None:
    """A tracker 3 m away and tens of degrees turned is fitted (identification converges
    from there); positions in a datum 50 m away (20 workspaces) are refused, and fitted
    once the frames are estimated."""
    from scipy.spatial.transform import Rotation

    nominal, strict = paper("6dof", "nominal"), paper("6dof", "strict")
    x = np.eye(4)
    x[:3, :3] = Rotation.from_rotvec([0.3, -0.4, 0.5]).as_matrix()
    x[:3, 3] = [3000.0, -1000.0, 500.0]
    near = simulated_samples(Setup(nominal, apply_frames(strict, (x, np.eye(4)))),
                             np.random.default_rng(3))
    assert fit(nominal, near).after.rms_position < 0.05
    x[:3, 3] = [50_000.0, 0.0, 0.0]
    far = simulated_samples(Setup(nominal, apply_frames(strict, (x, np.eye(4)))),
                            np.random.default_rng(3))
    with pytest.raises(SampleError, match=r"times the workspace .*--estimate-frames"):
        fit(nominal, far)
    assert fit(apply_frames(nominal, estimate_frames(nominal, far)), far).converged
