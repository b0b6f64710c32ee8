"""The poe_calibration_msgs interfaces, built by `make setup`, work through rclpy.

A publisher/subscriber pair carries a CalibratedModel unchanged, and an Identify
service answers a client, all inside this process with its own rclpy.Context.
"""

import time

import pytest
import rclpy
from geometry_msgs.msg import Point, Pose, Quaternion, Twist, Vector3
from poe_calibration_msgs.msg import CalibratedModel, CalibrationStatus
from poe_calibration_msgs.srv import Identify
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from ros_domain import domain_id

DOMAIN_ID = domain_id()  # this process's own (ros_domain.py)
TIMEOUT_S = 30.0  # a hang guard: every wait ends as soon as its condition holds


@pytest.fixture
def node(monkeypatch, tmp_path):
    """A node in its own context, discovering on loopback only, in its own domain."""
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN_ID))
    monkeypatch.setenv('ROS_LOG_DIR', str(tmp_path / 'ros_log'))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID)
    node = rclpy.create_node('test_interfaces', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    node.executor_for_test = executor
    try:
        yield node
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def make_model():
    twists = [
        Twist(linear=Vector3(x=0.0, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=1.0)),
        Twist(linear=Vector3(x=-0.4, y=0.0, z=0.0), angular=Vector3(x=0.0, y=1.0, z=0.0)),
        Twist(linear=Vector3(x=0.0, y=0.0, z=1.0), angular=Vector3(x=0.0, y=0.0, z=0.0)),
        Twist(linear=Vector3(x=0.123456789012345, y=-1e-9, z=2.5e-3),
              angular=Vector3(x=0.6, y=0.0, z=0.8)),
    ]
    model = CalibratedModel()
    model.header.frame_id = 'measurement'
    model.header.stamp.sec = 1_700_000_000
    model.header.stamp.nanosec = 123_456_789
    model.joint_names = ['j1', 'j2', 'j3', 'j4']
    model.twists = twists
    model.tool = Pose(position=Point(x=0.5, y=-0.01, z=0.75),
                      orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
    model.reduction_ratios = [1.0, 1.0001, 0.9999, 1.0]
    model.pitches = [0.0, 0.0, 0.0, 0.002]
    model.method = 'levenberg_marquardt'
    model.weighting = 'unit'
    model.samples_used = 50
    model.rank = 24
    model.expected_rank = 24
    model.iterations = 7
    model.rms_position = 1.5e-5
    model.rms_orientation = 2.0e-5
    return model


def twist_numbers(model):
    return [(t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z)
            for t in model.twists]


def assert_same_model(got, sent):
    assert got.header.frame_id == sent.header.frame_id
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (
        sent.header.stamp.sec, sent.header.stamp.nanosec)
    assert list(got.joint_names) == list(sent.joint_names)
    assert twist_numbers(got) == twist_numbers(sent)
    assert got.tool == sent.tool
    assert list(got.reduction_ratios) == list(sent.reduction_ratios)
    assert list(got.pitches) == list(sent.pitches)
    assert (got.method, got.weighting) == (sent.method, sent.weighting)
    assert (got.samples_used, got.rank, got.expected_rank, got.iterations) == (
        sent.samples_used, sent.rank, sent.expected_rank, sent.iterations)
    assert (got.rms_position, got.rms_orientation) == (sent.rms_position, sent.rms_orientation)


def spin_until(node, done, timeout=TIMEOUT_S, each=None):
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        if each is not None:
            each()
        node.executor_for_test.spin_once(timeout_sec=0.05)
    return done()


def test_calibrated_model_pub_sub_round_trip(node):
    qos = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.VOLATILE)
    received = []
    node.create_subscription(CalibratedModel, 'calibrated_model', received.append, qos)
    pub = node.create_publisher(CalibratedModel, 'calibrated_model', qos)
    sent = make_model()

    assert spin_until(node, lambda: pub.get_subscription_count() > 0), 'no subscriber matched'
    assert spin_until(node, lambda: bool(received), each=lambda: pub.publish(sent)), \
        'CalibratedModel not received'

    got = received[0]
    assert isinstance(got, CalibratedModel)
    assert_same_model(got, sent)


def test_calibration_status_serializes():
    status = CalibrationStatus()
    status.samples = 12
    status.rank = 20
    status.expected_rank = 24
    status.samples_needed = 4
    status.rejected_reasons = ['stale_joint_states', 'moving']
    status.rejected_counts = [3, 1]
    status.poorly_excited_joints = ['j6']
    status.identifying = True
    status.last_message = 'collecting'

    back = deserialize_message(serialize_message(status), CalibrationStatus)
    assert back == status
    assert list(back.rejected_counts) == [3, 1]
    assert back.identifying is True


def test_identify_service_round_trip(node):
    requests = []

    def identify(request, response):
        requests.append(request.method)
        response.success = True
        response.message = f'identified with {request.method or "default"}'
        response.model = make_model()
        response.model.method = request.method
        return response

    node.create_service(Identify, 'identify', identify)
    client = node.create_client(Identify, 'identify')
    assert client.wait_for_service(timeout_sec=TIMEOUT_S), 'Identify service not available'

    future = client.call_async(Identify.Request(method='levenberg_marquardt'))
    assert spin_until(node, future.done), 'no Identify response'
    response = future.result()

    assert requests == ['levenberg_marquardt']
    assert response.success is True
    assert response.message == 'identified with levenberg_marquardt'
    assert_same_model(response.model, make_model())
    assert Identify.Request().method == ''
