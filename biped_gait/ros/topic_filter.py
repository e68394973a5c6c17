"""Which topics of the graph a recorder records: include and exclude patterns.

A pattern matches a topic by its exact name or as a full regular expression; an
empty include list means every topic except hidden ones (a ``/_...`` part), which
are recorded only when included; exclude wins over include.
"""

import re
from typing import List, Sequence


def compile_patterns(patterns: Sequence[str]) -> List['re.Pattern[str]']:
    """Topic patterns: each matches its exact name or as a full regular expression.

    Args:
        patterns: topic names or regular expressions.

    Returns:
        The compiled patterns.

    Raises:
        ValueError: a pattern is not a valid regular expression.
    """
    compiled = []
    for pattern in patterns:
        try:
            compiled.append(re.compile(f'(?:{pattern})'))
        except re.error as err:
            raise ValueError(f'topic pattern {pattern!r}: {err}') from err
    return compiled


def _matches(name: str, patterns: Sequence['re.Pattern[str]']) -> bool:
    return any(p.pattern == f'(?:{name})' or p.fullmatch(name) for p in patterns)


def is_hidden(name: str) -> bool:
    """Whether a topic name is hidden (one of its parts starts with ``_``)."""
    return any(part.startswith('_') for part in name.split('/'))


class TopicFilter:
    """Include and exclude patterns of topic names.

    Args:
        include: topic names or regular expressions to record; empty = every topic
            that is not hidden.
        exclude: names or regular expressions never recorded (wins over include).

    Raises:
        ValueError: a pattern is not a valid regular expression.
    """

    def __init__(self, include: Sequence[str] = (), exclude: Sequence[str] = ()) -> None:
        self._include = compile_patterns(include)
        self._exclude = compile_patterns(exclude)

    def wanted(self, name: str) -> bool:
        """Whether topic ``name`` passes the patterns."""
        if _matches(name, self._exclude):
            return False
        if self._include:
            return _matches(name, self._include)
        return not is_hidden(name)
