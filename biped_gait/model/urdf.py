"""URDF of the planar five-link biped, from a :class:`~biped_gait.model.robot.RobotModel`.

The checked-in ``urdf/biped.urdf`` is the output of ``python -m biped_gait.model.urdf``
for ``config/robot.yaml``; ``test/test_urdf.py`` keeps the two equal.

Frames (ROS axes: x forward, y left, z up; the paper's step frame has x forward,
y up, so the paper's y is the URDF's z):

* ``base_link``: at the hip point; carries the torso (the torso extends along +z
  from the hip, its CoM at ``z = +com``).
* ``left_thigh`` / ``right_thigh``: at the hips, ``y = +/-hip_half_width`` m from
  ``base_link`` (:attr:`~biped_gait.model.robot.RobotModel.hip_half_width`); the thigh
  extends along -z to the knee at ``z = -l_thigh``.
* ``left_shank`` / ``right_shank``: at the knees; the shank extends along -z to
  the point foot at ``z = -l_shank``.
* ``left_foot`` / ``right_foot``: at the tips (point feet), massless.

The paper's CoM offsets are measured from each link's lower joint (thigh: from
the knee, shank: from the tip), so a leg link's CoM is at ``z = -(length - com)``
in its own frame. Each link's moment of inertia about the sagittal axis is the
paper's value; the other two principal moments are set to the same value so the
inertia tensor is physically valid (they play no part in planar motion).

All six joints are revolute about ``0 1 0`` (+y, left). A positive rotation about
+y turns +z towards +x, so with the torso pitch theta_3 as the base orientation,
a link's absolute angle (paper convention: positive when its upper end is ahead
of its lower end) is the sum of the joint positions above it plus theta_3. Hence
(see :mod:`biped_gait.model.joints`, which implements this map as
:func:`~biped_gait.model.joints.joint_positions`):

==============  ===================  ===================
joint           left leg in stance   right leg in stance
==============  ===================  ===================
``left_hip``    theta_2 - theta_3    theta_4 - theta_3
``left_knee``   theta_1 - theta_2    theta_5 - theta_4
``left_ankle``  -theta_1             -theta_5
``right_hip``   theta_4 - theta_3    theta_2 - theta_3
``right_knee``  theta_5 - theta_4    theta_1 - theta_2
``right_ankle`` -theta_5             -theta_1
==============  ===================  ===================

The ankle position keeps the foot frame level (its z axis vertical). The knee is
positive when bent forward, as :mod:`biped_gait.model.joints` states.

Joint limits, efforts and velocities are not from the paper: they are generous
bounds for visualisation and simulation (hip and ankle within +/-1.6 rad, knee
within [0, 2.6] rad, 200 N m, 30 rad/s).

The ``<ros2_control>`` block describes one system (``hardware_plugin``, by default
``mock_components/GenericSystem``) with a ``position`` and a ``velocity`` command
interface and ``position`` and ``velocity`` state interfaces per joint, what the
JointTrajectoryController of ``config/ros2_controllers.yaml`` claims; command limits
are the joint limits above, every state starts at 0.
"""

import argparse
import sys
from typing import Dict, List, Optional, Sequence, Tuple
from xml.sax.saxutils import escape, quoteattr

from biped_gait.model.robot import load_robot, RobotModel

#: Joint limits [rad] (lower, upper) per joint kind (not from the paper).
JOINT_LIMITS = {'hip': (-1.6, 1.6), 'knee': (0.0, 2.6), 'ankle': (-1.6, 1.6)}

#: Effort [N m] and velocity [rad/s] limits of every joint (not from the paper).
JOINT_EFFORT = 200.0
JOINT_VELOCITY = 30.0

#: Default ros2_control hardware plugin of the ``<ros2_control>`` system.
DEFAULT_HARDWARE_PLUGIN = 'mock_components/GenericSystem'
#: Command and state interfaces of every joint in the ``<ros2_control>`` block.
COMMAND_INTERFACES = ('position', 'velocity')
STATE_INTERFACES = ('position', 'velocity')

_LEG_RADIUS = 0.025       # m, visual only
_FOOT_RADIUS = 0.02       # m, visual only
_TORSO_SIZE = (0.08, 0.16)  # m (x, y), visual only

# Indices into the RobotModel arrays (paper links, 0-based).
_SHANK, _THIGH, _TORSO = 0, 1, 2


def _num(value: float) -> str:
    """Format a number for the URDF: 9 significant digits, no trailing noise."""
    text = f'{float(value):.9g}'
    return '0' if text == '-0' else text


def _xyz(x: float, y: float, z: float) -> str:
    return f'{_num(x)} {_num(y)} {_num(z)}'


def _inertial(mass: float, inertia: float, z: float) -> List[str]:
    i = _num(inertia)
    return [
        '    <inertial>',
        f'      <origin xyz="{_xyz(0, 0, z)}" rpy="0 0 0"/>',
        f'      <mass value="{_num(mass)}"/>',
        f'      <inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/>',
        '    </inertial>',
    ]


def _visual(z: float, geometry: str, material: str) -> List[str]:
    return [
        '    <visual>',
        f'      <origin xyz="{_xyz(0, 0, z)}" rpy="0 0 0"/>',
        f'      <geometry>{geometry}</geometry>',
        f'      <material name="{material}"/>',
        '    </visual>',
    ]


def _link(name: str, body: List[str]) -> List[str]:
    return [f'  <link name="{name}">', *body, '  </link>']


def _joint(name: str, parent: str, child: str, xyz: Tuple[float, float, float],
           limits: Tuple[float, float]) -> List[str]:
    return [
        f'  <joint name="{name}" type="revolute">',
        f'    <parent link="{parent}"/>',
        f'    <child link="{child}"/>',
        f'    <origin xyz="{_xyz(*xyz)}" rpy="0 0 0"/>',
        '    <axis xyz="0 1 0"/>',
        f'    <limit lower="{_num(limits[0])}" upper="{_num(limits[1])}"'
        f' effort="{_num(JOINT_EFFORT)}" velocity="{_num(JOINT_VELOCITY)}"/>',
        '  </joint>',
    ]


Xyz = Tuple[float, float, float]


def joint_origins(robot: RobotModel) -> Dict[str, Tuple[str, str, Xyz]]:
    """(parent link, child link, origin xyz [m] in the parent) of every joint.

    The one description of the URDF's kinematic tree (ROS axes, see the module
    docstring), in :data:`~biped_gait.model.joints.JOINT_NAMES` order: the generator
    writes it, :func:`link_frames` poses it.
    """
    thigh_l, shank_l = float(robot.length[_THIGH]), float(robot.length[_SHANK])
    out = {}
    for side, y in (('left', robot.hip_half_width), ('right', -robot.hip_half_width)):
        out[f'{side}_hip'] = ('base_link', f'{side}_thigh', (0.0, float(y), 0.0))
        out[f'{side}_knee'] = (f'{side}_thigh', f'{side}_shank', (0.0, 0.0, -thigh_l))
        out[f'{side}_ankle'] = (f'{side}_shank', f'{side}_foot', (0.0, 0.0, -shank_l))
    return out


def link_frames(robot: RobotModel, frame: str, hip: Sequence[float], pitch: float,
                positions: Sequence[float]) -> List[Tuple[str, str, Xyz, float]]:
    """The URDF's link frames at a state, as ``/tf`` publishes them.

    Args:
        robot: the robot (its joint origins, :func:`joint_origins`).
        frame: the world frame of ``base_link`` (e.g. 'odom').
        hip: world hip position (x forward, z up) [m] (the paper's (x, y)).
        pitch: torso pitch theta_3 [rad] (rotation of base_link about +y).
        positions: joint positions (6,) [rad], JOINT_NAMES order.

    Returns:
        (parent, child, translation xyz [m], rotation about +y [rad]) per frame:
        ``frame -> base_link`` first, then each joint's child link.
    """
    out = [(frame, 'base_link', (float(hip[0]), 0.0, float(hip[1])), float(pitch))]
    for (parent, child, xyz), q in zip(joint_origins(robot).values(), positions):
        out.append((parent, child, xyz, float(q)))
    return out


def _leg(side: str, robot: RobotModel) -> List[str]:
    """Links and joints of one leg; ``side`` is 'left' (+y) or 'right' (-y)."""
    origins = joint_origins(robot)
    thigh_l, thigh_d = float(robot.length[_THIGH]), float(robot.com[_THIGH])
    shank_l, shank_d = float(robot.length[_SHANK]), float(robot.com[_SHANK])
    color = 'leg_left' if side == 'left' else 'leg_right'
    lines = _joint(f'{side}_hip', *origins[f'{side}_hip'], JOINT_LIMITS['hip'])
    lines += _link(f'{side}_thigh', [
        *_inertial(robot.mass[_THIGH], robot.inertia[_THIGH], -(thigh_l - thigh_d)),
        *_visual(-thigh_l / 2, f'<cylinder radius="{_num(_LEG_RADIUS)}"'
                 f' length="{_num(thigh_l)}"/>', color),
    ])
    lines += _joint(f'{side}_knee', *origins[f'{side}_knee'], JOINT_LIMITS['knee'])
    lines += _link(f'{side}_shank', [
        *_inertial(robot.mass[_SHANK], robot.inertia[_SHANK], -(shank_l - shank_d)),
        *_visual(-shank_l / 2, f'<cylinder radius="{_num(_LEG_RADIUS)}"'
                 f' length="{_num(shank_l)}"/>', color),
    ])
    lines += _joint(f'{side}_ankle', *origins[f'{side}_ankle'], JOINT_LIMITS['ankle'])
    lines += _link(f'{side}_foot', _visual(
        0.0, f'<sphere radius="{_num(_FOOT_RADIUS)}"/>', 'foot'))
    return lines


def _ros2_control(name: str, plugin: str) -> List[str]:
    """The ``<ros2_control>`` system of every joint (see the module docstring)."""
    lines = [f'  <ros2_control name={quoteattr(name)} type="system">',
             '    <hardware>',
             f'      <plugin>{escape(plugin)}</plugin>',
             '    </hardware>']
    for side in ('left', 'right'):
        for kind in ('hip', 'knee', 'ankle'):
            lower, upper = JOINT_LIMITS[kind]
            limits = {'position': (lower, upper),
                      'velocity': (-JOINT_VELOCITY, JOINT_VELOCITY)}
            lines.append(f'    <joint name="{side}_{kind}">')
            for interface in COMMAND_INTERFACES:
                low, high = limits[interface]
                lines += [f'      <command_interface name="{interface}">',
                          f'        <param name="min">{_num(low)}</param>',
                          f'        <param name="max">{_num(high)}</param>',
                          '      </command_interface>']
            for interface in STATE_INTERFACES:     # start at rest, joints at 0
                lines += [f'      <state_interface name="{interface}">',
                          '        <param name="initial_value">0</param>',
                          '      </state_interface>']
            lines.append('    </joint>')
    lines.append('  </ros2_control>')
    return lines


def generate_urdf(robot: RobotModel,
                  hardware_plugin: Optional[str] = DEFAULT_HARDWARE_PLUGIN) -> str:
    """URDF (XML text) of the five-link biped described by ``robot``.

    Args:
        robot: masses [kg], inertias [kg m^2], lengths [m] and CoM offsets [m];
            the stance-side thigh (index 1), shank (index 0) and the torso
            (index 2) are used for both legs.
        hardware_plugin: ros2_control hardware plugin of the ``<ros2_control>``
            system; None or '' leaves the block out.

    Returns:
        The URDF document, ending in a newline. Frames, joints and the
        ``<ros2_control>`` block are described in the module docstring.
    """
    torso_l, torso_d = float(robot.length[_TORSO]), float(robot.com[_TORSO])
    lines = [
        '<?xml version="1.0"?>',
        '<!-- Generated by `python -m biped_gait.model.urdf` from the robot model: '
        'do not edit. -->',
        '<!-- Planar five-link biped (x forward, y left, z up); joints turn about +y. -->',
        f'<robot name={quoteattr(robot.name)}>',
        '  <material name="torso"><color rgba="0.35 0.45 0.75 1"/></material>',
        '  <material name="leg_left"><color rgba="0.85 0.45 0.2 1"/></material>',
        '  <material name="leg_right"><color rgba="0.3 0.7 0.4 1"/></material>',
        '  <material name="foot"><color rgba="0.2 0.2 0.2 1"/></material>',
    ]
    box = _xyz(_TORSO_SIZE[0], _TORSO_SIZE[1], torso_l)
    lines += _link('base_link', [
        *_inertial(robot.mass[_TORSO], robot.inertia[_TORSO], torso_d),
        *_visual(torso_l / 2, f'<box size="{box}"/>', 'torso'),
    ])
    lines += _leg('left', robot)
    lines += _leg('right', robot)
    if hardware_plugin:
        lines += _ros2_control(f'{robot.name}_system', hardware_plugin)
    lines.append('</robot>')
    return '\n'.join(lines) + '\n'


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Write the URDF of a robot to standard output or a file.

    Args:
        argv: command-line arguments (default: ``sys.argv[1:]``).

    Returns:
        The process exit code (0 on success).
    """
    parser = argparse.ArgumentParser(
        prog='python -m biped_gait.model.urdf',
        description='Print the URDF of the five-link biped (e.g. > urdf/biped.urdf).')
    parser.add_argument('--robot', default=None,
                        help='robot name (config/robots/<name>.yaml) or YAML path;'
                        ' default: config/robot.yaml')
    parser.add_argument('--output', '-o', default=None,
                        help='write to this file instead of standard output')
    parser.add_argument('--hardware-plugin', default=DEFAULT_HARDWARE_PLUGIN,
                        help='ros2_control hardware plugin of the <ros2_control> block'
                        f" (default {DEFAULT_HARDWARE_PLUGIN}; '' leaves the block out)")
    args = parser.parse_args(argv)
    text = generate_urdf(load_robot(args.robot), args.hardware_plugin)
    if args.output:
        with open(args.output, 'w', encoding='utf-8') as stream:
            stream.write(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
