"""Packaging: package.xml, setup.py and a colcon build agree with the code."""

import ast
import os
from pathlib import Path
import re
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE = 'biped_gait'
EXECUTABLES = ('biped-gait', 'gait_server', 'biped_sim', 'recorder', 'walk_driver',
               'biped-gait-demo')

# Non-ROS imports: module -> (rosdep key in package.xml or None, name on the package index).
THIRD_PARTY = {
    'numpy': ('python3-numpy', 'numpy'),
    'yaml': ('python3-yaml', 'pyyaml'),
    'matplotlib': ('python3-matplotlib', 'matplotlib'),
    'scipy': ('python3-scipy', 'scipy'),
    'mcap': (None, 'mcap'),
    'mcap_ros2': (None, 'mcap-ros2-support'),
    'rosbags': (None, 'rosbags'),
    'mujoco': (None, 'mujoco'),
    'pinocchio': (None, 'pin'),
    'dask': (None, 'dask'),
    'distributed': (None, 'distributed'),
    'numba': (None, 'numba'),
}
# ROS packages that have no wheel, so are missing from the ament index here.
KNOWN_ROS = {'rclpy', 'ament_index_python', 'launch', 'launch_ros', 'rosbag2_py',
             'rosidl_runtime_py', 'tf2_ros', 'tf2_msgs'}


@pytest.fixture(scope='module')
def package():
    """Parse package.xml with catkin_pkg, as colcon does."""
    catkin_package = pytest.importorskip('catkin_pkg.package')
    return catkin_package.parse_package(str(REPO))


@pytest.fixture(scope='module')
def distribution():
    """Run setup.py up to (not including) the build: the setuptools Distribution."""
    import setuptools  # noqa: F401  (installs setuptools' distutils)
    from distutils.core import run_setup
    cwd = os.getcwd()
    os.chdir(REPO)
    try:
        return run_setup(str(REPO / 'setup.py'), script_args=['--name'], stop_after='init')
    finally:
        os.chdir(cwd)


def _imports(path: Path) -> set:
    """Top-level names of the modules imported by a Python file (absolute imports)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
    return names


def _ament_packages() -> set:
    """Package names in the ament resource index of this interpreter and AMENT_PREFIX_PATH."""
    prefixes = [sys.prefix] + os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    names = set()
    for prefix in filter(None, prefixes):
        index = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages'
        if index.is_dir():
            names.update(p.name for p in index.iterdir())
    return names


def _is_ros(name: str, ament: set) -> bool:
    return (name in ament or name in KNOWN_ROS
            or re.search(r'_(msgs|srvs|interfaces)$', name) is not None)


def _code_files(core_only: bool = False) -> list:
    files = sorted((REPO / PACKAGE).rglob('*.py'))
    if core_only:
        return [f for f in files if not f.is_relative_to(REPO / PACKAGE / 'ros')]
    return files + sorted((REPO / 'launch').glob('*.py'))


def _exec_depend_key(name: str, ament: set) -> object:
    """The package.xml key of an imported top-level module (None: not an exec_depend).

    A ROS Python package's module has the package's name (rclpy, launch_ros, *_msgs);
    other modules map to their rosdep key through THIRD_PARTY (numpy -> python3-numpy).
    """
    return name if _is_ros(name, ament) else THIRD_PARTY.get(name, (None, None))[0]


def _requirement_name(requirement: str) -> str:
    return re.split(r'[\s<>=!~;\[]', requirement.strip(), maxsplit=1)[0].lower()


def test_package_xml_is_valid(package) -> None:
    """package.xml is format 3, valid for catkin_pkg, and an ament_python package."""
    package.validate()
    assert package.package_format == 3
    assert package.name == PACKAGE
    assert package.licenses == ['Apache-2.0']
    assert [m.email for m in package.maintainers] == ['biped-gait@example.org']
    assert [e.content for e in package.exports if e.tagname == 'build_type'] == ['ament_python']
    assert (REPO / 'LICENSE').is_file()


def test_name_and_version_agree(package, distribution) -> None:
    """setup.py has the name and version of package.xml."""
    assert distribution.get_name() == package.name
    assert distribution.get_version() == package.version


def test_entry_points(distribution) -> None:
    """setup.py installs the executables as console scripts."""
    scripts = distribution.entry_points['console_scripts']
    assert sorted(s.split('=')[0].strip() for s in scripts) == sorted(EXECUTABLES)


def test_ros_imports_are_exec_depends(package) -> None:
    """Every package biped_gait/ and launch/ import is an exec_depend of package.xml."""
    depends = {d.name for d in package.exec_depends}
    ament = _ament_packages()
    missing = {}
    for path in _code_files():
        for name in _imports(path) - {PACKAGE}:
            key = _exec_depend_key(name, ament)
            if key is not None and key not in depends:
                missing.setdefault(key, []).append(str(path.relative_to(REPO)))
    assert not missing, f'add <exec_depend> to package.xml for: {missing}'


def test_every_exec_depend_is_imported(package) -> None:
    """No stale exec_depend: each one is imported by biped_gait/ or launch/."""
    ament = _ament_packages()
    imported = {_exec_depend_key(name, ament) for path in _code_files()
                for name in _imports(path) - {PACKAGE}}
    stale = {d.name for d in package.exec_depends} - imported
    assert not stale, f'exec_depend without an import: {sorted(stale)}'


def test_third_party_imports_are_requirements(distribution) -> None:
    """Every non-standard, non-ROS module the code imports is a requirement of setup.py."""
    declared = {_requirement_name(r) for r in distribution.install_requires}
    for extra in distribution.extras_require.values():
        declared |= {_requirement_name(r) for r in extra}
    requirements = {_requirement_name(line) for line in
                    (REPO / 'requirements.txt').read_text(encoding='utf-8').splitlines()
                    if line.strip() and not line.startswith(('#', '-'))}
    ament = _ament_packages()
    problems = []
    for path in _code_files():
        for name in _imports(path) - set(sys.stdlib_module_names) - {PACKAGE}:
            if _is_ros(name, ament):
                continue
            pypi = THIRD_PARTY.get(name, (None, None))[1]
            if pypi is None:
                problems.append(f'{path.relative_to(REPO)}: {name} is not in THIRD_PARTY')
            elif pypi not in declared or pypi not in requirements:
                problems.append(f'{path.relative_to(REPO)}: {pypi} missing from setup.py'
                                ' or requirements.txt')
    assert not problems, '\n'.join(problems)


def test_core_does_not_import_ros() -> None:
    """Core modules (biped_gait/ outside ros/) import no ROS package: ROS code is in ros/."""
    ament = _ament_packages()
    offenders = {str(path.relative_to(REPO)): sorted(n for n in _imports(path)
                                                     if _is_ros(n, ament))
                 for path in _code_files(core_only=True)}
    assert not {k: v for k, v in offenders.items() if v}


# -- colcon build --------------------------------------------------------------


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory) -> Path:
    """Run ``colcon build`` of this package into a temporary workspace; its install/."""
    pytest.importorskip('colcon_core', reason='colcon is not installed')
    pytest.importorskip('colcon_ros', reason='colcon-ros is not installed')
    workspace = tmp_path_factory.mktemp('colcon')
    env = {k: v for k, v in os.environ.items() if not k.startswith('COLCON')}
    env['COLCON_HOME'] = str(workspace / 'colcon_home')  # no user configuration
    command = [sys.executable, '-c',
               'import sys; from colcon_core.command import main; sys.exit(main())',
               '--log-base', str(workspace / 'log'),
               'build', '--paths', str(REPO),
               '--build-base', str(workspace / 'build'),
               '--install-base', str(workspace / 'install'),
               '--event-handlers', 'console_direct-']
    result = subprocess.run(command, cwd=workspace, env=env, capture_output=True, text=True,
                            timeout=120, check=False)
    assert result.returncode == 0, f'colcon build failed:\n{result.stdout}\n{result.stderr}'
    return workspace / 'install'


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_colcon_build_installs_executables(colcon_install: Path) -> None:
    """``ros2 run biped_gait <exe>`` finds its scripts under lib/biped_gait, and the index."""
    prefix = colcon_install / PACKAGE
    for executable in EXECUTABLES:
        assert (prefix / 'lib' / PACKAGE / executable).is_file(), executable
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
    assert index.is_file()


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_colcon_build_installs_data(colcon_install: Path) -> None:
    """package.xml, config/*.yaml and the URDF are installed under share/biped_gait."""
    share = colcon_install / PACKAGE / 'share' / PACKAGE
    for name in ('package.xml', 'config/gait.yaml', 'config/robot.yaml',
                 'config/ros2_controllers.yaml', 'urdf/biped.urdf'):
        assert (share / name).is_file(), name


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_colcon_install_finds_its_share_dir(colcon_install: Path, tmp_path: Path) -> None:
    """The installed modules import and find share/biped_gait through AMENT_PREFIX_PATH."""
    prefix = colcon_install / PACKAGE
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    assert (site / PACKAGE / 'model' / 'robot.py').is_file()
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix))
    env.pop('BIPED_GAIT_SHARE', None)
    code = ('import biped_gait.resources as r, biped_gait.model.robot as b; '
            'print(r.__file__); print(r.share_dir()); print(b.load_robot().total_mass)')
    result = subprocess.run([sys.executable, '-c', code], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 0, result.stderr
    module_file, share, _ = result.stdout.splitlines()
    assert Path(module_file).is_relative_to(site)
    venv_share = Path(sys.prefix) / 'share' / PACKAGE
    # The interpreter's own prefix comes first (a `pip install` puts share/ there too).
    expected = venv_share if (venv_share / 'config' / 'gait.yaml').is_file() \
        else prefix / 'share' / PACKAGE
    assert Path(share) == expected
