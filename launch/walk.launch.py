"""Walk the simulated biped from a ROS 2 workspace: the main job as a launch file.

    ros2 launch biped_gait walk.launch.py steps:=20 params_file:=/path/gait.yaml
    ros2 launch biped_gait walk.launch.py namespace:=left bag_dir:=bags/left   # two bipeds:
    ros2 launch biped_gait walk.launch.py namespace:=right bag_dir:=bags/right  # two shells

Starts ``gait_server`` (gait from ``params_file``, waiting for ``~/start``),
``biped_sim`` (recording to ``bag_dir`` if ``record``, on ``engine``) and
``walk_driver``, which synthesises the gait, walks ``steps`` steps and stops; when the
driver exits, everything shuts down and the bag is finished.

Every node runs in ``namespace`` (empty: none) and publishes relative names, so two
launches in two namespaces do not see each other's stream; ``/clock``, ``/tf``,
``/tf_static``, ``/diagnostics`` and ``/robot_description`` stay global as ROS
conventions have them. ``params_file`` may address the nodes by plain name
(``gait_server:``): its sections are read here and given to the nodes of any namespace
(:func:`biped_gait.ros.launch_support.node_parameters`). ``use_sim_time`` (default
true): every node follows ``/clock``, published by ``biped_sim``.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, OpaqueFunction,
                            RegisterEventHandler)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from biped_gait.ros.launch_support import as_bool, namespace_of, node_parameters


def _arguments(share: Path) -> list:
    """(name, default, description) of every launch argument."""
    return [
        ('namespace', '', 'namespace of every node (empty: none); one per biped'),
        ('use_sim_time', 'true', 'every node follows /clock (published by biped_sim)'),
        ('params_file', str(share / 'config' / 'gait.yaml'),
         'ROS 2 params file: gait_server (gait and node parameters) and biped_sim sections'),
        ('steps', '20', 'steps to walk'),
        ('control_rate', '500', 'stream and simulation rate [Hz]'),
        ('record', 'true', 'biped_sim records the graph into bag_dir'),
        ('bag_dir', 'bags/walk', 'recording directory (a new sibling if it exists)'),
        ('engine', 'paper', "biped_sim's dynamics: 'paper' (Appendix A1-A3) or 'mujoco'"),
    ]


def _nodes(context, *args, **kwargs) -> list:
    """The three nodes, with the launch arguments' values."""
    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    namespace = namespace_of(arg('namespace'))
    params_file = arg('params_file')
    rate = int(arg('control_rate'))
    common = {'use_sim_time': as_bool('use_sim_time', arg('use_sim_time'))}
    server = Node(package='biped_gait', executable='gait_server', name='gait_server',
                  namespace=namespace, output='screen',
                  parameters=[{**node_parameters(params_file, 'gait_server'),
                               'autostart': False, 'control_rate': rate, **common}])
    sim = Node(package='biped_gait', executable='biped_sim', name='biped_sim',
               namespace=namespace, output='screen',
               parameters=[{**node_parameters(params_file, 'biped_sim'),
                            'record': as_bool('record', arg('record')),
                            'bag_dir': arg('bag_dir'), 'engine': arg('engine'),
                            'control_rate': rate,
                            'report_topic': 'gait_server/report', **common}])
    driver = Node(package='biped_gait', executable='walk_driver', name='walk_driver',
                  namespace=namespace, output='screen',
                  parameters=[{'steps': int(arg('steps')), 'params_file': params_file,
                               **common}])
    return [server, sim, driver,
            RegisterEventHandler(OnProcessExit(target_action=driver,
                                               on_exit=[EmitEvent(event=Shutdown())]))]


def generate_launch_description() -> LaunchDescription:
    """Gait server, simulator and walk driver in ``namespace``."""
    share = Path(get_package_share_directory('biped_gait'))
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=description)
         for name, default, description in _arguments(share)]
        + [OpaqueFunction(function=_nodes)])
