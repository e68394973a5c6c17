"""House rules of issue 11 that a reader can count: module size and thin nodes.

Read with :mod:`ast` and line counts (nothing is imported): no module of
``biped_gait/`` over :data:`MAX_MODULE_LINES` lines, and every ``rclpy`` node class
(a class deriving from ``Node``) has an ``__init__`` of at most
:data:`MAX_NODE_INIT_LINES` lines: a node wires parameters, publishers and callbacks
to library objects, it does not hold the logic.
"""

import ast
from pathlib import Path
from typing import Dict, List

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / 'biped_gait'
MAX_MODULE_LINES = 500
MAX_NODE_INIT_LINES = 40
MODULES = sorted(PACKAGE.rglob('*.py'))


def _name(path: Path) -> str:
    return str(path.relative_to(PACKAGE.parent))


@pytest.mark.parametrize('path', MODULES, ids=_name)
def test_module_is_at_most_500_lines(path):
    """No module of the package is longer than MAX_MODULE_LINES lines."""
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_MODULE_LINES, f'{_name(path)}: {lines} lines'


def _node_inits(path: Path) -> Dict[str, int]:
    """Map each Node subclass to the lines of its ``__init__`` (signature to last line)."""
    tree = ast.parse(path.read_text())
    found = {}
    for cls in ast.walk(tree):
        if not isinstance(cls, ast.ClassDef):
            continue
        bases = [b.id if isinstance(b, ast.Name) else getattr(b, 'attr', '') for b in cls.bases]
        if 'Node' not in bases:
            continue
        for item in cls.body:
            if isinstance(item, ast.FunctionDef) and item.name == '__init__':
                found[cls.name] = item.end_lineno - item.lineno + 1
    return found


NODE_FILES: List[Path] = [p for p in MODULES if _node_inits(p)]


def test_the_package_has_node_classes():
    """The scan finds the node classes (else the next test would check nothing)."""
    assert len(NODE_FILES) >= 3


@pytest.mark.parametrize('path', NODE_FILES, ids=_name)
def test_node_init_is_at_most_40_lines(path):
    """Every Node subclass's __init__ is at most MAX_NODE_INIT_LINES lines."""
    long = {name: n for name, n in _node_inits(path).items() if n > MAX_NODE_INIT_LINES}
    assert not long, f'{_name(path)}: {long}'
