"""Complete ``ros2msg`` message definitions, in the form rosbag2 (Jazzy) writes into MCAP.

A bag reader that has no ROS installation (Foxglove, ``mcap_ros2``, ``rosbags``)
decodes CDR messages from the schema stored with each MCAP channel. rosbag2's
``LocalMessageDefinitionSource`` (rosbag2_cpp, Jazzy) builds that schema text as
follows, and :func:`full_definition` does the same:

* the top-level ``.msg`` file, verbatim (comments and blank lines included);
* then, depth first, every type it uses that is not a primitive, each once: a
  line of 80 ``=``, a line ``MSG: <name>``, and that type's ``.msg`` text, with
  the type's own dependencies following it. Each block is preceded by a newline,
  so a ``.msg`` file ending in a newline leaves one empty line before the
  separator;
* the dependencies of one file are the field types at the start of a line
  (``pkg/Type`` as written, or ``Type`` qualified with the file's own package as
  ``pkg/Type``), taken in sorted order; ``<name>`` is that string, e.g.
  ``MSG: std_msgs/Header`` (no ``/msg/`` when the ``.msg`` file omits it).

``.msg`` files are looked up as ``<prefix>/share/<pkg>/msg/<Name>.msg`` for each
prefix of ``AMENT_PREFIX_PATH`` and then ``sys.prefix`` (a venv with the ROS
wheels). A type that is not installed there, such as ``tf2_msgs/msg/TFMessage``
(no wheel exists), comes from the ``rosbags`` Jazzy typestore instead; those
texts carry no comments. One deliberate difference from rosbag2: ``wstring`` is
treated as a primitive (rosbag2 would look for a ``<pkg>/wstring`` file, fail and
fall back to an IDL schema).
"""

import functools
import os
from pathlib import Path
import re
import sys
from typing import Any, Dict, List, Optional, Set, Tuple

from biped_gait.exceptions import BagError

#: Schema encoding of the texts :func:`full_definition` returns (MCAP well-known name).
SCHEMA_ENCODING = 'ros2msg'
#: The separator line between the blocks of a complete definition (no newline).
SEPARATOR = '=' * 80
#: Types rosbag2 does not look up as dependencies (plus ``wstring``, see the module doc).
PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})
#: rosbag2's dependency pattern: a field type at the start of a line, with optional array
#: brackets, followed by white space.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$')
#: rosbag2's limit on nesting depth.
_MAX_DEPTH = 50


def split_type_name(type_name: str) -> Tuple[str, str, str]:
    """Split ``pkg/msg/Name`` (or ``pkg/Name``) into ``(pkg, 'msg', Name)``.

    Raises:
        BagError: the name is not of that form (``path`` is the name).
    """
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise BagError(type_name, 'not a message type name of the form pkg/msg/Name')
    package, namespace, name = match.groups()
    return package, namespace or 'msg', name


def search_prefixes() -> List[Path]:
    """Install prefixes searched for ``share/<pkg>/msg``: AMENT_PREFIX_PATH, then sys.prefix."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    unique: List[Path] = []
    for prefix in prefixes:
        path = Path(prefix)
        if path not in unique:
            unique.append(path)
    return unique


def message_text(type_name: str) -> str:
    """The ``.msg`` text of one type (no dependencies), as rosbag2 would read it.

    Args:
        type_name: ``pkg/msg/Name`` or ``pkg/Name``.

    Returns:
        The installed ``.msg`` file's text, or the ``rosbags`` typestore's text.

    Raises:
        BagError: neither source knows the type.
    """
    package, namespace, name = split_type_name(type_name)
    return _message_text(package, namespace, name, tuple(search_prefixes()))


@functools.lru_cache(maxsize=None)
def _message_text(package: str, namespace: str, name: str, prefixes: Tuple[Path, ...]) -> str:
    for prefix in prefixes:
        path = prefix / 'share' / package / namespace / f'{name}.msg'
        if path.is_file():
            return path.read_text(encoding='utf-8')
    text = _typestore_text(f'{package}/{namespace}/{name}')
    if text is None:
        wanted = prefixes[0] / 'share' / package / namespace / f'{name}.msg'
        raise BagError(str(wanted), f'no definition of {package}/{namespace}/{name}: not in '
                       f'share/{package}/{namespace} of {", ".join(map(str, prefixes))} '
                       'nor in the rosbags ROS 2 Jazzy typestore')
    return text


def _typestore_text(type_name: str) -> Optional[str]:
    """The first block of the rosbags-generated definition, or None if rosbags lacks it."""
    typestore = jazzy_typestore()
    if typestore is None or type_name not in typestore.fielddefs:
        return None
    text, _ = typestore.generate_msgdef(type_name, ros_version=2)
    return text.split(f'{SEPARATOR}\n', 1)[0]


@functools.lru_cache(maxsize=1)
def jazzy_typestore() -> Any:
    """The ``rosbags`` ROS 2 Jazzy typestore (created once), or None without rosbags."""
    try:
        from rosbags.typesys import get_typestore, Stores
    except ImportError:
        return None
    return get_typestore(Stores.ROS2_JAZZY)


def dependencies(text: str, package: str) -> List[str]:
    """Non-primitive field types of one ``.msg`` text, sorted, as rosbag2 finds them.

    Args:
        text: the ``.msg`` text.
        package: the package the text belongs to (qualifies unqualified names).

    Returns:
        Names ``pkg/Type`` (or ``pkg/msg/Type`` where the text says so), sorted.
    """
    found: Set[str] = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


def full_definition(type_name: str) -> str:
    """The complete ``ros2msg`` schema text of a type, as rosbag2 (Jazzy) writes it.

    Args:
        type_name: ``pkg/msg/Name`` (or ``pkg/Name``), e.g.
            ``trajectory_msgs/msg/JointTrajectory``.

    Returns:
        The top-level definition followed by every nested type once (see the module doc).

    Raises:
        BagError: the type or one of its nested types has no definition.
    """
    return _full_definition(type_name, tuple(search_prefixes()))


@functools.lru_cache(maxsize=None)
def _full_definition(type_name: str, prefixes: Tuple[Path, ...]) -> str:
    seen: Set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(type_name, f'nesting deeper than {_MAX_DEPTH} levels')
        package, namespace, short = split_type_name(name)
        text = _message_text(package, namespace, short, prefixes)
        parts = [text]
        for dep in dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                parts.append(f'\n{SEPARATOR}\nMSG: {dep}\n')
                parts.append(append(dep, depth - 1))
        return ''.join(parts)

    return append(type_name, _MAX_DEPTH)


def nested_types(type_name: str) -> Dict[str, str]:
    """Every type a complete definition contains, top level first, with its ``.msg`` text.

    Args:
        type_name: ``pkg/msg/Name`` or ``pkg/Name``.

    Returns:
        ``{name: text}`` in the order of :func:`full_definition`; the top level is keyed by
        ``type_name`` as given, the others as they appear after ``MSG:``.
    """
    blocks = full_definition(type_name).split(f'\n{SEPARATOR}\n')
    result = {type_name: blocks[0]}
    for block in blocks[1:]:
        header, _, text = block.partition('\n')
        result[header.removeprefix('MSG: ')] = text
    return result
