"""Walk the simulated biped from a ROS 2 workspace: the main job as a launch file.

    ros2 launch biped_gait walk.launch.py steps:=20 params_file:=/path/gait.yaml

Starts ``gait_server`` (gait from ``params_file``, waiting for ``~/start``),
``biped_sim`` (recording to ``bag_dir``) and ``walk_driver``, which synthesises the
gait, walks ``steps`` steps and stops; when the driver exits, everything shuts
down and the bag is finished.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    """Gait server, simulator and walk driver."""
    share = Path(get_package_share_directory('biped_gait'))
    params_file = LaunchConfiguration('params_file')
    rate = LaunchConfiguration('control_rate')
    driver = Node(package='biped_gait', executable='walk_driver', name='walk_driver',
                  output='screen',
                  parameters=[{'steps': LaunchConfiguration('steps'),
                               'params_file': params_file}])
    return LaunchDescription([
        DeclareLaunchArgument('steps', default_value='20', description='steps to walk'),
        DeclareLaunchArgument('params_file', default_value=str(share / 'config' / 'gait.yaml'),
                              description='ROS 2 params file with the gait parameters'),
        DeclareLaunchArgument('control_rate', default_value='500', description='[Hz]'),
        DeclareLaunchArgument('bag_dir', default_value='bags/walk',
                              description='recording directory (a new sibling if it exists)'),
        Node(package='biped_gait', executable='gait_server', name='gait_server',
             output='screen',
             parameters=[params_file, {'autostart': False, 'control_rate': rate}]),
        Node(package='biped_gait', executable='biped_sim', name='biped_sim', output='screen',
             parameters=[{'bag_dir': LaunchConfiguration('bag_dir'), 'control_rate': rate}]),
        driver,
        RegisterEventHandler(OnProcessExit(target_action=driver,
                                           on_exit=[EmitEvent(event=Shutdown())])),
    ])
