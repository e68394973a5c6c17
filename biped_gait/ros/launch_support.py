"""Plain-Python helpers of ``launch/walk.launch.py`` (no ``launch`` import: testable anywhere).

A ROS 2 params file addresses a node by its fully qualified name: a section
``gait_server:`` reaches ``/gait_server`` but not ``/left/gait_server``. The launch file
therefore reads the sections itself and hands each node a plain dictionary, so one
params file serves a biped in any namespace.
"""

from pathlib import Path
from typing import Any, Dict, Union

import yaml

#: Launch-argument strings read as true / false (as launch's own conditions do).
_TRUE = ('true', '1', 'yes', 'on')
_FALSE = ('false', '0', 'no', 'off')


def node_parameters(path: Union[str, Path], node: str) -> Dict[str, Any]:
    """The ``ros__parameters`` a params file gives node ``node`` in any namespace.

    Sections are merged in the order the file lists them; those that apply are ``/**``,
    ``node``, ``/node``, ``/**/node`` and ``/<namespace>/node`` (any namespace).

    Args:
        path: a ROS 2 params file (read with the safe YAML loader).
        node: the node's name, without namespace.

    Returns:
        Parameter name -> value (an empty dict if no section applies).

    Raises:
        ValueError: the file does not hold a mapping of node sections.
    """
    with open(path, encoding='utf-8') as stream:
        data = yaml.safe_load(stream) or {}
    if not isinstance(data, dict):
        raise ValueError(f'{path}: a params file must hold a mapping of node sections')
    out: Dict[str, Any] = {}
    for key, section in data.items():
        name = str(key)
        applies = name in ('/**', node) or (
            name.startswith('/') and name.rsplit('/', 1)[-1] == node)
        if applies and isinstance(section, dict) and \
                isinstance(section.get('ros__parameters'), dict):
            out.update(section['ros__parameters'])
    return out


def as_bool(name: str, text: str) -> bool:
    """A launch argument's text as a bool.

    Raises:
        ValueError: neither true nor false, naming the argument.
    """
    value = str(text).strip().lower()
    if value in _TRUE:
        return True
    if value in _FALSE:
        return False
    raise ValueError(f'{name}: must be true or false (value {text!r})')


def namespace_of(text: str) -> str:
    """A launch argument's namespace: '' (none) or ``/a/b`` (absolute, no trailing '/')."""
    parts = [part for part in str(text).strip().split('/') if part]
    return '/' + '/'.join(parts) if parts else ''
