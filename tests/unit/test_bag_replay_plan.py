"""What ``replay`` publishes or skips, and the QoS rules of record and replay."""

from __future__ import annotations

from pathlib import Path

import pytest
from rclpy.duration import Duration
from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSLivelinessPolicy,
                       QoSProfile, QoSReliabilityPolicy)

from swarm_msgs_py.bag import BagReader, QosProfile
from swarm_sim.bag_qos import (offered_from_rclpy, override_qos, playback_qos, read_overrides,
                               recording_qos)
from swarm_sim.replay import main as replay_main
from swarm_sim.replay import plan_topics


def test_plan_of_the_service_bag(samples_dir: Path) -> None:
    with BagReader(samples_dir / 'bag_with_topics_and_service_events') as bag:
        plan = plan_topics(bag)
    assert plan['/test_topic1'] is None and plan['/test_topic2'] is None
    for name in ('/test_service1/_service_event', '/test_service2/_service_event'):
        assert 'service event' in plan[name] and 'raw .srv' in plan[name]
    assert 'not installed' in plan['/events/write_split']


def test_plan_of_nav2_and_filter(samples_dir: Path) -> None:
    with BagReader(samples_dir / 'nav2_turtlebot') as bag:
        plan = plan_topics(bag)
        only = plan_topics(bag, ['odom', '/tf'])
    assert {t for t, why in plan.items() if why is None} == {'/odom', '/amcl_pose'}
    assert 'tf2_msgs' in plan['/tf']
    assert set(only) == {'/odom', '/tf'}


def test_legacy_names_are_published(samples_dir: Path) -> None:
    with BagReader(samples_dir / 'test_bag_for_seek') as bag:
        assert plan_topics(bag) == {'topic1': None}


def test_offered_profile_from_rclpy() -> None:
    profile = QoSProfile(depth=3, reliability=QoSReliabilityPolicy.BEST_EFFORT,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
                         lifespan=Duration(seconds=2, nanoseconds=5))
    offered = offered_from_rclpy(profile)
    assert (offered.history, offered.depth, offered.reliability, offered.durability) == (
        'keep_last', 3, 'best_effort', 'transient_local')
    assert offered.lifespan == (2, 5)


def test_recording_qos_connects_to_every_publisher() -> None:
    reliable = QoSProfile(depth=1)
    latched = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    best = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.BEST_EFFORT)
    assert recording_qos([reliable]).reliability == QoSReliabilityPolicy.RELIABLE
    assert recording_qos([reliable, best]).reliability == QoSReliabilityPolicy.BEST_EFFORT
    assert recording_qos([latched]).durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
    assert recording_qos([latched, reliable]).durability == QoSDurabilityPolicy.VOLATILE
    assert recording_qos([reliable]).history == QoSHistoryPolicy.KEEP_ALL


@pytest.mark.parametrize('recorded, reliability, durability', [
    ([], QoSReliabilityPolicy.RELIABLE, QoSDurabilityPolicy.VOLATILE),
    ([QosProfile(reliability='best_effort')], QoSReliabilityPolicy.BEST_EFFORT,
     QoSDurabilityPolicy.VOLATILE),
    ([QosProfile(durability='transient_local')] * 2, QoSReliabilityPolicy.RELIABLE,
     QoSDurabilityPolicy.TRANSIENT_LOCAL),
    ([QosProfile(durability='transient_local'), QosProfile(reliability='best_effort')],
     QoSReliabilityPolicy.RELIABLE, QoSDurabilityPolicy.VOLATILE),
])
def test_playback_qos(recorded: list, reliability: object, durability: object) -> None:
    profile = playback_qos(recorded)
    assert (profile.reliability, profile.durability) == (reliability, durability)
    assert profile.history == QoSHistoryPolicy.KEEP_LAST
    expected_depth = 10 if durability == QoSDurabilityPolicy.TRANSIENT_LOCAL else 1000
    assert profile.depth == expected_depth


def test_playback_keeps_a_finite_lifespan_and_latched_depth() -> None:
    profile = playback_qos([QosProfile(lifespan=(10, 0), depth=50)])
    assert profile.lifespan.nanoseconds == 10 * 10**9 and profile.depth == 1000
    latched = playback_qos([QosProfile(durability='transient_local', depth=1)])
    assert latched.depth == 1
    unknown = playback_qos([QosProfile(durability='transient_local', history='unknown',
                                       depth=0)])
    assert unknown.depth == 10


def test_an_override_sets_its_policies_and_keeps_the_rest() -> None:
    overrides = read_overrides({
        '/c_strings': {'history': 'keep_all', 'reliability': 'best_effort'},
        'odom': {'depth': 7, 'durability': 'TRANSIENT_LOCAL', 'liveliness': 'manual_by_topic',
                 'deadline': {'sec': 1, 'nsec': 500}, 'avoid_ros_namespace_conventions': True},
    })
    assert set(overrides) == {'c_strings', 'odom'}
    latched = playback_qos([QosProfile(durability='transient_local', depth=1)])
    strings = override_qos(latched, overrides['c_strings'])
    assert (strings.history, strings.reliability, strings.durability) == (
        QoSHistoryPolicy.KEEP_ALL, QoSReliabilityPolicy.BEST_EFFORT,
        QoSDurabilityPolicy.TRANSIENT_LOCAL)
    assert latched.history == QoSHistoryPolicy.KEEP_LAST, 'the profile given is not changed'
    odom = override_qos(playback_qos([]), overrides['odom'])
    assert (odom.depth, odom.durability, odom.liveliness) == (
        7, QoSDurabilityPolicy.TRANSIENT_LOCAL, QoSLivelinessPolicy.MANUAL_BY_TOPIC)
    assert odom.deadline.nanoseconds == 10**9 + 500 and odom.avoid_ros_namespace_conventions
    assert override_qos(latched, {}).depth == 1


@pytest.mark.parametrize('document, words', [
    (['/a'], 'must map topic names'),
    ({'/a': 'keep_all'}, 'must map policies'),
    ({'': {'depth': 1}}, 'is not a topic name'),
    ({'/a': {'history': 'keep_some'}}, 'history must be one of system_default, keep_last'),
    ({'/a': {'reliability': 'unknown'}}, 'reliability must be one of'),
    ({'/a': {'depth': -1}}, 'depth must be an integer >= 0'),
    ({'/a': {'depth': True}}, 'depth must be an integer'),
    ({'/a': {'deadline': {'sec': 1}}}, 'deadline must be {sec: int, nsec: int}'),
    ({'/a': {'lifespan': {'sec': 1, 'nsec': -2}}}, 'lifespan must be'),
    ({'/a': {'avoid_ros_namespace_conventions': 'yes'}}, 'must be true or false'),
    ({'/a': {'latency': 3}}, "unknown key 'latency'"),
])
def test_a_bad_override_says_which_topic_and_key(document: object, words: str) -> None:
    with pytest.raises(ValueError, match='QoS override') as err:
        read_overrides(document)
    assert words in str(err.value)


@pytest.mark.parametrize('text, words', [
    (None, 'cannot read QoS overrides'),
    ('/a: [1, 2', 'are not YAML'),
    ('/a: {history: keep_most}', 'QoS override of /a: history must be one of'),
])
def test_replay_refuses_a_bad_overrides_file_before_it_starts(
        tmp_path: Path, samples_dir: Path, capsys: pytest.CaptureFixture, text: object,
        words: str) -> None:
    path = tmp_path / 'qos.yaml'
    if text is not None:
        path.write_text(str(text))
    code = replay_main([str(samples_dir / 'rewriter_b'), '--qos-profile-overrides-path',
                        str(path)])
    err = capsys.readouterr().err.strip()
    assert code == 1 and err.startswith('replay: error: ') and words in err
    assert len(err.splitlines()) == 1
