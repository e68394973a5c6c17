"""YAML text in the layout rosbag2 (yaml-cpp) writes it, for metadata.yaml and QoS profiles.

rosbag2 writes block-style YAML with keys in insertion order, sequences indented
under their key and null as ``~``; :func:`dump_yaml` produces that layout with
PyYAML's safe dumper, so that the texts this package writes look like rosbag2's.
"""

from typing import Any

import yaml


class _Dumper(yaml.SafeDumper):
    """PyYAML dumper that indents sequences and writes null as ``~``, like yaml-cpp."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        return super().increase_indent(flow, False)


_Dumper.add_representer(type(None),
                        lambda dumper, _: dumper.represent_scalar('tag:yaml.org,2002:null', '~'))


def dump_yaml(data: Any) -> str:
    """YAML text in rosbag2's layout (block style, insertion order, indented lists).

    Args:
        data: plain data (dicts, lists, str, int, float, bool, None).

    Returns:
        The YAML text, ending in a newline.
    """
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1 << 16)
