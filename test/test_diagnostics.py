"""/diagnostics of gait_server and biped_sim, and biped_sim's ranged parameter descriptors.

The nodes run as real processes over DDS on simulated time (``use_sim_time:=true``:
biped_sim owns ``/clock``), each scenario in its own ``ROS_DOMAIN_ID`` with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; every process started is killed at the
end. Nothing passes or fails on wall-clock time: waits are on events (a status with
a level arriving), bounded generously so that a slow host only takes longer.
The recorder's drop thresholds are checked in-process with a writer that blocks, the
one deterministic way to drop messages.
"""

import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Dict, Iterator, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from helpers.blocked_writer import BlockedWriter
from helpers.processes import kill_groups, output
from helpers.services import call_service
from helpers.spinning import BackgroundSpin
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
import yaml

from biped_gait.model.robot import load_robot
from biped_gait.ros.biped_sim import PARAMETERS
from biped_gait.ros.diagnostics import (BIPED_SIM_THRESHOLDS, GAIT_SERVER_THRESHOLDS,
                                        SimulationHealth)
from biped_gait.sim.sim_types import EventKind, SimEvent

REPO = Path(__file__).resolve().parent.parent
#: Wall-clock bound [s] of a wait on an event: generous, a slow host only takes longer.
WAIT = 240.0
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
SERVER_STATUSES = ('gait_server: stream', 'gait_server: gait')
SIM_STATUSES = ('biped_sim: real-time factor', 'biped_sim: simulation', 'biped_sim: recorder')


def _domain(offset: int) -> int:
    return 215 + (os.getpid() + offset) % 17


class Processes:
    """Child processes in one ROS domain (output to files); all killed by :meth:`kill_all`."""

    def __init__(self, domain: int) -> None:
        self.domain = domain
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
                        PYTHONPATH=os.pathsep.join(filter(None, [
                            str(REPO), os.environ.get('PYTHONPATH')])))
        self.started: List[subprocess.Popen] = []

    def start(self, module: str, *ros_args: str) -> subprocess.Popen:
        """``python -m module --ros-args -p use_sim_time:=true *ros_args``."""
        log = tempfile.TemporaryFile('w+')
        process = subprocess.Popen(
            [sys.executable, '-m', module, '--ros-args', '-p', 'use_sim_time:=true',
             *ros_args], env=self.env, cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True)
        process.log = log
        self.started.append(process)
        return process

    def gait_server(self, *ros_args: str) -> subprocess.Popen:
        """The gait server (``config/gait.yaml`` unless a params file is given)."""
        if '--params-file' not in ros_args:
            ros_args = ('--params-file', 'config/gait.yaml', *ros_args)
        return self.start('biped_gait.ros.gait_server', *ros_args)

    def sim(self, *ros_args: str) -> subprocess.Popen:
        """biped_sim."""
        return self.start('biped_gait.ros.biped_sim', *ros_args)

    def logs(self) -> str:
        """The tail of every process's output."""
        return '\n'.join(f'--- {" ".join(p.args[2:4])}:\n{output(p)[-3000:]}'
                         for p in self.started)

    def kill_all(self) -> None:
        """SIGKILL every process still running (its whole group)."""
        kill_groups(self.started, timeout=10)


class Listener:
    """The test's node: every /diagnostics status with its header stamp; service calls."""

    def __init__(self, domain: int) -> None:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node('diagnostics_test_listener', context=self.context)
        self.lock = threading.Lock()
        self.statuses: List[Tuple[int, DiagnosticStatus]] = []   # (stamp [ns], status)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      QoSProfile(depth=100,
                                                 reliability=ReliabilityPolicy.RELIABLE))
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinner = BackgroundSpin(self.executor, self.context)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self.lock:
            self.statuses += [(stamp, status) for status in msg.status]

    def received(self, name: Optional[str] = None) -> List[Tuple[int, DiagnosticStatus]]:
        """Each status so far, or each named ``name``, with its header stamp [ns]."""
        with self.lock:
            return [(t, s) for t, s in self.statuses if name is None or s.name == name]

    def wait_for(self, name: str, level: bytes, procs: Processes,
                 text: str = '') -> DiagnosticStatus:
        """The first status ``name`` at ``level`` (its message containing ``text``)."""
        end = time.monotonic() + WAIT
        while time.monotonic() < end:
            for _, status in self.received(name):
                if status.level == level and text in status.message:
                    return status
            time.sleep(0.1)
        seen = sorted({(s.name, s.level, s.message) for _, s in self.received()})[-20:]
        raise AssertionError(f'no {name!r} at level {level!r} ({text!r}) within {WAIT} s; '
                             f'seen {seen}\n{procs.logs()}')

    def call(self, service_type: Any, name: str, request: Any) -> Any:
        """Call service ``name`` (waiting for it, bounded); its response."""
        client = self.node.create_client(service_type, name)
        try:
            return call_service(client, name, request, WAIT)
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        """Stop spinning and shut the test's context down."""
        self._spinner.stop()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def scenario() -> Iterator[Any]:
    """Yield a scenario starter, ``make(offset)`` -> (Processes, Listener); cleaned up."""
    made: List[Tuple[Processes, Listener]] = []

    def make(offset: int) -> Tuple[Processes, Listener]:
        procs = Processes(_domain(offset))
        made.append((procs, Listener(procs.domain)))
        return made[-1]
    yield make
    for procs, listener in made:
        procs.kill_all()
        listener.close()


def _values(status: DiagnosticStatus) -> Dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


# -- a normal walk, both nodes from one params file ---------------------------------------
#: The params file of the walk: one section per node, the ROS 2 layout (thresholds nested).
WALK_SERVER = {'diagnostics': {'clock_timeout': 30.0, 'min_stability_margin': 0.01}}
WALK_SIM = {'real_time_factor': 0.0, 'start_delay': 0.3,
            'diagnostics': {'dropped_warn': 5, 'min_real_time_fraction': 0.5}}


@pytest.fixture(scope='module')
def walk(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Tuple[Processes, Listener, Dict]]:
    """gait_server and biped_sim walking (recording), both given one params file."""
    tmp = tmp_path_factory.mktemp('walk')
    gait = yaml.safe_load((REPO / 'config' / 'gait.yaml').read_text())
    layout = {'gait_server': {'ros__parameters': {**gait['gait_server']['ros__parameters'],
                                                  **WALK_SERVER}},
              'biped_sim': {'ros__parameters': {**WALK_SIM, 'bag_dir': str(tmp / 'bag')}}}
    path = tmp / 'params.yaml'
    path.write_text(yaml.safe_dump(layout))
    procs = Processes(_domain(0))
    listener = Listener(procs.domain)
    try:
        procs.gait_server('--params-file', str(path))
        procs.sim('--params-file', str(path))
        listener.wait_for('biped_sim: simulation', OK, procs, 'simulating')
        yield procs, listener, layout
    finally:
        procs.kill_all()
        listener.close()


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_normal_walk_reports_every_status_ok_from_both_nodes(walk) -> None:
    """Each node's statuses arrive on /diagnostics, OK, with the robot as hardware_id."""
    procs, listener, _ = walk
    robot = load_robot('paper').name
    for name in SERVER_STATUSES + SIM_STATUSES:
        status = listener.wait_for(name, OK, procs)
        assert status.hardware_id == robot, (name, status.hardware_id)
        assert status.values, name


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_diagnostics_are_stamped_with_simulated_time(walk) -> None:
    """Header stamps follow /clock (seconds since the simulation began), not the epoch."""
    procs, listener, _ = walk
    for name in ('gait_server: stream', 'biped_sim: simulation'):
        listener.wait_for(name, OK, procs)
    clock = listener.call(GetParameters, '/biped_sim/get_parameters',
                          GetParameters.Request(names=['use_sim_time']))
    assert clock.values[0].bool_value
    walking = [t for t, s in listener.received() if s.name == 'biped_sim: simulation'
               and 'simulating' in s.message]
    assert walking and all(0 < t < 10 ** 6 * 1_000_000_000 for t in walking), walking[:5]
    epoch = time.time_ns()
    assert all(abs(t - epoch) > 10 ** 8 * 1_000_000_000 for t, _ in listener.received())


def _parameter_value(value: ParameterValue) -> Any:
    return {ParameterType.PARAMETER_DOUBLE: value.double_value,
            ParameterType.PARAMETER_INTEGER: value.integer_value,
            ParameterType.PARAMETER_BOOL: value.bool_value,
            ParameterType.PARAMETER_STRING: value.string_value}.get(value.type)


def _flat(section: Dict[str, Any], prefix: str = '') -> Dict[str, Any]:
    out = {}
    for key, value in section.items():
        if isinstance(value, dict):
            out.update(_flat(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_both_nodes_read_their_section_of_one_params_file(walk) -> None:
    """gait_server: and biped_sim: sections (ros__parameters, nested names) reach each node."""
    _, listener, layout = walk
    for node in ('gait_server', 'biped_sim'):
        wanted = {k: v for k, v in _flat(layout[node]['ros__parameters']).items()
                  if not isinstance(v, str) or node == 'biped_sim'}
        response = listener.call(GetParameters, f'/{node}/get_parameters',
                                 GetParameters.Request(names=list(wanted)))
        got = dict(zip(wanted, map(_parameter_value, response.values)))
        assert got == wanted, node


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_biped_sim_describes_every_limit_it_enforces(walk) -> None:
    """describe_parameters shows each declared range; read-only as declared."""
    _, listener, _ = walk
    names = list(PARAMETERS)
    response = listener.call(DescribeParameters, '/biped_sim/describe_parameters',
                             DescribeParameters.Request(names=names))
    assert len(response.descriptors) == len(names)
    ranged = 0
    for name, descriptor in zip(names, response.descriptors):
        spec = PARAMETERS[name]
        assert descriptor.read_only == (not spec.dynamic), name
        floating = [(r.from_value, r.to_value) for r in descriptor.floating_point_range]
        integer = [(r.from_value, r.to_value) for r in descriptor.integer_range]
        if spec.limits is None:
            assert not floating and not integer, name
        elif spec.floating:
            assert floating == [tuple(map(float, spec.limits))] and not integer, name
            ranged += 1
        else:
            assert integer == [tuple(map(int, spec.limits))] and not floating, name
            ranged += 1
    assert ranged >= len(BIPED_SIM_THRESHOLDS) + 20


def _set(listener: Listener, name: str, value: ParameterValue) -> Any:
    request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=value)])
    return listener.call(SetParameters, '/biped_sim/set_parameters', request).results[0]


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_biped_sim_refuses_a_value_beyond_its_described_limit(walk) -> None:
    """A dynamic parameter set beyond its range, as a double or an integer, is refused."""
    _, listener, _ = walk
    low, high = PARAMETERS['kp'].limits
    assert PARAMETERS['kp'].dynamic
    as_double = _set(listener, 'kp', ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                    double_value=float(high) * 2))
    as_integer = _set(listener, 'kp', ParameterValue(type=ParameterType.PARAMETER_INTEGER,
                                                     integer_value=int(low) - 1))
    inside = _set(listener, 'kp', ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                 double_value=PARAMETERS['kp'].default))
    assert not as_double.successful and 'kp' in as_double.reason
    assert not as_integer.successful and 'kp' in as_integer.reason
    assert f'{low:g}' in as_integer.reason and f'{high:g}' in as_integer.reason
    assert inside.successful, inside.reason


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_an_out_of_range_launch_value_stops_biped_sim_naming_the_limit() -> None:
    """biped_sim started with a value beyond a declared range exits 1 and says which."""
    name = 'integrator_step'
    high = PARAMETERS[name].limits[1]
    procs = Processes(_domain(5))
    try:
        process = procs.sim('-p', 'record:=false', '-p', f'{name}:={high * 10}')
        assert process.wait(timeout=WAIT) == 1, output(process)[-3000:]
        text = output(process)
    finally:
        procs.kill_all()
    assert name in text and (f'{high:g}' in text or repr(high) in text), text[-3000:]


# -- WARN and ERROR, triggered on purpose ---------------------------------------------------
@pytest.fixture(scope='module')
def troubled() -> Iterator[Tuple[Processes, Listener, Dict[str, float]]]:
    """A gait margin below the server's threshold; a simulation that falls and is slow."""
    procs = Processes(_domain(1))
    listener = Listener(procs.domain)
    setup = {'min_stability_margin': 0.5, 'tick_sleep': 0.01}
    try:
        margin = setup['min_stability_margin']
        procs.gait_server('-p', f'diagnostics.min_stability_margin:={margin}')
        procs.sim('-p', 'record:=false', '-p', 'start_delay:=0.3', '-p', 'fall_hip_height:=0.9',
                  '-p', f'tick_sleep:={setup["tick_sleep"]}', '-p', 'real_time_factor:=1.0')
        yield procs, listener, setup
    finally:
        procs.kill_all()
        listener.close()


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_fall_is_an_error_of_the_simulation(troubled) -> None:
    """fall_hip_height above the hip makes it fall at once: the simulation status is ERROR."""
    procs, listener, _ = troubled
    status = listener.wait_for('biped_sim: simulation', ERROR, procs)
    values = _values(status)
    assert 'fallen' in status.message
    assert int(values['falls']) >= 1 and values['state'] == 'error'


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_margin_below_the_threshold_warns_on_the_gait(troubled) -> None:
    """A feasible gait whose ZMP margin is below diagnostics.min_stability_margin: WARN."""
    procs, listener, setup = troubled
    status = listener.wait_for('gait_server: gait', WARN, procs)
    values = _values(status)
    assert float(values['min_stability_margin_m']) == setup['min_stability_margin']
    assert 0 < float(values['stability_margin_m']) < setup['min_stability_margin']
    assert not any(s.level != WARN for _, s in listener.received('gait_server: gait'))


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_simulation_slower_than_requested_warns_on_its_real_time_factor(troubled) -> None:
    """tick_sleep makes every 2 ms tick take >= 10 ms of wall time: factor <= 0.2 < 0.9 x 1."""
    procs, listener, setup = troubled
    status = listener.wait_for('biped_sim: real-time factor', WARN, procs)
    values = _values(status)
    fraction = BIPED_SIM_THRESHOLDS['diagnostics.min_real_time_fraction'].default
    assert float(values['min_fraction']) == fraction and float(values['requested']) == 1.0
    bound = (1 / 500.0) / setup['tick_sleep']            # simulated per wall second, at most
    assert 0 < float(values['achieved']) <= bound * 1.05 < fraction


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_clock_that_stops_while_streaming_warns_on_the_stream(scenario) -> None:
    """After biped_sim (the /clock) ends, the stream status turns WARN within the timeout."""
    procs, listener = scenario(2)
    timeout = 1.0
    assert GAIT_SERVER_THRESHOLDS['diagnostics.clock_timeout'].limits[0] <= timeout
    procs.gait_server('-p', f'diagnostics.clock_timeout:={timeout}')
    sim = procs.sim('-p', 'record:=false', '-p', 'start_delay:=0.3',
                    '-p', 'real_time_factor:=0.0')
    listener.wait_for('gait_server: stream', OK, procs, 'ticks on /clock')
    sim.send_signal(signal.SIGTERM)
    assert sim.wait(timeout=WAIT) == 0, output(sim)[-3000:]
    status = listener.wait_for('gait_server: stream', WARN, procs, 'no /clock')
    values = _values(status)
    assert float(values['clock_age_s']) > timeout == float(values['clock_timeout_s'])
    assert int(values['ticks_published']) > 0


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_lateness_above_the_threshold_warns_on_a_wall_clock_stream(scenario) -> None:
    """use_sim_time false, diagnostics.max_lateness 0: any lateness at all is a WARN."""
    procs, listener = scenario(4)
    procs.gait_server('-p', 'use_sim_time:=false', '-p', 'diagnostics.max_lateness:=0.0',
                      '-p', 'realtime_priority:=0')
    status = listener.wait_for('gait_server: stream', WARN, procs, 'p99 lateness')
    values = _values(status)
    assert values['clock'] == 'wall' and float(values['lateness_limit_s']) == 0.0
    assert float(values['lateness_p99_s']) > 0 and int(values['ticks_published']) > 0


# -- the recorder's thresholds (in-process: a blocked writer drops deterministically) -------
@pytest.mark.ros
@pytest.mark.timeout(120)
@pytest.mark.parametrize('warn, error', [(0, None), (0, 10), (100_000, None),
                                         (100_000, 10)])
def test_recorder_level_follows_the_dropped_thresholds(tmp_path: Path, warn: int,
                                                       error: Optional[int]) -> None:
    """Dropped above dropped_error: ERROR; else above dropped_warn: WARN; else OK."""
    from rclpy.serialization import serialize_message

    from biped_gait.ros.graph_recorder import GraphRecorder

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=_domain(3))
    try:
        node = Node('drop_test', context=context)
        writer = BlockedWriter(tmp_path / 'bag')
        recorder = GraphRecorder(node, writer, include=['/none'], queue_size=1,
                                 dropped_warn=warn, dropped_error=error)
        data = serialize_message(String(data='x'))
        for i in range(200):
            recorder.write_direct('/burst', 'std_msgs/msg/String', data, 1_000 + i)
        status = recorder.health('biped_sim: recorder', 'robot')
        writer.release.set()
        recorder.finish()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    dropped = int(_values(status)['dropped'])
    assert dropped > 10
    expected = ERROR if error is not None and dropped > error else \
        WARN if dropped > warn else OK
    assert status.level == expected, (status.level, status.message)
    assert dropped == recorder.stats['/burst'].dropped


# -- the simulation state machine ----------------------------------------------------------
def _event(kind: EventKind, t: float = 1.0) -> SimEvent:
    return SimEvent(kind, t, f'{kind.value} for the test')


@pytest.mark.parametrize('events, reset, level', [
    ([], False, OK),
    ([EventKind.TOUCHDOWN, EventKind.SLIP], False, OK),
    ([EventKind.FALL], False, ERROR),
    ([EventKind.FALL], True, OK),
    ([EventKind.FALL, EventKind.STREAM_LOST], True, WARN),
    ([EventKind.STREAM_LOST], False, WARN),
    ([EventKind.STREAM_LOST, EventKind.STREAM_RESUMED], False, OK),
    ([EventKind.OVERRUN], True, ERROR),
])
def test_simulation_level_follows_the_events(events: List[EventKind], reset: bool,
                                             level: bytes) -> None:
    """A fall is an error until a reset, an overrun for good, a lost stream until it resumes."""
    health = SimulationHealth()
    health.update(_event(kind, i * 0.1) for i, kind in enumerate(events))
    if reset:
        health.reset()
    status = health.status('biped_sim: simulation', 'robot', 1.0, running=True)
    assert status.level == level, (events, reset, status.message)
    assert math.isclose(float(_values(status)['sim_time_s']), 1.0)


def test_the_readme_lists_every_threshold_with_its_default() -> None:
    """Each diagnostics.* parameter of both nodes is in the README's table with its default."""
    readme = (REPO / 'README.md').read_text()
    table = readme[readme.index('### `/diagnostics`'):]
    table = table[:table.index('\n\n', table.index('| status |'))]
    for name, spec in {**GAIT_SERVER_THRESHOLDS, **BIPED_SIM_THRESHOLDS}.items():
        assert f'`{name}` ({spec.default:g}' in table, name
