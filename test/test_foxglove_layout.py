"""docs/foxglove-layout.json works on the bag it ships for.

The layout's topics and plot paths are collected from the JSON. The bag is a short
recording of its own (the demo's test belongs to ``test/test_demo.py`` and takes
minutes): a real ``gait_server`` and ``biped_sim`` over DDS, ``biped_sim`` recording the
graph as in the demo, stopped after ~3 s of walking (1500 joint states at 500 Hz). Every
topic the layout references must be in that bag with messages, every plot path must
resolve to a number on a recorded message that has a header (the plots use header
stamps), and with header stamps the planned and simulated joint angles line up.
"""

import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Dict, Iterator, List, Set

from helpers.spinning import BackgroundSpin
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
import yaml

REPO = Path(__file__).resolve().parent.parent
LAYOUT = json.loads((REPO / 'docs' / 'foxglove-layout.json').read_text(encoding='utf-8'))
#: Joint states recorded before the nodes are stopped (3 s at 500 Hz: 4 steps).
STATES = 1500
_TOKEN = re.compile(r'\.(\w+)|\[(\d+)\]')


def _walk(value: Any) -> Iterator[Any]:
    yield value
    if isinstance(value, dict):
        for item in value.values():
            yield from _walk(item)
    elif isinstance(value, list):
        for item in value:
            yield from _walk(item)


def plot_paths() -> List[Dict[str, Any]]:
    """Every series of every Plot panel."""
    return [path for key, panel in LAYOUT['configById'].items() if key.startswith('Plot!')
            for path in panel['paths']]


def layout_topics() -> Set[str]:
    """Every topic the layout reads: panel topics, layer topics, message paths."""
    topics: Set[str] = set()
    for node in _walk(LAYOUT['configById']):
        if not isinstance(node, dict):
            continue
        topics.update(name for name in node.get('topics', {}) if name.startswith('/'))
        for key in ('topic', 'topicPath', 'value'):
            if isinstance(node.get(key), str) and node[key].startswith('/'):
                topics.add(node[key].split('.')[0])
    return topics


def _field(msg: Any, path: str) -> Any:
    """The value at a Foxglove message path (``.a.b[2].c``) of a decoded message."""
    for name, index in _TOKEN.findall(path):
        msg = getattr(msg, name) if name else msg[int(index)]
    return msg


def test_layout_reads_topics_and_plots_by_header_stamp():
    """The layout references the robot, stream, simulator topics; every series uses headerStamp."""
    topics = layout_topics()
    assert {'/robot_description', '/joint_states', '/joint_trajectory'} <= topics
    assert all(re.fullmatch(r'(/[A-Za-z_][\w]*)+', t) for t in topics), topics
    assert plot_paths() and {p['timestampMethod'] for p in plot_paths()} == {'headerStamp'}


def _env(domain: int) -> Dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=os.pathsep.join([str(REPO), env.get('PYTHONPATH', '')]))
    return env


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=30.0)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=5.0)


@pytest.fixture(scope='module')
def bag(tmp_path_factory) -> Dict[str, List[Any]]:
    """Topic -> decoded messages of a short recording of gait_server + biped_sim."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    domain = 90 + os.getpid() % 40
    directory = tmp_path_factory.mktemp('layout') / 'bag'
    log = tempfile.TemporaryFile(mode='w+')
    start = [sys.executable, '-m']
    processes = [subprocess.Popen(start + args, cwd=REPO, env=_env(domain), stdout=log,
                                  stderr=subprocess.STDOUT, start_new_session=True)
                 for args in (['biped_gait.ros.gait_server', '--ros-args', '--params-file',
                               'config/gait.yaml'],
                              ['biped_gait.ros.biped_sim', '--ros-args', '-p',
                               f'bag_dir:={directory}', '-p', 'start_delay:=0.5'])]
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    count, done = [0], threading.Event()

    def on_state(_: bytes) -> None:
        count[0] += 1
        if count[0] >= STATES:
            done.set()
    try:
        node = Node('layout_bag_listener', context=context)
        node.create_subscription(JointState, '/joint_states', on_state,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
                                 raw=True)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spin = BackgroundSpin(executor, context)
        deadline = time.monotonic() + 120.0
        while not done.wait(0.2) and time.monotonic() < deadline and \
                all(p.poll() is None for p in processes):
            pass
        spin.stop()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        for process in reversed(processes):      # the simulator first: it ends the bag
            _stop(process)
        log.seek(0)
        output = log.read()
        log.close()
    assert done.is_set(), f'{count[0]} joint states only:\n{output[-3000:]}'
    info = yaml.safe_load((directory / 'metadata.yaml').read_text())
    messages: Dict[str, List[Any]] = {}
    for name in info['rosbag2_bagfile_information']['relative_file_paths']:
        with open(directory / name, 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages():
                messages.setdefault(channel.topic, []).append(msg)
    return messages


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_every_layout_topic_is_in_the_bag(bag):
    """Each topic the layout references was recorded, with messages."""
    missing = sorted(t for t in layout_topics() if not bag.get(t))
    assert not missing, f'not in the bag: {missing}; recorded: {sorted(bag)}'


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_every_plot_path_resolves_on_a_recorded_message(bag):
    """Each series is a number on its topic's messages, which carry a header stamp."""
    for series in plot_paths():
        topic, _, path = series['value'].partition('.')
        msg = bag[topic][-1]
        assert hasattr(msg, 'header'), topic
        assert isinstance(_field(msg, '.' + path), (int, float)), series['value']


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_planned_and_simulated_angles_line_up_by_header_stamp(bag):
    """By header stamps the simulated angles follow the plan with no time shift.

    At each joint state's stamp the plan (interpolated at its own stamps) is within
    0.01 rad in the median, and closer than with the stamps shifted by +/-10 ms.
    """
    def ns(stamp: Any) -> int:
        return stamp.sec * 1_000_000_000 + stamp.nanosec
    names = list(bag['/joint_trajectory'][0].joint_names)
    planned = sorted((ns(m.header.stamp), list(m.points[0].positions))
                     for m in bag['/joint_trajectory'])
    t_plan = np.array([t for t, _ in planned], dtype=np.int64)
    q_plan = np.array([q for _, q in planned])
    states = [(ns(m.header.stamp), [m.position[list(m.name).index(n)] for n in names])
              for m in bag['/joint_states']]
    t_sim = np.array([t for t, _ in states], dtype=np.int64)
    q_sim = np.array([q for _, q in states])
    inside = (t_sim >= t_plan[0] + 10_000_000) & (t_sim <= t_plan[-1] - 10_000_000)
    assert inside.mean() > 0.9, 'the two streams are not stamped on one clock'

    def error(joint: int, shift_ns: int) -> float:
        plan = np.interp(t_sim[inside] + shift_ns, t_plan, q_plan[:, joint])
        return float(np.median(np.abs(plan - q_sim[inside, joint])))
    for joint, name in enumerate(names):
        aligned = error(joint, 0)
        assert aligned < 0.01, (name, aligned)
        assert aligned < min(error(joint, -10_000_000), error(joint, 10_000_000)), name
