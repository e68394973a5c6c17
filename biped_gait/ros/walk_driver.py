"""walk_driver: synthesise a gait on the gait server, walk N steps, stop.

The client side of the main job, as a node of its own so that a launch file can
run it (``launch/walk.launch.py``) and the demo can drive it in-process: it calls
``/gait_server/synthesize`` with the parameters of a params file, then
``/gait_server/start``, counts the simulator's touchdowns on ``/biped_sim/events``
and calls ``/gait_server/stop`` after ``steps`` of them. A ``fall`` event, a
rejected synthesis or a timeout end the walk with a failure.

Time: ``timeout`` is on the node's clock, which is simulated time with
``use_sim_time`` true (a slow host makes the walk take longer, not time out); the
only wall-clock limit is ``stall_timeout``: simulated time standing still that long
(a simulator that stopped or died) ends the walk.
"""

from dataclasses import dataclass, field
import sys
import time
from typing import Any, Callable, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParametersAtomically
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from biped_gait.gait.parameters import read_parameter_file
from biped_gait.resources import config_path
from biped_gait.ros.param_specs import check_parameters, declare_parameters, NodeParameter

#: name -> declaration (read-only: set at launch).
PARAMETERS: Dict[str, NodeParameter] = {
    'steps': NodeParameter(20, 'touchdowns to walk before ~/stop', limits=(1, 10 ** 6)),
    'params_file': NodeParameter(str(config_path('gait.yaml')),
                                 'gait parameter file (YAML) sent to ~/synthesize'),
    'timeout': NodeParameter(120.0, 'limit of the walk [s] on the node clock (simulated time '
                                    'with use_sim_time)', limits=(1e-3, 1e7)),
    'stall_timeout': NodeParameter(120.0, 'wall time [s] the clock may stand still, and the '
                                          'start-up limit', limits=(1e-3, 1e7)),
}


def parameter_messages(values: Dict[str, object]) -> List[ParameterMsg]:
    """rcl_interfaces/Parameter messages for gait parameter values (numbers or 'auto')."""
    out = []
    for name, value in values.items():
        if isinstance(value, str):
            pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
        out.append(ParameterMsg(name=name, value=pv))
    return out


@dataclass
class WalkOutcome:
    """What happened: steps walked, events seen, and the failure if any."""

    steps: int = 0
    events: List[Dict[str, str]] = field(default_factory=list)
    failure: Optional[str] = None


class WalkDriver(Node):
    """Client of the gait server and listener of the simulator's events."""

    def __init__(self, server: str = 'gait_server', sim: str = 'biped_sim',
                 **kwargs: Any) -> None:
        """Create the service clients and the event subscription (``kwargs``: Node's)."""
        super().__init__('walk_driver', **kwargs)
        self.add_on_set_parameters_callback(lambda ps: check_parameters(PARAMETERS, ps))
        declare_parameters(self, PARAMETERS)
        self._synthesize = self.create_client(SetParametersAtomically, f'{server}/synthesize')
        self._start = self.create_client(Trigger, f'{server}/start')
        self._stop = self.create_client(Trigger, f'{server}/stop')
        self.outcome = WalkOutcome()
        self.create_subscription(DiagnosticArray, f'{sim}/events', self._on_events,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.joint_states = 0
        self.create_subscription(JointState, 'joint_states', self._on_joint_states, 10)
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self)
        self.on_event: Callable[[Dict[str, str]], None] = lambda event: None

    def _on_events(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            event = {kv.key: kv.value for kv in status.values}
            event['message'] = status.message
            self.outcome.events.append(event)
            if event.get('kind') == 'touchdown':
                self.outcome.steps += 1
            elif event.get('kind') == 'fall' and self.outcome.failure is None:
                self.outcome.failure = f'the biped fell: {status.message}'
            self.on_event(event)

    def _on_joint_states(self, msg: JointState) -> None:
        self.joint_states += 1

    def wait_for_simulator(self, timeout: float, settle: float = 1.0,
                           alive: Callable[[], Optional[str]] = lambda: None) -> None:
        """Wait until the simulator publishes /joint_states, then ``settle`` [s] more.

        ``timeout`` [s] is wall time (start-up); ``settle`` is on the node's clock
        (simulated time with ``use_sim_time``). The simulator starts from the
        setpoint it receives first: walking only after it runs keeps its world frame
        the plan's and lets its recorder subscribe to every topic before the first
        step.
        """
        end = time.monotonic() + timeout
        while self.joint_states == 0:
            died = alive()
            if died:
                raise RuntimeError(died)
            if time.monotonic() > end:
                raise TimeoutError(f'no /joint_states from the simulator after {timeout:g} s')
            self.spin_for(0.05)
        self.wait_clock(settle)

    def now(self) -> float:
        """The node's clock [s] (simulated time with ``use_sim_time``)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def wait_clock(self, seconds: float, stall_timeout: Optional[float] = None,
                   until: Callable[[], bool] = lambda: False) -> bool:
        """Spin until the node's clock advanced ``seconds`` [s] or ``until()`` is true.

        Returns:
            ``until()``'s last value.

        Raises:
            TimeoutError: the clock stood still for ``stall_timeout`` [s] of wall time.
        """
        stall = float(self.get_parameter('stall_timeout').value) if stall_timeout is None \
            else stall_timeout
        end = self.now() + seconds
        last, moved = self.now(), time.monotonic()
        while not until() and self.now() < end:
            self.spin_for(0.05)
            now = self.now()
            if now != last:
                last, moved = now, time.monotonic()
            elif time.monotonic() - moved > stall:
                raise TimeoutError(f'the clock stood still at t={now:.3f} s for {stall:g} s '
                                   'of wall time (is the simulator running?)')
        return until()

    def spin_for(self, seconds: float) -> None:
        """Process callbacks for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._executor.spin_once(timeout_sec=min(0.05, max(end - time.monotonic(), 0)))

    def _call(self, client, request, timeout: float):
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f'service {client.srv_name} not available after {timeout:g} s')
        future = client.call_async(request)
        end = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > end:
                raise TimeoutError(f'service {client.srv_name} did not answer in {timeout:g} s')
            self._executor.spin_once(timeout_sec=0.05)
        return future.result()

    def synthesize(self, values: Dict[str, object], timeout: float = 30.0) -> None:
        """Call ~/synthesize; raise RuntimeError with the server's reason if rejected."""
        request = SetParametersAtomically.Request(parameters=parameter_messages(values))
        result = self._call(self._synthesize, request, timeout).result
        if not result.successful:
            raise RuntimeError(f'gait rejected by the gait server: {result.reason}')

    def trigger(self, which: str, timeout: float = 10.0) -> str:
        """Call ~/start or ~/stop; return its message (RuntimeError if unsuccessful)."""
        client = self._start if which == 'start' else self._stop
        response = self._call(client, Trigger.Request(), timeout)
        if not response.success:
            raise RuntimeError(f'{which} failed: {response.message}')
        return response.message

    def walk(self, steps: int, values: Optional[Dict[str, object]], timeout: float,
             alive: Callable[[], Optional[str]] = lambda: None, start: bool = True,
             stop: bool = True, startup_timeout: float = 120.0) -> WalkOutcome:
        """Synthesise, start, wait for ``steps`` touchdowns (or a fall/timeout), stop.

        Args:
            steps: touchdowns to wait for.
            values: gait parameters for ``~/synthesize``, or None to walk the
                server's gait as it is.
            timeout: limit [s] on the node's clock (simulated time with
                ``use_sim_time``) from the start of the walk.
            alive: returns a failure message when a supervised process died.
            start: call ``~/start`` (False: the server walks by itself, e.g.
                ``autostart`` with ``max_steps``).
            stop: call ``~/stop`` after the last touchdown.
            startup_timeout: wall-clock limit [s] for the simulator to come up.
        """
        self.wait_for_simulator(startup_timeout, settle=0.2 if start else 0.0, alive=alive)
        if values:
            self.synthesize(values)
        if start:
            self.trigger('start')
        begin = self.now()

        def done() -> bool:
            died = alive()
            if died and self.outcome.failure is None:
                self.outcome.failure = died
            return self.outcome.steps >= steps or self.outcome.failure is not None
        try:
            if not self.wait_clock(timeout, until=done):
                self.outcome.failure = (f'timeout: {self.outcome.steps} of {steps} steps '
                                        f'after {self.now() - begin:.3f} s of simulated time')
        except TimeoutError as err:
            self.outcome.failure = self.outcome.failure or str(err)
        if stop:
            try:
                self.trigger('stop')
            except (RuntimeError, TimeoutError) as err:
                self.outcome.failure = self.outcome.failure or str(err)
        return self.outcome


def main(args=None) -> int:
    """Run the driver once with its parameters (steps, params_file, timeout)."""
    rclpy.init(args=args)
    try:
        node = WalkDriver()
    except ParameterException as err:
        rclpy.logging.get_logger('walk_driver').fatal(f'cannot start: {err}')
        rclpy.try_shutdown()
        return 1
    code = 0
    try:
        steps = int(node.get_parameter('steps').value)
        values = read_parameter_file(node.get_parameter('params_file').value)
        node.on_event = lambda e: node.get_logger().info(
            f"{e.get('kind')}: {e.get('message', '')}")
        outcome = node.walk(steps, values, float(node.get_parameter('timeout').value),
                            startup_timeout=float(node.get_parameter('stall_timeout').value))
        if outcome.failure:
            node.get_logger().error(outcome.failure)
            code = 1
        else:
            node.get_logger().info(f'walked {outcome.steps} steps')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (RuntimeError, TimeoutError, OSError) as err:
        node.get_logger().error(str(err))
        code = 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
