"""QoS profiles as rosbag2 (Jazzy, metadata version 9) stores them, and their YAML text.

A bag records, per topic, the QoS profiles its publishers offered: in
metadata.yaml (``offered_qos_profiles`` of ``topic_metadata``) as a list of
mappings, and in each MCAP channel's metadata as that list's YAML text. Version 9
spells the rmw policies by name (``reliable``, ``keep_last``, ...) and durations as
``{sec, nsec}``; :func:`normalize_qos_profile` accepts those, the version-8 rmw enum
integers, rclpy's policy enums and integer nanoseconds, and returns the version-9
form; :func:`qos_profiles_yaml` is the channel-metadata text.
"""

import enum
from typing import Any, Dict, List, Mapping, Sequence, Tuple, Union

import yaml

from biped_gait.bag.rosbag2_yaml import dump_yaml

#: ``rmw`` "infinite" duration [ns] (what Fast DDS reports for unset deadlines etc.).
INFINITE_DURATION_NS = 2 ** 63 - 1
#: Key order of one offered QoS profile (rosbag2's, following rmw_qos_profile_t).
QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')
#: rmw enum values by index, as rosbag2 (version 9) spells them.
_POLICY_NAMES: Dict[str, Tuple[str, ...]] = {
    'history': ('system_default', 'keep_last', 'keep_all', 'unknown'),
    'reliability': ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available'),
    'durability': ('system_default', 'transient_local', 'volatile', 'unknown',
                   'best_available'),
    'liveliness': ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic',
                   'unknown', 'best_available'),
}
_DURATION_KEYS = ('deadline', 'lifespan', 'liveliness_lease_duration')

QosProfiles = Union[None, str, Sequence[Mapping[str, Any]]]


def qos_profile(*, history: str = 'keep_last', depth: int = 10, reliability: str = 'reliable',
                durability: str = 'volatile', deadline_ns: int = 0, lifespan_ns: int = 0,
                liveliness: str = 'system_default', liveliness_lease_duration_ns: int = 0,
                avoid_ros_namespace_conventions: bool = False) -> Dict[str, Any]:
    """One QoS profile as rosbag2 (metadata version 9) stores it.

    The defaults are rosbag2's default profile (``rmw_qos_profile_default``); a
    duration of 0 is "unspecified", :data:`INFINITE_DURATION_NS` is infinite.

    Args:
        history: ``keep_last``, ``keep_all``, ``system_default`` or ``unknown``.
        depth: history depth [messages].
        reliability: ``reliable``, ``best_effort``, ``system_default``, ...
        durability: ``volatile``, ``transient_local``, ``system_default``, ...
        deadline_ns: deadline [ns].
        lifespan_ns: lifespan [ns].
        liveliness: ``automatic``, ``manual_by_topic``, ``system_default``, ...
        liveliness_lease_duration_ns: lease duration [ns].
        avoid_ros_namespace_conventions: the rmw flag of that name.

    Returns:
        ``{'history': ..., 'depth': ..., ...}`` in rosbag2's key order, durations as
        ``{'sec': s, 'nsec': ns}``.
    """
    return normalize_qos_profile({
        'history': history, 'depth': depth, 'reliability': reliability,
        'durability': durability, 'deadline': deadline_ns, 'lifespan': lifespan_ns,
        'liveliness': liveliness, 'liveliness_lease_duration': liveliness_lease_duration_ns,
        'avoid_ros_namespace_conventions': avoid_ros_namespace_conventions})


def _policy_name(key: str, value: Any) -> str:
    names = _POLICY_NAMES[key]
    if isinstance(value, enum.Enum):  # e.g. rclpy.qos.ReliabilityPolicy.RELIABLE
        value = value.name
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise ValueError(f'QoS {key}: {value!r} is neither an rmw enum value nor a name')
    if isinstance(value, int):
        if not 0 <= value < len(names):
            raise ValueError(f'QoS {key}: {value=} outside 0..{len(names) - 1}')
        return names[value]
    name = value.lower()
    if name not in names:
        raise ValueError(f'QoS {key}: {value!r} not one of {", ".join(names)}')
    return name


def _duration(key: str, value: Any) -> Dict[str, int]:
    if isinstance(value, Mapping):
        sec, nsec = int(value['sec']), int(value['nsec'])
    elif isinstance(value, int) and not isinstance(value, bool):
        if value < 0:
            raise ValueError(f'QoS {key}: negative duration {value} ns')
        sec, nsec = divmod(value, 1_000_000_000)
    else:
        raise ValueError(f'QoS {key}: {value!r} is neither nanoseconds nor {{sec, nsec}}')
    return {'sec': sec, 'nsec': nsec}


def normalize_qos_profile(profile: Mapping[str, Any]) -> Dict[str, Any]:
    """One offered QoS profile in rosbag2's version-9 form (names, ``{sec, nsec}``).

    Args:
        profile: any subset of :data:`QOS_KEYS`; policies as rmw enum integers (the
            version 8 form), names (``'reliable'``), or enums with those names;
            durations as ``{'sec', 'nsec'}`` or integer nanoseconds. Missing keys
            take the defaults of :func:`qos_profile`.

    Returns:
        A new dict with every key of :data:`QOS_KEYS`, in that order.

    Raises:
        ValueError: an unknown key or an invalid value.
    """
    unknown = set(profile) - set(QOS_KEYS)
    if unknown:
        raise ValueError(f'QoS profile: unknown keys {", ".join(sorted(unknown))}')
    defaults = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
                'durability': 'volatile', 'deadline': 0, 'lifespan': 0,
                'liveliness': 'system_default', 'liveliness_lease_duration': 0,
                'avoid_ros_namespace_conventions': False}
    merged = {**defaults, **profile}
    result: Dict[str, Any] = {}
    for key in QOS_KEYS:
        value = merged[key]
        if key in _POLICY_NAMES:
            result[key] = _policy_name(key, value)
        elif key in _DURATION_KEYS:
            result[key] = _duration(key, value)
        elif key == 'depth':
            result[key] = int(value)
        else:
            result[key] = bool(value)
    return result


def normalize_qos_profiles(offered: QosProfiles) -> List[Dict[str, Any]]:
    """Offered QoS profiles (a list of dicts, or rosbag2's YAML text) as a list of dicts.

    Raises:
        ValueError: the YAML does not parse to a list of mappings, or a profile is invalid.
    """
    if offered is None:
        return []
    if isinstance(offered, str):
        try:
            loaded = yaml.safe_load(offered) if offered.strip() else []
        except yaml.YAMLError as err:
            raise ValueError(f'offered QoS profiles: not YAML: {err}') from err
        offered = loaded if loaded is not None else []
        if not isinstance(offered, list):
            raise ValueError('offered QoS profiles: the YAML is not a list')
    profiles = []
    for profile in offered:
        if not isinstance(profile, Mapping):
            raise ValueError(f'offered QoS profiles: {profile!r} is not a mapping')
        profiles.append(normalize_qos_profile(profile))
    return profiles


def qos_profiles_yaml(profiles: QosProfiles) -> str:
    """The ``offered_qos_profiles`` channel-metadata text rosbag2 (Jazzy) writes.

    Args:
        profiles: as for :func:`normalize_qos_profiles`.

    Returns:
        A YAML list of profiles (``[]`` for none).
    """
    normalized = normalize_qos_profiles(profiles)
    return dump_yaml(normalized).rstrip('\n') if normalized else '[]'
