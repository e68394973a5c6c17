"""CDR serialisation of ``tf2_msgs/msg/TFMessage`` without the tf2_msgs Python package.

``tf2_msgs`` has no wheel on the package index, so rclpy cannot build a
``TFMessage``; the ``rosbags`` ROS 2 Jazzy typestore serialises it instead (the
bytes are the ones rclpy would publish: little-endian CDR with its 4-byte
encapsulation header). Use them with :meth:`biped_gait.bag.BagWriter.write` on a
topic of type :data:`TF_TYPE`.
"""

from typing import Iterable, Sequence, Tuple

from biped_gait.bag.msgdefs import jazzy_typestore

TF_TYPE = 'tf2_msgs/msg/TFMessage'

#: One transform: (stamp [ns since the epoch], parent frame, child frame,
#: translation (x, y, z) [m] of the child origin in the parent frame,
#: rotation (qx, qy, qz, qw) of the child frame in the parent frame).
Transform = Tuple[int, str, str, Sequence[float], Sequence[float]]


def encode_tf(transforms: Iterable[Transform]) -> bytes:
    """Serialise transforms as one CDR ``tf2_msgs/msg/TFMessage``.

    Args:
        transforms: ``(stamp_ns, parent, child, (x, y, z), (qx, qy, qz, qw))`` tuples;
            ``stamp_ns`` [ns] is split into ``sec``/``nanosec`` of ``header.stamp``,
            ``parent`` is ``header.frame_id``, ``child`` is ``child_frame_id``;
            translation [m].

    Returns:
        The serialised message (CDR, little endian, with encapsulation header).

    Raises:
        ValueError: a translation does not have 3 components or a rotation not 4.
        ImportError: rosbags is not installed.
    """
    store = jazzy_typestore()
    if store is None:
        raise ImportError('encode_tf needs the rosbags package (pip install rosbags)')
    types = store.types
    time_t = types['builtin_interfaces/msg/Time']
    header_t = types['std_msgs/msg/Header']
    stamped_t = types['geometry_msgs/msg/TransformStamped']
    transform_t = types['geometry_msgs/msg/Transform']
    vector_t = types['geometry_msgs/msg/Vector3']
    quaternion_t = types['geometry_msgs/msg/Quaternion']
    items = []
    for stamp_ns, parent, child, translation, rotation in transforms:
        if len(translation) != 3 or len(rotation) != 4:
            raise ValueError(f'transform {parent} -> {child}: {len(translation)=} (need 3), '
                             f'{len(rotation)=} (need 4)')
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        x, y, z = (float(v) for v in translation)
        qx, qy, qz, qw = (float(v) for v in rotation)
        items.append(stamped_t(
            header=header_t(stamp=time_t(sec=sec, nanosec=nanosec), frame_id=parent),
            child_frame_id=child,
            transform=transform_t(translation=vector_t(x=x, y=y, z=z),
                                  rotation=quaternion_t(x=qx, y=qy, z=qz, w=qw))))
    message = types[TF_TYPE](transforms=items)
    return bytes(store.serialize_cdr(message, TF_TYPE))
