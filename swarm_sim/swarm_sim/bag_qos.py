"""QoS between live topics and bags: what to record, what to offer when replaying.

rosbag2's rules (rosbag2_storage ``Rosbag2QoS``), written here for rclpy:

- recording (:func:`recording_qos`): subscribe reliable only if every publisher offers
  reliable, else best effort; transient local only if every publisher offers it, else
  volatile. History is ours: keep all, so that a burst is not dropped before the recorder
  takes it (rosbag2 keeps the last 10).
- the bag stores every publisher's offered profile (:func:`offered_from_rclpy`), as
  discovery reports it (history ``unknown``, depth 0 with Fast DDS).
- replaying (:func:`playback_qos`): when all recorded profiles agree on the policies that
  decide compatibility (reliability, durability, deadline, liveliness and its lease), offer
  that profile; otherwise, or with no profile, the default (reliable, volatile). History is
  keep last. A volatile topic gets depth :data:`PLAYBACK_DEPTH` (rosbag2: 10), so that a
  burst of messages recorded within microseconds (wbag of the samples: 6074 messages in
  2 us) is not overwritten in the writer's history before reliable readers acknowledge it;
  a transient-local topic keeps the recorded depth (10 when discovery did not report one),
  because there the depth is what a late joiner receives. Infinite or unset durations stay
  unset.
- overriding (:func:`read_overrides`, :func:`override_qos`): ``ros2 bag play
  --qos-profile-overrides-path``'s YAML, ``{topic: {policy: value}}`` with the policies by
  their short keys (``keep_all``, ``best_effort``, ...), ``depth``, the durations as ``{sec,
  nsec}`` and ``avoid_ros_namespace_conventions``; a policy it leaves out keeps the value
  that replay would have used.
"""

from __future__ import annotations

from copy import copy
from typing import Dict, Mapping, Sequence

from rclpy.duration import Duration
from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSLivelinessPolicy,
                       QoSProfile, QoSReliabilityPolicy)

from swarm_msgs_py.bag import QosProfile
from swarm_msgs_py.bag.qos import DURABILITY, HISTORY, INFINITE, LIVELINESS, RELIABILITY

_INFINITE_NS = 9223372036854775807
#: History depth of replayed volatile topics.
PLAYBACK_DEPTH = 1000
#: The policies an override sets by short key (``ros2 topic pub --help`` lists them).
_POLICIES = {'history': QoSHistoryPolicy, 'reliability': QoSReliabilityPolicy,
             'durability': QoSDurabilityPolicy, 'liveliness': QoSLivelinessPolicy}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


def _name(value: object, names: dict) -> str:
    return names.get(int(value), 'unknown')  # type: ignore[call-overload]


def _split(duration: Duration) -> tuple:
    ns = int(duration.nanoseconds)
    if ns >= _INFINITE_NS or ns < 0:
        return INFINITE
    return ns // 10**9, ns % 10**9


def offered_from_rclpy(profile: QoSProfile) -> QosProfile:
    """Convert an rclpy profile (e.g. of a discovered publisher) to the bag's form."""
    return QosProfile(
        history=_name(profile.history, HISTORY),
        depth=int(profile.depth),
        reliability=_name(profile.reliability, RELIABILITY),
        durability=_name(profile.durability, DURABILITY),
        deadline=_split(profile.deadline),
        lifespan=_split(profile.lifespan),
        liveliness=_name(profile.liveliness, LIVELINESS),
        liveliness_lease_duration=_split(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def recording_qos(offered: Sequence[QoSProfile]) -> QoSProfile:
    """Return the subscription profile that connects to all these publishers."""
    reliable = bool(offered) and all(
        p.reliability == QoSReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(
        p.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_ALL,
        reliability=QoSReliabilityPolicy.RELIABLE if reliable
        else QoSReliabilityPolicy.BEST_EFFORT,
        durability=QoSDurabilityPolicy.TRANSIENT_LOCAL if latched
        else QoSDurabilityPolicy.VOLATILE)


def _duration(value: tuple) -> Duration:
    sec, nsec = value
    return Duration(seconds=int(sec), nanoseconds=int(nsec))


def _usable(value: tuple) -> bool:
    return tuple(value) != INFINITE and tuple(value) != (0, 0)


def playback_qos(recorded: Sequence[QosProfile]) -> QoSProfile:
    """Return the profile that a replayed topic is published with."""
    known = [p.depth for p in recorded if p.history == 'keep_last' and p.depth > 0]
    profile = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=PLAYBACK_DEPTH)
    if not recorded:
        return profile
    first = recorded[0]
    keys = ('reliability', 'durability', 'deadline', 'liveliness',
            'liveliness_lease_duration')
    if any(tuple(getattr(p, k) for k in keys) != tuple(getattr(first, k) for k in keys)
           for p in recorded[1:]):
        return profile
    if first.reliability == 'best_effort':
        profile.reliability = QoSReliabilityPolicy.BEST_EFFORT
    if first.durability == 'transient_local':
        profile.durability = QoSDurabilityPolicy.TRANSIENT_LOCAL
        profile.depth = max(known) if known else 10
    if first.liveliness == 'manual_by_topic':
        profile.liveliness = QoSLivelinessPolicy.MANUAL_BY_TOPIC
    for field in ('deadline', 'lifespan', 'liveliness_lease_duration'):
        if _usable(getattr(first, field)):
            setattr(profile, field, _duration(getattr(first, field)))
    return profile


def describe(profile: QoSProfile) -> str:
    """Say a profile in a few words (``reliable transient_local keep_last(10)``)."""
    history = 'keep_all' if profile.history == QoSHistoryPolicy.KEEP_ALL \
        else f'keep_last({profile.depth})'
    return (f'{_name(profile.reliability, RELIABILITY)} '
            f'{_name(profile.durability, DURABILITY)} {history}')


def _policy(topic: str, key: str, value: object) -> object:
    """Convert one override entry to what :class:`QoSProfile` takes; ValueError if bad."""
    where = f'QoS override of {topic}: {key}'
    if key in _POLICIES:
        kind = _POLICIES[key]
        keys = [k for k in kind.short_keys() if k != 'unknown']
        if not isinstance(value, str) or value.lower() not in keys:
            raise ValueError(f'{where} must be one of {", ".join(keys)}, got {value!r}')
        return kind.get_from_short_key(value.lower())
    if key in _DURATIONS:
        if not (isinstance(value, Mapping) and set(value) == {'sec', 'nsec'}
                and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0
                        for v in value.values())):
            raise ValueError(f'{where} must be {{sec: int, nsec: int}} (both >= 0), '
                             f'got {value!r}')
        return _duration((value['sec'], value['nsec']))
    if key == 'depth':
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ValueError(f'{where} must be an integer >= 0, got {value!r}')
        return value
    if key == 'avoid_ros_namespace_conventions':
        if not isinstance(value, bool):
            raise ValueError(f'{where} must be true or false, got {value!r}')
        return value
    known = ', '.join([*_POLICIES, *_DURATIONS, 'depth', 'avoid_ros_namespace_conventions'])
    raise ValueError(f'QoS override of {topic}: unknown key {key!r} (known: {known})')


def read_overrides(document: object) -> Dict[str, Dict[str, object]]:
    """Check a QoS overrides document and convert its values.

    Parameters
    ----------
    document : object
        The loaded YAML: a mapping of topic names (with or without a leading ``/``) to
        mappings of policy names to values, as ``ros2 bag play --qos-profile-overrides-path``
        reads them.

    Returns
    -------
    dict
        Topic name without its leading ``/`` -> {policy: value ready for QoSProfile}.

    Raises
    ------
    ValueError
        Not a mapping of mappings, an unknown policy, a value it cannot take.
    """
    if not isinstance(document, Mapping):
        raise ValueError('QoS overrides must map topic names to policies, got '
                         f'{type(document).__name__}')
    overrides: Dict[str, Dict[str, object]] = {}
    for topic, policies in document.items():
        if not isinstance(topic, str) or not topic.strip('/'):
            raise ValueError(f'QoS overrides: {topic!r} is not a topic name')
        if not isinstance(policies, Mapping):
            raise ValueError(f'QoS override of {topic} must map policies to values, got '
                             f'{policies!r}')
        overrides[topic.lstrip('/')] = {str(key): _policy(topic, str(key), value)
                                        for key, value in policies.items()}
    return overrides


def override_qos(profile: QoSProfile, override: Mapping[str, object]) -> QoSProfile:
    """Return a copy of ``profile`` with the policies of one topic's override set."""
    profile = copy(profile)
    for key, value in override.items():
        setattr(profile, key, value)
    return profile
