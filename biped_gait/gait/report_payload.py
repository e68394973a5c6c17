"""The gait report as flat text key/values and back: the payload of ``gait_server``'s ``~/report``.

A nested mapping (``GaitReport.as_dict()``, with the requested parameters and the
stream switch beside it) travels as the ``KeyValue`` pairs of one
``diagnostic_msgs/DiagnosticStatus``: nesting as dotted keys (``swing.a``), a float
in full precision (``repr``), an integer and a bool as ``str``, a string as itself, a
sequence as its items joined by ``', '``. :func:`encode` refuses what :func:`decode`
could not tell apart (a string that reads as a number, a bool or a list, a sequence
of fewer than two items, a dotted key), so ``decode(encode(x)) == x`` for every
mapping it accepts, sequences coming back as lists; an empty mapping leaves no key.
Plain Python: pairs are ``(key, value)`` tuples or objects with ``key`` and ``value``
attributes (``diagnostic_msgs/KeyValue`` from rclpy or from a bag reader).
"""

from numbers import Integral, Real
import re
from typing import Any, Dict, Iterable, List, Mapping, Tuple

import numpy as np

#: What separates the items of a sequence.
SEPARATOR = ', '
_INTEGER = re.compile(r'-?[0-9]+\Z')


def _scalar(text: str) -> Any:
    """The value a text stands for: bool, int, float, else the text itself."""
    if text in ('True', 'False'):
        return text == 'True'
    if _INTEGER.match(text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        return text


def _text(key: str, value: Any) -> str:
    """The text of one scalar (raises ValueError if it would not read back the same)."""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, Integral):
        return str(int(value))
    if isinstance(value, Real):
        return repr(float(value))
    if isinstance(value, str):
        if SEPARATOR in value or not isinstance(_scalar(value), str):
            raise ValueError(f'report value {key}={value!r}: a string must not contain '
                             f'{SEPARATOR!r} nor read as a number or bool')
        return value
    raise ValueError(f'report value {key}={value!r}: must be a number, bool, string, '
                     'sequence of those or mapping, not ' + type(value).__name__)


def encode(values: Mapping[str, Any], prefix: str = '') -> List[Tuple[str, str]]:
    """Nested mapping -> ``(dotted key, text)`` pairs, depth first in mapping order.

    Args:
        values: str keys (non-empty, without '.') to numbers, bools, strings,
            sequences of at least two of those, or mappings of the same.
        prefix: prepended to every key (``'parameters.'``).

    Raises:
        ValueError: a key or value :func:`decode` could not read back; the message
            names the key.
    """
    out: List[Tuple[str, str]] = []
    for key, value in values.items():
        if not isinstance(key, str) or not key or '.' in key:
            raise ValueError(f'report key {prefix}{key!r}: must be a non-empty string '
                             "without '.'")
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.extend(encode(value, f'{name}.'))
        elif isinstance(value, (list, tuple, np.ndarray)):
            if len(value) < 2:
                raise ValueError(f'report value {name}: a sequence needs at least 2 items '
                                 f'(else it reads as a scalar), has {len(value)}')
            out.append((name, SEPARATOR.join(_text(name, item) for item in value)))
        else:
            out.append((name, _text(name, value)))
    return out


def decode(pairs: Iterable[Any]) -> Dict[str, Any]:
    """``(dotted key, text)`` pairs (tuples or ``KeyValue``) -> the nested mapping.

    Raises:
        ValueError: an empty key part, or a key that is both a value and a mapping.
    """
    out: Dict[str, Any] = {}
    for pair in pairs:
        key, text = pair if isinstance(pair, tuple) else (pair.key, pair.value)
        *path, leaf = key.split('.')
        if not all(path) or not leaf:
            raise ValueError(f'report key {key!r}: an empty part')
        node = out
        for part in path:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ValueError(f'report key {key!r}: {part!r} is a value, not a mapping')
        if isinstance(node.get(leaf), dict):
            raise ValueError(f'report key {key!r}: is a mapping, not a value')
        node[leaf] = ([_scalar(item) for item in text.split(SEPARATOR)]
                      if SEPARATOR in text else _scalar(text))
    return out
