"""The launch file for workspace users, and the names the nodes use.

``launch`` / ``launch_ros`` are not installable from the package index: what needs them
runs only in a ROS 2 Jazzy workspace (skipped here). The rest is checked from the source
(its launch arguments, the nodes' topic names) and through the launch file's plain-Python
helpers (:mod:`biped_gait.ros.launch_support`).
"""

import ast
from pathlib import Path
import runpy

import pytest

from biped_gait.ros.launch_support import as_bool, namespace_of, node_parameters

REPO = Path(__file__).resolve().parent.parent
LAUNCH = REPO / 'launch' / 'walk.launch.py'
#: The launch arguments issue 10 asks for, plus the ones the launch file had before.
ARGUMENTS = {'namespace', 'use_sim_time', 'params_file', 'record', 'bag_dir', 'engine',
             'steps', 'control_rate'}
#: Names that stay global by ROS convention (every other name is relative).
GLOBAL_NAMES = {'/clock', '/tf', '/tf_static', '/diagnostics', '/robot_description'}


def _launch_arguments() -> dict:
    """Map each launch argument of ``_arguments`` to its default."""
    tree = ast.parse(LAUNCH.read_text(encoding='utf-8'))
    function = next(node for node in ast.walk(tree)
                    if isinstance(node, ast.FunctionDef) and node.name == '_arguments')
    out = {}
    for node in ast.walk(function):
        if isinstance(node, ast.Tuple) and len(node.elts) == 3 and \
                isinstance(node.elts[0], ast.Constant):
            default = node.elts[1]
            out[node.elts[0].value] = default.value if isinstance(default, ast.Constant) \
                else ast.unparse(default)
    return out


def test_launch_file_compiles():
    """The launch file is valid Python wherever it is tested."""
    compile(LAUNCH.read_text(), str(LAUNCH), 'exec')


def test_launch_arguments():
    """namespace, use_sim_time (default true), params_file, record, bag_dir, engine, ..."""
    arguments = _launch_arguments()
    assert set(arguments) == ARGUMENTS
    assert arguments['use_sim_time'] == 'true' and arguments['namespace'] == ''
    assert arguments['record'] == 'true' and arguments['engine'] == 'paper'


def _absolute_names(path: Path) -> list:
    """String-literal absolute names given to create_publisher/subscription/service/client."""
    calls = ('create_publisher', 'create_subscription', 'create_service', 'create_client')
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and \
                node.func.attr in calls and len(node.args) >= 2 and \
                isinstance(node.args[1], ast.Constant) and \
                str(node.args[1].value).startswith('/'):
            out.append(node.args[1].value)
    return out


@pytest.mark.parametrize('module', ['gait_server', 'recorder', 'biped_sim', 'walk_driver',
                                    'graph_recorder', 'sim_publishers', 'diagnostics'])
def test_node_names_are_relative(module):
    """A node's topics and services are relative, except the ROS-global ones."""
    names = set(_absolute_names(REPO / 'biped_gait' / 'ros' / f'{module}.py'))
    assert names <= GLOBAL_NAMES, sorted(names - GLOBAL_NAMES)


def test_node_parameters_reach_a_node_in_any_namespace(tmp_path):
    """Sections by plain name, /name, /ns/name, /**/name and /** apply, in file order."""
    path = tmp_path / 'params.yaml'
    path.write_text("""
/**:
  ros__parameters: {use_sim_time: true, a: 0}
gait_server:
  ros__parameters: {a: 1, b: 1}
/left/gait_server:
  ros__parameters: {b: 2}
/**/gait_server:
  ros__parameters: {c: 3}
biped_sim:
  ros__parameters: {a: 9, d: 9}
/left/gait_server_2:
  ros__parameters: {e: 9}
""")
    assert node_parameters(path, 'gait_server') == {'use_sim_time': True, 'a': 1, 'b': 2,
                                                    'c': 3}
    assert node_parameters(path, 'biped_sim') == {'use_sim_time': True, 'a': 9, 'd': 9}
    assert node_parameters(path, 'walk_driver') == {'use_sim_time': True, 'a': 0}


def test_node_parameters_of_the_shipped_files():
    """config/gait.yaml gives gait_server its gait; ros2_controllers.yaml its JTC stream."""
    gait = node_parameters(REPO / 'config' / 'gait.yaml', 'gait_server')
    assert gait['step_length'] == 0.72
    jtc = node_parameters(REPO / 'config' / 'ros2_controllers.yaml', 'gait_server')
    assert jtc['stream_fields'] == ['positions', 'velocities']


def test_node_parameters_rejects_a_file_that_is_not_a_mapping(tmp_path):
    """A params file that is a list is an error naming the file."""
    path = tmp_path / 'list.yaml'
    path.write_text('- a\n- b\n')
    with pytest.raises(ValueError, match='list.yaml'):
        node_parameters(path, 'gait_server')


@pytest.mark.parametrize('text, value', [('true', True), ('False', False), ('1', True),
                                         ('off', False)])
def test_as_bool(text, value):
    """Launch-argument booleans read as launch reads them."""
    assert as_bool('record', text) is value


def test_as_bool_rejects_by_name():
    """Anything else names the argument."""
    with pytest.raises(ValueError, match='record'):
        as_bool('record', 'maybe')


@pytest.mark.parametrize('text, value', [('', ''), ('/', ''), ('left', '/left'),
                                         ('/left/', '/left'), ('a//b', '/a/b')])
def test_namespace_of(text, value):
    """A namespace argument becomes '' or an absolute namespace."""
    assert namespace_of(text) == value


def test_launch_description_has_the_three_nodes(monkeypatch):
    """With namespace:=left, the launch makes gait_server, biped_sim and walk_driver."""
    pytest.importorskip('launch_ros', reason='launch_ros is not installable from PyPI; '
                        'this runs in a ROS 2 Jazzy workspace')
    import ament_index_python.packages as index
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch_ros.actions import Node
    monkeypatch.setattr(index, 'get_package_share_directory',
                        lambda name: str(LAUNCH.parent.parent))
    module = runpy.run_path(str(LAUNCH))
    description = module['generate_launch_description']()
    context = LaunchContext()
    context.launch_configurations['namespace'] = 'left'
    nodes = []
    for entity in description.entities:
        if isinstance(entity, DeclareLaunchArgument):
            context.launch_configurations.setdefault(entity.name, entity.default_value[0].text)
        elif isinstance(entity, OpaqueFunction):
            nodes += [e for e in entity.execute(context) or [] if isinstance(e, Node)]
    assert {n.node_executable for n in nodes} == {'gait_server', 'biped_sim', 'walk_driver'}
