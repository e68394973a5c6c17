"""rosbag2-compatible bag writing (MCAP storage) without a ROS run-time dependency.

:class:`BagWriter` writes serialised messages into a rosbag2 directory
(``metadata.yaml`` + ``.mcap`` files, split by size or duration); :func:`bag_files`
lists a bag's files in order; :func:`full_definition` builds the
``ros2msg`` schemas; :func:`encode_tf` serialises ``tf2_msgs/msg/TFMessage``.
"""

from biped_gait.bag.files import Compression
from biped_gait.bag.msgdefs import full_definition
from biped_gait.bag.qos import qos_profile, qos_profiles_yaml
from biped_gait.bag.recovery import bag_files, iter_flushed_messages
from biped_gait.bag.split import DEFAULT_MAX_BAG_DURATION, DEFAULT_MAX_BAG_SIZE
from biped_gait.bag.tf import encode_tf, TF_TYPE
from biped_gait.bag.writer import BagWriter

__all__ = [
    'BagWriter',
    'Compression',
    'DEFAULT_MAX_BAG_DURATION',
    'DEFAULT_MAX_BAG_SIZE',
    'TF_TYPE',
    'bag_files',
    'encode_tf',
    'full_definition',
    'iter_flushed_messages',
    'qos_profile',
    'qos_profiles_yaml',
]
