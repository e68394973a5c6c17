"""The import structure of biped_gait: layers, no cycles, no late imports, no ROS in the core.

Every module's imports are read with :mod:`ast` (nothing is imported). The layers,
declared once in :data:`LAYERS` (top-level modules) and :data:`PACKAGE_LAYERS`
(subpackages), follow the rule ``model`` <- ``gait`` <- ``sim`` <-
``analysis``, ``bag`` standalone, ``ros`` on top, over a ``base`` that all may use
(the exception tree, resource paths, the read-only array helper, thread names): a
module may import its own layer and the layers :data:`MAY_IMPORT` lists, nothing
above. The ROS-free core is every module outside ``biped_gait/ros/``.
"""

import ast
from pathlib import Path
import sys
from typing import Dict, Iterable, List, NamedTuple, Set, Tuple

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / 'biped_gait'

#: Layer of every top-level module (``biped_gait.<name>``).
LAYERS: Dict[str, str] = {
    # base: no knowledge of the robot; every layer (bag included) may import it
    'biped_gait': 'base', 'exceptions': 'base', 'resources': 'base', 'arrays': 'base',
    'thread_names': 'base',
    # ``python -m biped_gait``: the command line of the analysis layer
    '__main__': 'analysis',
}
#: Layer of every module of a subpackage (``biped_gait.<package>.<name>``).
PACKAGE_LAYERS = {
    # model: the robot and its equations (paper Table I, (A1)-(A3), eq (24), ZMP)
    'biped_gait.model': 'model',
    # gait: the synthesis of a gait and its tick schedule
    'biped_gait.gait': 'gait',
    # sim: engines, controller, closed-loop analysis, the simulation loop
    'biped_gait.sim': 'sim',
    # analysis: figures, sweeps, recorded walks, the command line
    'biped_gait.analysis': 'analysis',
    'biped_gait.bag': 'bag',
    'biped_gait.ros': 'ros',
}
#: The layers a layer may import besides its own.
MAY_IMPORT: Dict[str, Set[str]] = {
    'base': set(),
    'model': {'base'},
    'gait': {'base', 'model'},
    'sim': {'base', 'model', 'gait'},
    'analysis': {'base', 'model', 'gait', 'sim'},
    'bag': {'base'},
    'ros': {'base', 'model', 'gait', 'sim', 'analysis', 'bag'},
}

#: Imports of biped_gait modules inside a function that are there for a reason other
#: than a cycle: (importer, imported) -> the reason.
LATE_IMPORTS_ALLOWED = {
    ('biped_gait.ros.demo', 'biped_gait.ros.walk_driver'):
        'walk_driver imports rclpy, which binds the RMW implementation when imported: '
        'only after run() has set RMW_IMPLEMENTATION and ROS_DOMAIN_ID',
}
#: Late imports in files this change may not edit (issue 11, part 1): strict xfail.
LATE_IMPORTS_PENDING: Dict[str, str] = {}


class Import(NamedTuple):
    """One import statement's target module, where it stands, and whether in a function."""

    target: str
    line: int
    in_function: bool


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


MODULES: Dict[str, Path] = {_module_name(p): p for p in sorted(PACKAGE.rglob('*.py'))}


def layer(module: str) -> str:
    """The declared layer of a biped_gait module (KeyError if it has none)."""
    for package, name in PACKAGE_LAYERS.items():
        if module == package or module.startswith(package + '.'):
            return name
    return LAYERS['biped_gait' if module == 'biped_gait' else module.split('.', 1)[1]]


def _resolve(module: str, node: ast.ImportFrom) -> List[str]:
    """The modules an ``import from`` statement of ``module`` loads."""
    if node.level:
        package = module.split('.')
        is_package = MODULES.get(module, Path()).name == '__init__.py'
        base = package[:len(package) - node.level + (1 if is_package else 0)]
        source = '.'.join(base + ([node.module] if node.module else []))
    else:
        source = node.module or ''
    out = []
    for alias in node.names:
        candidate = f'{source}.{alias.name}'
        out.append(candidate if candidate in MODULES else source)
    return out


def imports(module: str) -> List[Import]:
    """Every import of ``module``, module-level and inside functions."""
    tree = ast.parse(MODULES[module].read_text(encoding='utf-8'))
    out: List[Import] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inside = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                       ast.Lambda))
            if isinstance(child, ast.Import):
                out.extend(Import(a.name, child.lineno, inside) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                out.extend(Import(t, child.lineno, inside) for t in _resolve(module, child))
            visit(child, inside)
    visit(tree, False)
    return out


def _internal(module: str) -> List[Import]:
    return [i for i in imports(module) if i.target.split('.')[0] == 'biped_gait']


def find_cycle(graph: Dict[str, Set[str]]) -> List[str]:
    """One import cycle of ``graph`` (node -> the nodes it imports) as a path, or []."""
    state: Dict[str, int] = {}          # 1: on the stack, 2: done
    stack: List[str] = []

    def walk(node: str) -> List[str]:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = walk(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return []
    for node in sorted(graph):
        if node not in state:
            found = walk(node)
            if found:
                return found
    return []


def _is_ros(name: str) -> bool:
    top = name.split('.')[0]
    return (top in ('rclpy', 'rcl_interfaces', 'builtin_interfaces', 'rosidl_runtime_py',
                    'rosgraph_msgs', 'launch', 'launch_ros', 'tf2_ros', 'rosbag2_py')
            or top.endswith(('_msgs', '_srvs', '_interfaces')))


def _params(names: Iterable[str], pending: Dict[str, str]) -> List:
    return [pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=pending[n]))
            if n in pending else n for n in sorted(names)]


CORE = sorted(m for m in MODULES if not m.startswith('biped_gait.ros'))


def test_every_module_has_a_declared_layer() -> None:
    """Each module of biped_gait/ has a layer in LAYERS or PACKAGE_LAYERS."""
    undeclared = []
    for module in MODULES:
        try:
            layer(module)
        except KeyError:
            undeclared.append(module)
    assert not undeclared, f'add these to LAYERS: {undeclared}'


def test_no_import_cycle() -> None:
    """The biped_gait modules import each other without a cycle (function-level included)."""
    graph = {m: {i.target for i in _internal(m) if i.target in MODULES and i.target != m}
             for m in MODULES}
    cycle = find_cycle(graph)
    assert not cycle, 'import cycle: ' + ' -> '.join(cycle)


def test_the_cycle_finder_finds_cycles() -> None:
    """find_cycle reports a cycle through three modules and none in a chain."""
    assert find_cycle({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == ['a', 'b', 'c', 'a']
    assert find_cycle({'a': {'b'}, 'b': {'c'}, 'c': set()}) == []


@pytest.mark.parametrize('module', CORE)
def test_core_module_does_not_import_ros(module: str) -> None:
    """A core module (outside biped_gait/ros/) imports neither rclpy nor a ROS message package."""
    ros = [f'{i.target} (line {i.line})' for i in imports(module) if _is_ros(i.target)]
    assert not ros, f'{module} imports ROS: {ros}'


@pytest.mark.parametrize('module', _params(MODULES, LATE_IMPORTS_PENDING))
def test_no_function_level_import_of_biped_gait(module: str) -> None:
    """biped_gait modules are imported at module level (a late import hides a cycle)."""
    late = [f'{i.target} (line {i.line})' for i in _internal(module)
            if i.in_function and (module, i.target) not in LATE_IMPORTS_ALLOWED]
    assert not late, f'{module} imports inside a function: {late}'


@pytest.mark.parametrize('module', sorted(MODULES))
def test_imports_point_down_the_layers(module: str) -> None:
    """A module imports only its own layer and the layers below it (MAY_IMPORT)."""
    own = layer(module)
    wrong: List[Tuple[str, str]] = []
    for i in _internal(module):
        if i.target not in MODULES:
            continue
        target = layer(i.target)
        if target != own and target not in MAY_IMPORT[own]:
            wrong.append((i.target, target))
    assert not wrong, f'{module} ({own}) imports upwards: {wrong}'


def test_every_subpackage_layer_is_declared_for_imports() -> None:
    """MAY_IMPORT has a row for every layer used, and names only declared layers."""
    used = set(LAYERS.values()) | set(PACKAGE_LAYERS.values())
    assert used == set(MAY_IMPORT)
    assert all(row <= used for row in MAY_IMPORT.values())


if __name__ == '__main__':
    sys.exit(pytest.main([__file__, '-q']))
