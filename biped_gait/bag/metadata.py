"""metadata.yaml of a bag directory: rosbag2's ``rosbag2_bagfile_information``, version 9.

:func:`bag_information` builds the content from the bag's topics and files (the
whole bag's span and message count, each topic with its offered QoS profiles,
type hash and message count, ``relative_file_paths`` and ``files``, each file
with its own span and count, ``custom_data``); the same content is embedded as
the ``rosbag2`` record of every finished ``.mcap`` file.
:func:`write_metadata_yaml` writes it atomically (a temporary file, fsync, rename,
directory fsync), in rosbag2's YAML layout.
"""

import os
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping

from biped_gait.bag.content import Topic
from biped_gait.bag.files import file_entry, fsync_directory
from biped_gait.bag.rosbag2_yaml import dump_yaml
from biped_gait.exceptions import BagError

#: rosbag2 metadata.yaml format version written by Jazzy.
METADATA_VERSION = 9


def bag_information(topics: Iterable[Topic], files: List[Dict[str, Any]],
                    custom_data: Mapping[str, str]) -> Dict[str, Any]:
    """The ``rosbag2_bagfile_information`` content (version 9).

    The bag's span and message count are those of its files together.

    Args:
        topics: the registered topics, in registration order.
        files: the items of the ``files`` list (:func:`~biped_gait.bag.files.file_entry`),
            every file of the bag in order.
        custom_data: the ``custom_data`` entries (none: ``~``).

    Returns:
        The mapping, in rosbag2's key order.
    """
    message_count = sum(f['message_count'] for f in files)
    spans = [(f['starting_time']['nanoseconds_since_epoch'], f['duration']['nanoseconds'])
             for f in files if f['message_count']]
    whole = file_entry('', message_count, min((s for s, _ in spans), default=None),
                       max((s + d for s, d in spans), default=None))
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': whole['duration'],
        'starting_time': whole['starting_time'],
        'message_count': message_count,
        'topics_with_message_count': [{
            'topic_metadata': {
                'name': t.name,
                'type': t.type_name,
                'serialization_format': t.serialization_format,
                'offered_qos_profiles': [dict(p) for p in t.offered_qos],
                'type_description_hash': t.type_hash,
            },
            'message_count': t.count,
        } for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': files,
        'custom_data': dict(custom_data) or None,
        'ros_distro': 'jazzy',
    }


def write_metadata_yaml(path: Path, info: Mapping[str, Any]) -> None:
    """Write ``{'rosbag2_bagfile_information': info}`` to ``path``, atomically and durably.

    Args:
        path: ``<bag>/metadata.yaml``.
        info: as from :func:`bag_information`.

    Raises:
        BagError: an I/O error (a previous ``path`` is left as it was).
    """
    text = dump_yaml({'rosbag2_bagfile_information': info})
    tmp = path.with_name('.metadata.yaml.tmp')
    try:
        with open(tmp, 'w', encoding='utf-8') as out:
            out.write(text)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
        fsync_directory(path.parent)
    except OSError as err:
        raise BagError(str(path), f'cannot write metadata.yaml: {err.strerror}') from err
