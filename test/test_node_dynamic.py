"""calibration_node's parameters changed while it runs, through rclpy's parameter services.

What may change takes effect at once: with auto_capture off a dwell the node received is
not captured; a longer stillness window refuses a dwell shorter than it and averages
the new window's worth of readings; use_sim_time can be set. A bad value is refused
with the reason and changes nothing; what is fixed for the node's life is read_only.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from ros_domain import domain_id
from ros_rig import GUARD, RosClient, feed_dwells, module_rig, publish_dwell

from poe_calibration.core.model.model import random_theta
from poe_calibration.io.model_yaml import load_model

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
CONFIG = Path(__file__).resolve().parent.parent / "config" / "paper_6dof"
TRUTH = load_model(CONFIG / "strict.yaml")
RATE = 200.0  # Hz of the synthetic dwells


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory):
    params = [f"model:={CONFIG / 'nominal.yaml'}", "window:=0.1", "status_period:=0.1",
              "pose_still_tol_position:=0.0002", "pose_still_tol_orientation:=0.002"]
    for client in module_rig(tmp_path_factory, "dynamic", params, TRUTH, DOMAIN_ID):
        client.params = AsyncParameterClient(client.node, "/poe_calibration")
        assert client.params.wait_for_services(GUARD)
        client.thetas = iter(random_theta(TRUTH, 20, np.random.default_rng(8)))
        client.rng = np.random.default_rng(9)
        yield client


def set_params(rig: RosClient, **values: object) -> list:
    """Set parameters one by one; rclpy's SetParametersResult of each."""
    future = rig.params.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    assert rig.spin_until(future.done, GUARD)
    return list(future.result().results)


def get_param(rig: RosClient, name: str) -> object:
    future = rig.params.get_parameters([name])
    assert rig.spin_until(future.done, GUARD)
    return parameter_value_to_python(future.result().values[0])


def dwell(rig: RosClient, theta: np.ndarray, start: float, duration: float) -> float:
    return publish_dwell(rig.joints, rig.poses, TRUTH, theta, start, duration=duration,
                         rate=RATE, sigma_p=2e-5, sigma_o=2e-4, rng=rig.rng)


def received_dwell(rig: RosClient, theta: np.ndarray, duration: float) -> None:
    """Publish a dwell and wait until the node's counters show it received (most of it:
    the streams are best effort), then a little longer for it to be judged."""
    status = rig.statuses[-1]
    want = round(0.8 * duration * RATE)
    rig.last_stamp = dwell(rig, theta, max(time.time(), rig.last_stamp) + 0.05, duration)
    assert rig.spin_until(lambda: rig.statuses[-1].joint_states - status.joint_states >= want
                          and rig.statuses[-1].poses - status.poses >= want, GUARD)
    rig.spin_for(0.3)


def test_auto_capture_off_then_on(rig) -> None:
    before = rig.statuses[-1].samples
    assert all(r.successful for r in set_params(rig, auto_capture=False))
    received_dwell(rig, next(rig.thetas), 0.3)
    assert rig.statuses[-1].samples == before, "captured with auto_capture off"
    assert all(r.successful for r in set_params(rig, auto_capture=True))
    theta = next(rig.thetas)
    rig.last_stamp = feed_dwells(rig, lambda: rig.statuses[-1].samples,
                                 lambda k, start: dwell(rig, theta, start, 0.3), 1,
                                 max(time.time(), rig.last_stamp))
    assert rig.statuses[-1].samples == before + 1


def test_a_longer_window_refuses_a_short_dwell_and_averages_the_new_window(rig) -> None:
    before = rig.statuses[-1].samples
    assert all(r.successful for r in set_params(rig, window=0.4))
    received_dwell(rig, next(rig.thetas), 0.25)  # still, but shorter than the window
    assert rig.statuses[-1].samples == before
    theta = next(rig.thetas)
    rig.last_stamp = feed_dwells(rig, lambda: rig.statuses[-1].samples,
                                 lambda k, start: dwell(rig, theta, start, 0.6), 1,
                                 max(time.time(), rig.last_stamp))
    averaged = [int(n) for n in re.findall(r"captured \((\d+) joint states",
                                           rig.process.output())]
    assert averaged[-1] >= 0.8 * 0.4 * RATE, averaged  # the 0.4 s window's readings
    assert all(r.successful for r in set_params(rig, window=0.1))


def test_bad_values_are_refused_with_the_reason(rig) -> None:
    out_of_range, crossed, choice, fixed = set_params(
        rig, window=0.05, max_time_offset=0.2, method="bogus", model="other.yaml")
    assert not out_of_range.successful and "window" in out_of_range.reason
    assert not crossed.successful
    assert "'max_time_offset' must be in [0, window=0.1)" in crossed.reason
    assert not choice.successful and "free, constrained, projection" in choice.reason
    assert not fixed.successful and "read-only" in fixed.reason
    assert get_param(rig, "window") == 0.1 and get_param(rig, "method") == "auto"
    assert rig.process.alive()


def test_descriptors_say_what_is_fixed_and_the_ranges(rig) -> None:
    future = rig.params.describe_parameters(["model", "window", "min_samples"])
    assert rig.spin_until(future.done, GUARD)
    model, window, least = future.result().descriptors
    assert model.read_only and model.type == ParameterType.PARAMETER_STRING
    assert not window.read_only and window.floating_point_range[0].from_value == 0.1
    assert least.type == ParameterType.PARAMETER_INTEGER
    assert least.integer_range[0].from_value == 0 and least.description


def test_use_sim_time_is_a_parameter_of_the_node(rig) -> None:
    assert get_param(rig, "use_sim_time") is False
    assert set_params(rig, use_sim_time=True)[0].successful
    assert get_param(rig, "use_sim_time") is True
    assert set_params(rig, use_sim_time=False)[0].successful
