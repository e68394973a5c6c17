"""The launch file for workspace users (needs ROS 2 `launch`, not on the package index)."""

from pathlib import Path
import runpy

import pytest

LAUNCH = Path(__file__).resolve().parent.parent / 'launch' / 'walk.launch.py'


def test_launch_file_compiles():
    """The launch file is valid Python wherever it is tested."""
    compile(LAUNCH.read_text(), str(LAUNCH), 'exec')


def test_launch_description_has_the_three_nodes(monkeypatch):
    """generate_launch_description() declares gait_server, biped_sim and walk_driver."""
    pytest.importorskip('launch_ros', reason='launch_ros is not installable from PyPI; '
                        'this runs in a ROS 2 Jazzy workspace')
    import ament_index_python.packages as index
    monkeypatch.setattr(index, 'get_package_share_directory',
                        lambda name: str(LAUNCH.parent.parent))
    module = runpy.run_path(str(LAUNCH))
    description = module['generate_launch_description']()
    from launch_ros.actions import Node
    names = {a.node_executable for a in description.entities if isinstance(a, Node)}
    assert names == {'gait_server', 'biped_sim', 'walk_driver'}
