"""gait_server's live stream passes every acceptance rule of a JointTrajectoryController.

A real ``gait_server`` process runs the README's JTC route: ``config/gait.yaml`` plus the
shipped ``config/ros2_controllers.yaml`` (whose ``gait_server`` section sets
``stream_fields``, ``stamp_mode`` and ``horizon``), remapped onto the controller's topic.
A subscriber of this process stamps every message with its own node clock on receipt,
as the controller's ``topic_callback`` would, and ~2 s of the stream (1000 messages at
500 Hz) go through the rules of ``JointTrajectoryController::validate_trajectory_msg``
(ros2_controllers, jazzy branch, ``joint_trajectory_controller/src/
joint_trajectory_controller.cpp``), restated in ``test/helpers/jtc_rules.py`` and
configured from the controller section of the same YAML file.

Each recommended setting of the README is one case: positions + velocities for the shipped
position/velocity controller, positions + velocities + accelerations for a controller with
an acceleration interface, and ``stamp_mode: zero``. The server runs on the wall clock
(``use_sim_time:=false``); :func:`live_stream` takes the process arguments and the
subscriber's ``use_sim_time``, so a sim-time case is one more parameter set plus a
``/clock`` source.
"""

from dataclasses import replace
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Dict, List, Sequence, Tuple

from helpers.jtc_rules import JtcConfig, violations
from helpers.spinning import BackgroundSpin
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import JointTrajectory

from biped_gait.ros.conversions import POINT_FIELDS

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parent.parent
CONTROLLERS = REPO / 'config' / 'ros2_controllers.yaml'
TOPIC = '/joint_trajectory_controller/joint_trajectory'
#: Messages checked per case: 2 s at the default 500 Hz.
MESSAGES = 1000
#: Bound on the whole wait (start-up with synthesis, then the messages) [s].
TIMEOUT = 90.0
# The route of the README: both params files, the stream remapped onto the JTC's topic.
ROUTE = ('--params-file', 'config/gait.yaml', '--params-file', str(CONTROLLERS),
         '-r', f'joint_trajectory:={TOPIC}', '-p', 'use_sim_time:=false')


def _env(domain: int) -> Dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')]))
    return env


def live_stream(ros_args: Sequence[str], count: int = MESSAGES, use_sim_time: bool = False,
                domain: int = 20 + os.getpid() % 40) -> Tuple[List[Tuple[int, bytes]], str]:
    """Receive ``count`` messages of a gait_server started with ``ros_args``.

    Args:
        ros_args: the server's arguments after ``--ros-args``.
        count: messages to receive (after the first one).
        use_sim_time: the subscriber's ``use_sim_time`` (its clock stamps the receipts).
        domain: ROS_DOMAIN_ID of the server and the subscriber.

    Returns:
        (receive time on the subscriber's clock [ns], serialized message) per message,
        and the server's stderr.
    """
    errors = tempfile.TemporaryFile(mode='w+')
    server = subprocess.Popen(
        [sys.executable, '-m', 'biped_gait.ros.gait_server', '--ros-args', *ros_args],
        cwd=REPO, env=_env(domain), stdout=subprocess.DEVNULL, stderr=errors, text=True,
        start_new_session=True)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    received: List[Tuple[int, bytes]] = []
    done = threading.Event()
    try:
        node = Node('jtc_stream_check', context=context, parameter_overrides=[
            Parameter('use_sim_time', Parameter.Type.BOOL, use_sim_time)])
        clock = node.get_clock()

        def on_message(data: bytes) -> None:
            received.append((clock.now().nanoseconds, data))
            if len(received) > count:
                done.set()

        node.create_subscription(JointTrajectory, TOPIC, on_message,
                                 QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE),
                                 raw=True)
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        spin = BackgroundSpin(executor, context)
        deadline = time.monotonic() + TIMEOUT
        while not done.wait(0.2) and time.monotonic() < deadline and server.poll() is None:
            pass
        spin.stop()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        if server.poll() is None:
            server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(timeout=5.0)
        errors.seek(0)
        stderr = errors.read()
        errors.close()
    # The first message may have waited in the history for the discovery: not checked.
    return received[1:count + 1], stderr


CASES = {
    'shipped: positions+velocities, setpoint stamps': ((), {}),
    'positions+velocities+accelerations': (
        ('-p', 'stream_fields:=[positions, velocities, accelerations]'),
        {'command_interfaces': ('position', 'velocity', 'acceleration')}),
    'positions+velocities, zero stamps': (('-p', 'stamp_mode:=zero'), {}),
}


@pytest.mark.timeout(180)
@pytest.mark.parametrize('case', list(CASES))
def test_every_message_passes_the_jtc_rules(case):
    """~2 s of the live stream: no message breaks a rule of validate_trajectory_msg."""
    extra, controller = CASES[case]
    config = replace(JtcConfig.from_yaml(CONTROLLERS, 'joint_trajectory_controller'),
                     **controller)
    messages, stderr = live_stream((*ROUTE, *extra))
    assert len(messages) == MESSAGES, f'stream too short ({len(messages)}):\n{stderr[-2000:]}'
    refused: Dict[str, int] = {}
    for receipt, data in messages:
        for rule in violations(deserialize_message(data, JointTrajectory), config, receipt):
            refused[rule] = refused.get(rule, 0) + 1
    assert not refused, f'messages refused, per rule: {refused}'


@pytest.mark.timeout(180)
def test_the_stream_carries_the_configured_format():
    """stream_fields and stamp_mode shape every message: only the chosen fields, stamp 0."""
    messages, stderr = live_stream((*ROUTE, '-p', 'stamp_mode:=zero', '-p',
                                    'stream_fields:=[velocities, positions]'), count=50)
    assert len(messages) == 50, stderr[-2000:]
    for _, data in messages:
        msg = deserialize_message(data, JointTrajectory)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 0)
        assert len(msg.points) == 51           # the YAML's horizon + the setpoint
        for point in msg.points:
            sizes = [len(getattr(point, name)) for name in POINT_FIELDS]
            assert sizes == [6, 6, 0, 0]
