"""What every file of a split bag repeats: schemas, channels (topics), metadata, attachments.

A reader that opens one ``.mcap`` file of a split bag needs the schemas and
channels of its messages and should find the metadata records and attachments of
the recording: :class:`BagContent` keeps what was registered so far (each topic
as a :class:`Topic`, with its message count for metadata.yaml), writes each new
item into the current file, and :meth:`BagContent.replay` writes all of it into
the next file with the same schema and channel ids. Schemas are the ``ros2msg``
texts of :func:`~biped_gait.bag.msgdefs.full_definition`; channels carry
``message_encoding`` ``cdr`` and the channel metadata rosbag2 writes,
``offered_qos_profiles`` (:func:`~biped_gait.bag.qos.qos_profiles_yaml`) and
``topic_type_hash`` (RIHS01, from the rosbags Jazzy typestore).
"""

from typing import Any, Callable, Dict, List, Mapping

from mcap.writer import Writer

from biped_gait.bag.files import BagFile
from biped_gait.bag.msgdefs import full_definition, jazzy_typestore, SCHEMA_ENCODING
from biped_gait.bag.qos import qos_profiles_yaml
from biped_gait.exceptions import BagError

#: Message encoding of every channel (serialised ROS 2 messages).
MESSAGE_ENCODING = 'cdr'

#: A metadata record or attachment: writes itself into an mcap Writer.
Record = Callable[[Writer], Any]


def lookup_type_hash(type_name: str) -> str:
    """RIHS01 hash of a type from the rosbags Jazzy typestore, or '' if it is unknown.

    Args:
        type_name: ``pkg/msg/Name``.
    """
    store = jazzy_typestore()
    if store is None or type_name not in store.fielddefs:
        return ''
    try:
        return store.hash_rihs01(type_name)
    except KeyError:  # a nested type (or a primitive) the typestore does not know
        return ''


def metadata_record(name: str, data: Mapping[str, str]) -> Record:
    """An MCAP metadata record of string keys and values (a copy of ``data``).

    Raises:
        ValueError: a key or value is not a string.
    """
    bad = [k for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)]
    if bad:
        raise ValueError(f'metadata {name}: keys and values must be str ({bad[0]!r})')
    copy = dict(data)
    return lambda mcap: mcap.add_metadata(name=name, data=copy)


def attachment_record(name: str, data: bytes, media_type: str, log_time_ns: int,
                      create_time_ns: int) -> Record:
    """An MCAP attachment (a copy of ``data``); times [ns since the epoch], 0 if unknown."""
    content = bytes(data)
    log_time, create_time = int(log_time_ns), int(create_time_ns)
    return lambda mcap: mcap.add_attachment(create_time=create_time, log_time=log_time,
                                            name=name, media_type=media_type, data=content)


class Topic:
    """One registered topic (an MCAP channel) and its messages written so far.

    Attributes:
        name: topic name.
        type_name: ``pkg/msg/Name``.
        serialization_format: rosbag2's serialisation format (``cdr``).
        offered_qos: offered QoS profiles (rosbag2's version-9 form).
        type_hash: RIHS01 type hash ('' if unknown).
        channel_id: the MCAP channel id (the same in every file).
        count: messages written, all files.
    """

    __slots__ = ('name', 'type_name', 'serialization_format', 'offered_qos', 'type_hash',
                 'channel_id', 'count')

    def __init__(self, name: str, type_name: str, serialization_format: str,
                 offered_qos: List[Dict[str, Any]], type_hash: str) -> None:
        self.name = name
        self.type_name = type_name
        self.serialization_format = serialization_format
        self.offered_qos = offered_qos
        self.type_hash = type_hash
        self.channel_id = 0
        self.count = 0

    def channel_metadata(self) -> Dict[str, str]:
        """The MCAP channel metadata rosbag2 writes for the topic."""
        return {'offered_qos_profiles': qos_profiles_yaml(self.offered_qos),
                'topic_type_hash': self.type_hash}


class BagContent:
    """The schemas, topics, metadata records and attachments registered so far.

    Attributes:
        topics: topic name -> :class:`Topic`, in registration order.
    """

    def __init__(self) -> None:
        self.topics: Dict[str, Topic] = {}
        self._schemas: Dict[str, int] = {}         # type name -> schema id
        self._schema_data: Dict[str, bytes] = {}   # type name -> ros2msg text
        self._records: List[Record] = []

    def add_topic(self, into: BagFile, name: str, type_name: str,
                  offered_qos: List[Dict[str, Any]], serialization_format: str,
                  topic_type_hash: str) -> Topic:
        """Register a new topic in ``into``, with its type's schema on first use.

        Args:
            into: the current file.
            name: topic name (not registered yet).
            type_name: ``pkg/msg/Name``.
            offered_qos: normalised offered QoS profiles.
            serialization_format: rosbag2's serialisation format.
            topic_type_hash: RIHS01 type hash.

        Returns:
            The new topic, with its channel id.

        Raises:
            BagError: the type has no message definition, or an I/O error.
        """
        mcap = into.mcap
        if type_name not in self._schemas:
            data = full_definition(type_name).encode('utf-8')
            self._schemas[type_name] = into.io(lambda: mcap.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=data))
            self._schema_data[type_name] = data
        topic = Topic(name, type_name, serialization_format, offered_qos, topic_type_hash)
        topic.channel_id = into.io(lambda: self._register_channel(mcap, topic))
        self.topics[name] = topic
        return topic

    def add_record(self, into: BagFile, record: Record) -> None:
        """Write a metadata record or attachment into ``into``; later files repeat it.

        Raises:
            BagError: an I/O error.
        """
        into.io(lambda: record(into.mcap))
        self._records.append(record)

    def replay(self, into: BagFile) -> None:
        """Write every schema, channel and record so far into the new file ``into``.

        Raises:
            BagError: an I/O error, or the mcap Writer numbered a schema or channel
                differently than in the first file.
        """
        mcap = into.mcap
        for type_name, data in self._schema_data.items():
            schema_id = into.io(lambda: mcap.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=data))
            if schema_id != self._schemas[type_name]:  # the mcap Writer numbers from 1
                raise BagError(str(into.path), f'schema id {schema_id} of {type_name} is '
                               f'not {self._schemas[type_name]}')
        for topic in self.topics.values():
            channel_id = into.io(lambda: self._register_channel(mcap, topic))
            if channel_id != topic.channel_id:
                raise BagError(str(into.path), f'channel id {channel_id} of {topic.name} is '
                               f'not {topic.channel_id}')
        for record in self._records:
            into.io(lambda: record(mcap))

    def _register_channel(self, mcap: Writer, topic: Topic) -> int:
        return mcap.register_channel(topic=topic.name,
                                     message_encoding=topic.serialization_format,
                                     schema_id=self._schemas[topic.type_name],
                                     metadata=topic.channel_metadata())
