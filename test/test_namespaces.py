"""Two bipeds side by side: gait_server + biped_sim pairs in two namespaces stay apart.

Two pairs run as real processes (``-r __ns:=/left``, ``-r __ns:=/right``, as
``walk.launch.py namespace:=...`` starts them) on one domain. The ROS graph is then read
(publishers and subscriptions per topic, with their nodes' namespaces): each stream has one
publisher, its own namespace's gait_server, and one subscriber, its own biped_sim; and no
node uses a name outside its namespace other than the ROS-global ones.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Dict, List

import pytest
import rclpy
from rclpy.node import Node

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parent.parent
NAMESPACES = ('/left', '/right')
#: Names that stay global by ROS convention (plus rclpy's own per-node /rosout, /parameter_events).
GLOBAL_NAMES = {'/clock', '/tf', '/tf_static', '/diagnostics', '/robot_description',
                '/rosout', '/parameter_events'}


@pytest.fixture(scope='module')
def graph():
    """Topic -> (publisher namespaces and names, subscriber namespaces and names)."""
    domain = 130 + os.getpid() % 40
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')]))
    processes = []
    for namespace in NAMESPACES:
        for args in (['biped_gait.ros.gait_server', '--ros-args', '--params-file',
                      'config/gait.yaml'],
                     ['biped_gait.ros.biped_sim', '--ros-args', '-p', 'record:=false',
                      '-p', 'report_topic:=gait_server/report']):
            processes.append(subprocess.Popen(
                [sys.executable, '-m', *args, '-r', f'__ns:={namespace}'], cwd=REPO, env=env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    topics: Dict[str, Dict[str, List[str]]] = {}
    try:
        node = Node('namespace_graph_check', context=context)
        expected = {f'{ns}/{name}' for ns in NAMESPACES for name in ('gait_server', 'biped_sim')}
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            nodes = {f'{ns.rstrip("/")}/{n}' for n, ns in node.get_node_names_and_namespaces()}
            streams = [node.get_subscriptions_info_by_topic(f'{ns}/joint_trajectory')
                       for ns in NAMESPACES]
            if expected <= nodes and all(streams):
                break
            time.sleep(0.5)
        time.sleep(1.0)                      # the rest of the endpoints
        for name, _ in node.get_topic_names_and_types():
            topics[name] = {
                'publishers': [f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                               for i in node.get_publishers_info_by_topic(name)],
                'subscribers': [f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                                for i in node.get_subscriptions_info_by_topic(name)]}
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        for process in processes:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        for process in processes:
            try:
                process.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(timeout=5.0)
    return topics


@pytest.mark.timeout(120)
def test_each_stream_goes_from_its_server_to_its_simulator(graph):
    """/left/joint_trajectory: left's gait_server to left's biped_sim only; same for right."""
    for namespace in NAMESPACES:
        stream = graph.get(f'{namespace}/joint_trajectory')
        assert stream, sorted(graph)
        assert stream['publishers'] == [f'{namespace}/gait_server']
        assert stream['subscribers'] == [f'{namespace}/biped_sim']


def _outside(graph, node: str) -> List[str]:
    """Topics ``node`` uses outside its namespace that are not ROS-global."""
    namespace = node.rsplit('/', 1)[0]
    return sorted(topic for topic, ends in graph.items()
                  if node in ends['publishers'] + ends['subscribers']
                  and not topic.startswith(namespace + '/') and topic not in GLOBAL_NAMES)


@pytest.mark.timeout(120)
def test_gait_servers_use_only_their_namespace(graph):
    """Every topic of a namespaced gait_server is in its namespace or ROS-global."""
    for namespace in NAMESPACES:
        assert _outside(graph, f'{namespace}/gait_server') == []


@pytest.mark.timeout(120)
def test_simulators_use_only_their_namespace(graph):
    """Every topic of a namespaced biped_sim is in its namespace or ROS-global."""
    for namespace in NAMESPACES:
        assert _outside(graph, f'{namespace}/biped_sim') == []
