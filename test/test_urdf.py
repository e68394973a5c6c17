"""The URDF agrees with the robot model, the joint map and the paper's geometry."""

from dataclasses import replace
from pathlib import Path
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml

from biped_gait.exceptions import RobotModelError
from biped_gait.model.joints import absolute_angles, JOINT_NAMES, joint_positions, SupportLeg
from biped_gait.model.kinematics import points
from biped_gait.model.robot import load_robot, RobotModel, urdf_file
from biped_gait.model.urdf import (DEFAULT_HARDWARE_PLUGIN, generate_urdf, JOINT_LIMITS,
                                   JOINT_VELOCITY, link_frames, main)

REPO = Path(__file__).resolve().parent.parent

# URDF link -> index into the RobotModel arrays (paper links, 0-based).
LINK_INDEX = {'base_link': 2, 'left_thigh': 1, 'right_thigh': 1,
              'left_shank': 0, 'right_shank': 0}


@pytest.fixture(scope='module')
def tree(robot: RobotModel) -> ET.Element:
    """Parse the generated URDF."""
    return ET.fromstring(generate_urdf(robot))


def _floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()])


def _joints(tree: ET.Element) -> dict:
    return {j.get('name'): j for j in tree.findall('joint')}


def test_checked_in_urdf_is_generated(robot: RobotModel) -> None:
    """urdf/<robot>.urdf is exactly what generate_urdf makes from the robot's YAML."""
    assert urdf_file(robot).read_text(encoding='utf-8') == generate_urdf(robot), (
        f'{urdf_file(robot)} is stale: run `python -m biped_gait.model.urdf --robot NAME -o FILE`')


def test_cli_prints_the_urdf(robot: RobotModel, capsys: pytest.CaptureFixture) -> None:
    """``python -m biped_gait.model.urdf`` prints generate_urdf(load_robot())."""
    assert main([]) == 0
    assert capsys.readouterr().out == generate_urdf(load_robot())


def test_cli_writes_a_file(robot: RobotModel, tmp_path: Path) -> None:
    """``--output`` writes the same text to a file."""
    out = tmp_path / 'biped.urdf'
    assert main(['--output', str(out)]) == 0
    assert out.read_text(encoding='utf-8') == generate_urdf(load_robot())


def test_ros2_control_block_matches_the_shipped_controller(tree: ET.Element) -> None:
    """One <ros2_control> system with the joints and interfaces of the shipped JTC.

    The joints, command and state interfaces are those of config/ros2_controllers.yaml;
    the plugin is the default (mock_components).
    """
    systems = tree.findall('ros2_control')
    assert len(systems) == 1 and systems[0].get('type') == 'system'
    assert systems[0].find('hardware/plugin').text == DEFAULT_HARDWARE_PLUGIN
    config = yaml.safe_load((REPO / 'config' / 'ros2_controllers.yaml').read_text())
    jtc = config['joint_trajectory_controller']['ros__parameters']
    joints = systems[0].findall('joint')
    assert [j.get('name') for j in joints] == list(JOINT_NAMES) == jtc['joints']
    for joint in joints:
        assert [c.get('name') for c in joint.findall('command_interface')] == \
            jtc['command_interfaces']
        assert [c.get('name') for c in joint.findall('state_interface')] == \
            jtc['state_interfaces']


def test_ros2_control_command_limits_are_the_joint_limits(tree: ET.Element) -> None:
    """Position commands are bounded by the joint's limits, velocity by JOINT_VELOCITY."""
    for joint in tree.findall('ros2_control/joint'):
        kind = joint.get('name').split('_')[1]
        bounds = {c.get('name'): (float(c.find("param[@name='min']").text),
                                  float(c.find("param[@name='max']").text))
                  for c in joint.findall('command_interface')}
        assert bounds == {'position': JOINT_LIMITS[kind],
                          'velocity': (-JOINT_VELOCITY, JOINT_VELOCITY)}


def test_hardware_plugin_is_a_parameter(robot: RobotModel, tmp_path: Path) -> None:
    """generate_urdf and the CLI name any plugin; an empty name leaves the block out."""
    custom = ET.fromstring(generate_urdf(robot, 'my_robot/Hardware & Co'))
    assert custom.find('ros2_control/hardware/plugin').text == 'my_robot/Hardware & Co'
    assert ET.fromstring(generate_urdf(robot, '')).find('ros2_control') is None
    out = tmp_path / 'real.urdf'
    assert main(['--hardware-plugin', 'real/System', '--output', str(out)]) == 0
    assert ET.parse(out).getroot().find('ros2_control/hardware/plugin').text == 'real/System'


def test_moving_joints_are_the_joint_names(tree: ET.Element) -> None:
    """The non-fixed joints are exactly JOINT_NAMES, all revolute about +y."""
    moving = {name: j for name, j in _joints(tree).items() if j.get('type') != 'fixed'}
    assert set(moving) == set(JOINT_NAMES)
    for joint in moving.values():
        assert joint.get('type') == 'revolute'
        np.testing.assert_array_equal(_floats(joint.find('axis').get('xyz')), [0, 1, 0])


def test_joint_limits(tree: ET.Element) -> None:
    """Hip and ankle limits are +/-1.6 rad, the knee [0, 2.6] rad (knee forward > 0)."""
    for name, joint in _joints(tree).items():
        limit = joint.find('limit')
        kind = name.split('_')[1]
        assert (float(limit.get('lower')), float(limit.get('upper'))) == JOINT_LIMITS[kind]
        assert float(limit.get('effort')) > 0 and float(limit.get('velocity')) > 0
    assert JOINT_LIMITS['knee'] == (0.0, 2.6)


def test_tree_structure(tree: ET.Element, robot: RobotModel) -> None:
    """Each leg is base_link -> thigh -> shank -> foot, hips at y = +/-hip_half_width."""
    joints = _joints(tree)
    for side, y in (('left', robot.hip_half_width), ('right', -robot.hip_half_width)):
        chain = [('hip', 'base_link', 'thigh'), ('knee', 'thigh', 'shank'),
                 ('ankle', 'shank', 'foot')]
        for kind, parent, child in chain:
            joint = joints[f'{side}_{kind}']
            expected_parent = parent if parent == 'base_link' else f'{side}_{parent}'
            assert joint.find('parent').get('link') == expected_parent
            assert joint.find('child').get('link') == f'{side}_{child}'
        np.testing.assert_allclose(_floats(joints[f'{side}_hip'].find('origin').get('xyz')),
                                   [0, y, 0])


def test_lengths_equal_the_robot_model(tree: ET.Element, robot: RobotModel) -> None:
    """Knee and ankle joints sit one thigh / one shank length below their parents."""
    joints = _joints(tree)
    for side in ('left', 'right'):
        knee = _floats(joints[f'{side}_knee'].find('origin').get('xyz'))
        ankle = _floats(joints[f'{side}_ankle'].find('origin').get('xyz'))
        np.testing.assert_allclose(knee, [0, 0, -robot.thigh], atol=1e-12)
        np.testing.assert_allclose(ankle, [0, 0, -robot.shank], atol=1e-12)
    torso_box = _floats(tree.find("link[@name='base_link']/visual/geometry/box").get('size'))
    assert torso_box[2] == pytest.approx(robot.length[2])


def test_inertials_equal_the_robot_model(tree: ET.Element, robot: RobotModel) -> None:
    """Masses, inertias (valid tensors) and CoM offsets are those of config/robot.yaml."""
    links = {link.get('name'): link for link in tree.findall('link')}
    assert set(links) == set(LINK_INDEX) | {'left_foot', 'right_foot'}
    for name, index in LINK_INDEX.items():
        inertial = links[name].find('inertial')
        assert float(inertial.find('mass').get('value')) == pytest.approx(robot.mass[index])
        moments = inertial.find('inertia')
        i = {key: float(moments.get(key)) for key in ('ixx', 'iyy', 'izz', 'ixy', 'ixz', 'iyz')}
        assert i['iyy'] == pytest.approx(robot.inertia[index])
        assert i['ixx'] == i['iyy'] == i['izz']
        assert i['ixy'] == i['ixz'] == i['iyz'] == 0.0
        com = _floats(inertial.find('origin').get('xyz'))
        # Torso CoM measured up from the hip; leg CoMs measured up from the lower joint.
        expected = robot.com[index] if index == 2 else -(robot.length[index] - robot.com[index])
        np.testing.assert_allclose(com, [0, 0, expected], atol=1e-9)
    for foot in ('left_foot', 'right_foot'):
        assert links[foot].find('inertial') is None


def test_total_mass(tree: ET.Element, robot: RobotModel) -> None:
    """One torso, two thighs and two shanks weigh RobotModel.total_mass."""
    total = sum(float(m.get('value')) for m in tree.iter('mass'))
    assert total == pytest.approx(robot.total_mass)


# -- independent check with pinocchio -----------------------------------------


@pytest.fixture(scope='module')
def pin_model(robot: RobotModel):
    """Pinocchio model of the URDF, floating base, ankles locked (massless feet)."""
    pin = pytest.importorskip('pinocchio')
    full = pin.buildModelFromXML(generate_urdf(robot), pin.JointModelFreeFlyer())
    ankles = [full.getJointId(name) for name in ('left_ankle', 'right_ankle')]
    return pin, pin.buildReducedModel(full, ankles, pin.neutral(full))


def _configuration(pin, model, pitch: float, q_joints: np.ndarray) -> np.ndarray:
    """Floating-base configuration: base at the origin pitched by ``pitch`` about +y."""
    q = pin.neutral(model)
    q[3:7] = [0.0, np.sin(pitch / 2), 0.0, np.cos(pitch / 2)]  # quaternion x, y, z, w
    for name, value in zip(JOINT_NAMES, q_joints):
        if name.endswith('ankle'):
            continue
        q[model.joints[model.getJointId(name)].idx_q] = value
    return q


def _e(theta: np.ndarray) -> np.ndarray:
    """Paper unit vectors e(theta) = (sin, cos) as rows (x forward, up)."""
    return np.stack([np.sin(theta), np.cos(theta)], axis=-1)


def test_pinocchio_total_mass(pin_model, robot: RobotModel) -> None:
    """Pinocchio's total mass of the URDF equals RobotModel.total_mass."""
    pin, model = pin_model
    assert pin.computeTotalMass(model) == pytest.approx(robot.total_mass)


def test_pinocchio_feet_at_zero(pin_model, robot: RobotModel) -> None:
    """With all joints at zero each foot is (thigh + shank) below its hip."""
    pin, model = pin_model
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    for side, y in (('left', robot.hip_half_width), ('right', -robot.hip_half_width)):
        foot = data.oMf[model.getFrameId(f'{side}_foot')].translation
        np.testing.assert_allclose(foot, [0, y, -(robot.thigh + robot.shank)], atol=1e-12)


@pytest.mark.parametrize('stance', list(SupportLeg))
def test_pinocchio_matches_paper_geometry(pin_model, robot: RobotModel,
                                          stance: SupportLeg) -> None:
    """Feet and CoM from pinocchio equal the paper's formulas via joints.joint_positions."""
    pin, model = pin_model
    data = model.createData()
    rng = np.random.default_rng(7 + int(stance))
    stance_side, swing_side = ('left', 'right') if stance == SupportLeg.LEFT else ('right', 'left')
    length = robot.length
    for _ in range(20):
        theta = rng.uniform(-0.8, 0.8, size=5)
        q = _configuration(pin, model, theta[2], joint_positions(theta, stance))
        pin.framesForwardKinematics(model, data, q)
        e = _e(theta)
        hip_from_stance_tip = length[0] * e[0] + length[1] * e[1]
        stance_tip = -hip_from_stance_tip
        swing_tip = -(length[3] * e[3] + length[4] * e[4])
        for side, expected in ((stance_side, stance_tip), (swing_side, swing_tip)):
            foot = data.oMf[model.getFrameId(f'{side}_foot')].translation
            np.testing.assert_allclose(foot[[0, 2]], expected, atol=1e-12)
        com = pin.centerOfMass(model, data, q)
        paper_com = robot.mass @ (robot.com_coefficients() @ e) / robot.total_mass
        np.testing.assert_allclose(com[[0, 2]], paper_com - hip_from_stance_tip, atol=1e-12)
        assert com[1] == pytest.approx(0.0, abs=1e-12)


def test_hips_follow_the_robot_model(robot: RobotModel) -> None:
    """The hip joints sit at y = +/-RobotModel.hip_half_width, whatever its value."""
    wider = replace(robot, hip_half_width=robot.hip_half_width + 0.03)
    joints = _joints(ET.fromstring(generate_urdf(wider)))
    for side, y in (('left', wider.hip_half_width), ('right', -wider.hip_half_width)):
        xyz = _floats(joints[f'{side}_hip'].find('origin').get('xyz'))
        np.testing.assert_allclose(xyz, [0.0, y, 0.0], atol=1e-9)


@pytest.mark.parametrize('value', [0.0, -0.05, float('nan')])
def test_bad_hip_half_width_is_named(robot: RobotModel, value: float) -> None:
    """A hip half-width that is not finite and positive is a RobotModelError naming it."""
    with pytest.raises(RobotModelError, match='hip_half_width'):
        replace(robot, hip_half_width=value)


def test_link_frames_put_the_feet_where_kinematics_does(robot: RobotModel) -> None:
    """Composing link_frames (the /tf tree) gives the feet of kinematics.points."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        hip, pitch, q = rng.normal(size=2), float(rng.normal(0, 0.3)), rng.normal(0, 0.5, 6)
        pose = {}
        for parent, child, xyz, angle in link_frames(robot, 'odom', hip, pitch, q):
            base, base_angle = pose.get(parent, (np.zeros(2), 0.0))
            c, s = np.cos(base_angle), np.sin(base_angle)
            x, z = xyz[0], xyz[2]           # rotation about +y: x' = c x + s z, z' = -s x + c z
            pose[child] = (base + [c * x + s * z, -s * x + c * z], base_angle + angle)
        theta = absolute_angles(q, pitch, SupportLeg.LEFT)
        feet = points(theta, robot, hip, anchor='hip')
        np.testing.assert_allclose(pose['left_foot'][0], feet['stance_tip'], atol=1e-12)
        np.testing.assert_allclose(pose['right_foot'][0], feet['swing_tip'], atol=1e-12)
