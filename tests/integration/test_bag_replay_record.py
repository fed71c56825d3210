"""``replay`` and ``record`` as real processes, each test in its own ROS_DOMAIN_ID.

No fixed sleeps: ``replay --wait-for-subscribers`` starts playing once every topic it plays
is matched, the tests wait on matched counts and on the messages they expect, each wait
bounded.
"""

from __future__ import annotations

import re
import signal
from pathlib import Path
from typing import Callable, Dict, List

import pytest
from mcap.reader import make_reader
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from swarm_msgs_py.bag import message_class

pytestmark = pytest.mark.integration

# sample -> (replay rate, {topic as replayed: type}) for every topic whose type is installed
# here and that is not a service event (tf2_msgs and example_interfaces are not installed).
PUBLISHABLE: Dict[str, tuple] = {
    'talker': (5.0, {'/topic': 'std_msgs/msg/String', '/rosout': 'rcl_interfaces/msg/Log',
                     '/parameter_events': 'rcl_interfaces/msg/ParameterEvent'}),
    'wbag_split': (1.0, {f'/{n * 3}': 'std_msgs/msg/String' for n in 'ABCDEFGH'}),
    'cdr_test': (1.0, {'/test_topic': 'test_msgs/msg/BasicTypes',
                       '/array_topic': 'test_msgs/msg/Arrays'}),
    'bag_with_topics_and_service_events': (1.0, {'/test_topic1': 'test_msgs/msg/Strings',
                                                 '/test_topic2': 'test_msgs/msg/Strings'}),
    # Both topics were recorded transient local, keep_last(1): replayed so (as rosbag2
    # does), a sample not yet acknowledged is overwritten by the next, and at rate 1
    # (c_strings: 50 messages in 0.22 s) a loaded machine's reader lost some (at rate 0.2
    # too, beside five benchmarks). Replayed keep_all (QOS_OVERRIDES) it loses none.
    'rewriter_b': (1.0, {'/a_empty': 'test_msgs/msg/Empty',
                         '/c_strings': 'test_msgs/msg/Strings'}),
    'test_bag_for_seek': (1.0, {'/topic1': 'test_msgs/msg/BasicTypes'}),
    'topics_and_services': (1.0, {'/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
                                  '/rosout': 'rcl_interfaces/msg/Log'}),
    'nav2_turtlebot': (50.0, {'/odom': 'nav_msgs/msg/Odometry',
                              '/amcl_pose': 'geometry_msgs/msg/PoseWithCovarianceStamped'}),
}
# sample -> replay's --qos-profile-overrides-path YAML (topics with and without the /).
QOS_OVERRIDES = {'rewriter_b': 'a_empty: {history: keep_all}\n/c_strings: {history: keep_all}\n'}
# Other nodes (replay itself, the test node) also publish on these: compare the bag's
# messages as a subsequence of what arrives.
SHARED_TOPICS = {'/rosout', '/parameter_events'}
RECEIVE_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_ALL,
                         reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.VOLATILE)


def _bag_payloads(folder: Path) -> Dict[str, List[bytes]]:
    """Payloads per topic (with a leading /) in log-time order, read with plain mcap."""
    out: Dict[str, List[bytes]] = {}
    for path in sorted(folder.glob('*.mcap')):
        with open(path, 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=True):
                topic = channel.topic if channel.topic.startswith('/') else '/' + channel.topic
                out.setdefault(topic, []).append(message.data)
    return out


def _subscribe(node: object, topics: Dict[str, str],
               qos: QoSProfile = RECEIVE_QOS) -> Dict[str, List[bytes]]:
    received: Dict[str, List[bytes]] = {t: [] for t in topics}
    for topic, type_name in topics.items():
        node.create_subscription(message_class(type_name), topic,
                                 lambda data, t=topic: received[t].append(bytes(data)),
                                 qos, raw=True)
    return received


def _canonical(payloads: List[bytes], type_name: str) -> List[str]:
    """Deserialize and take the repr of every field: equal output means equal content.

    Raw bytes do not compare: Fast DDS pads a received payload to a multiple of 4 bytes, and
    CDR alignment padding holds whatever the serializer left there (rclpy's and the original
    recorder's differ), so the same message has several byte forms.
    """
    cls = message_class(type_name)
    return [repr(deserialize_message(p, cls)) for p in payloads]


def _delivered(expected: List[str], got: List[str], shared: bool) -> List[str]:
    if not shared:
        return got
    wanted = set(expected)
    return [g for g in got if g in wanted]


@pytest.mark.parametrize('sample', sorted(PUBLISHABLE))
def test_replay_delivers_every_publishable_message(
        sample: str, samples_dir: Path, ros_node: object, node_processes: Callable,
        wait_until: Callable, executable: Callable, tmp_path: Path) -> None:
    rate, topics = PUBLISHABLE[sample]
    overrides = []
    if sample in QOS_OVERRIDES:
        (tmp_path / 'qos.yaml').write_text(QOS_OVERRIDES[sample])
        overrides = ['--qos-profile-overrides-path', str(tmp_path / 'qos.yaml')]
    payloads = _bag_payloads(samples_dir / sample)
    expected = {t: _canonical(payloads.get(t, []), topics[t]) for t in topics}
    raw = _subscribe(ros_node, topics)
    received: Dict[str, List[str]] = {t: [] for t in topics}

    def canonical_received(topic: str) -> List[str]:
        new = raw[topic][len(received[topic]):]
        received[topic].extend(_canonical(new, topics[topic]))
        return received[topic]

    replay = node_processes([executable('replay'), str(samples_dir / sample), '--rate', str(rate),
                             '--wait-for-subscribers', '30', *overrides], name='replay')

    def complete() -> bool:
        return all(len(_delivered(expected[t], canonical_received(t), t in SHARED_TOPICS))
                   >= len(expected[t]) for t in topics)

    assert wait_until(lambda: complete() or not replay.running(), 90.0, ros_node)
    assert wait_until(complete, 15.0, ros_node), replay.stderr()[-3000:]
    assert replay.wait(timeout=30) == 0, replay.stderr()[-3000:]
    for topic in topics:
        got = _delivered(expected[topic], canonical_received(topic), topic in SHARED_TOPICS)
        assert got == expected[topic], f'{sample} {topic}: {len(got)} of {len(expected[topic])}'
    log = replay.stderr()
    if sample in QOS_OVERRIDES:
        for topic in topics:  # recorded without the leading /
            assert re.search(rf'publishing {topic[1:]} \({topics[topic]}, \d+ messages, '
                             r'reliable transient_local keep_all\)', log), log
    assert 'skipping' not in log or sample in ('bag_with_topics_and_service_events',
                                               'topics_and_services', 'nav2_turtlebot')


def test_replay_says_what_it_skips(samples_dir: Path, ros_node: object,
                                   node_processes: Callable, executable: Callable) -> None:
    replay = node_processes([executable('replay'), str(samples_dir / 'nav2_turtlebot'),
                             '--topics', '/tf_static', '/amcl_pose', '--start-offset', '96'],
                            name='replay')
    assert replay.wait(timeout=60) == 0, replay.stderr()
    log = replay.stderr()
    assert 'skipping /tf_static (tf2_msgs/msg/TFMessage, 1 messages)' in log
    assert 'tf2_msgs/msg/TFMessage is not installed' in log
    assert 'publishing /amcl_pose' in log and '/odom' not in log


def test_replay_while_record_all_yields_the_sample(
        samples_dir: Path, tmp_path: Path, node_processes: Callable,
        executable: Callable) -> None:
    out = tmp_path / 'recorded'
    record = node_processes([executable('record'), '-o', str(out), '--all'], name='record')
    replay = node_processes([executable('replay'), str(samples_dir / 'talker'), '--rate', '5',
                             '--wait-for-subscribers', '30'], name='replay')
    assert replay.wait(timeout=90) == 0, replay.stderr()[-3000:]
    assert record.stop(timeout=15.0, sig=signal.SIGINT) == 0, record.stderr()[-3000:]
    expected = _canonical(_bag_payloads(samples_dir / 'talker')['/topic'], 'std_msgs/msg/String')
    with Reader(out) as reader:
        conns = [c for c in reader.connections if c.topic == '/topic']
        assert [c.msgtype for c in conns] == ['std_msgs/msg/String']
        assert conns[0].msgcount == 10
        got = _canonical([bytes(raw) for _, _, raw in reader.messages(connections=conns)],
                         'std_msgs/msg/String')
        assert conns[0].ext.offered_qos_profiles[0].reliability.name == 'RELIABLE'
    assert got == expected
    with AnyReader([out]) as reader:
        conns = [c for c in reader.connections if c.topic == '/topic']
        texts = [reader.deserialize(raw, c.msgtype).data for c, _, raw in
                 reader.messages(connections=conns)]
    assert texts == [f'Hello, world! {i}' for i in range(10)]


def test_record_topics_matches_qos_and_finalizes_on_sigterm(
        tmp_path: Path, ros_node: object, node_processes: Callable, wait_until: Callable,
        executable: Callable) -> None:
    out = tmp_path / 'chatter_bag'
    latched = QoSProfile(depth=5, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    publisher = ros_node.create_publisher(String, '/chatter', latched)
    ros_node.create_publisher(String, '/ignored', 10)
    record = node_processes([executable('record'), '-o', str(out), 'chatter'], name='record')
    assert wait_until(lambda: publisher.get_subscription_count() >= 1, 30.0, ros_node), \
        record.stderr()
    for i in range(5):
        publisher.publish(String(data=f'msg {i}'))
    from rclpy.duration import Duration
    assert publisher.wait_for_all_acked(Duration(seconds=10))
    assert record.stop(timeout=15.0, sig=signal.SIGTERM) == 0, record.stderr()
    with Reader(out) as reader:
        assert [c.topic for c in reader.connections] == ['/chatter']
        (conn,) = reader.connections
        assert conn.msgcount == 5
        assert conn.ext.offered_qos_profiles[0].durability.name == 'TRANSIENT_LOCAL'
        assert conn.digest.startswith('RIHS01_')
    with AnyReader([out]) as reader:
        texts = [reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages()]
    assert texts == [f'msg {i}' for i in range(5)]


@pytest.mark.parametrize('argv_tail, fragment', [
    (['does/not/exist'], 'no such bag'),
    (['CORRUPT'], 'truncated'),
])
def test_replay_bad_input_is_one_line(argv_tail: list, fragment: str, tmp_path: Path,
                                      samples_dir: Path, node_processes: Callable,
                                      executable: Callable) -> None:
    if argv_tail == ['CORRUPT']:
        data = (samples_dir / 'cdr_test' / 'cdr_test_0.mcap').read_bytes()
        (tmp_path / 'corrupt.mcap').write_bytes(data[: len(data) // 2])
        argv_tail = [str(tmp_path / 'corrupt.mcap')]
    replay = node_processes([executable('replay')] + argv_tail, name='replay')
    assert replay.wait(timeout=60) == 1
    err = replay.stderr().strip()
    assert len(err.splitlines()) == 1 and 'Traceback' not in err
    assert err.startswith('replay: error: ') and fragment in err


def test_record_bad_input_is_one_line(tmp_path: Path, node_processes: Callable,
                                      executable: Callable) -> None:
    (tmp_path / 'taken').mkdir()
    (tmp_path / 'taken' / 'file').write_text('x')
    record = node_processes([executable('record'), '-o', str(tmp_path / 'taken'), '--all'],
                            name='record')
    assert record.wait(timeout=60) == 1
    err = record.stderr().strip()
    assert len(err.splitlines()) == 1 and 'Traceback' not in err
    assert err.startswith('record: error: ') and 'already exists' in err


def test_replay_start_offset(samples_dir: Path, ros_node: object, node_processes: Callable,
                             wait_until: Callable, executable: Callable) -> None:
    # test_bag_for_seek: int32_value 1..5 at 1.0, 1.1, ..., 1.4 s; +0.25 s starts at 1.25 s.
    received = _subscribe(ros_node, {'/topic1': 'test_msgs/msg/BasicTypes'})
    replay = node_processes([executable('replay'), str(samples_dir / 'test_bag_for_seek'),
                             '--start-offset', '0.25', '--wait-for-subscribers', '30'],
                            name='replay')
    assert replay.wait(timeout=60) == 0, replay.stderr()
    cls = message_class('test_msgs/msg/BasicTypes')
    assert wait_until(lambda: len(received['/topic1']) >= 2, 10.0, ros_node)
    values = [deserialize_message(b, cls).int32_value for b in received['/topic1']]
    assert values == [4, 5]


def test_replay_loop_and_clock(samples_dir: Path, ros_node: object, node_processes: Callable,
                               wait_until: Callable, executable: Callable) -> None:
    # rewriter_b: c_strings has 50 messages over 0..0.222 s; looping repeats them.
    received = _subscribe(ros_node, {'/c_strings': 'test_msgs/msg/Strings'})
    clock = _subscribe(ros_node, {'/clock': 'rosgraph_msgs/msg/Clock'}, QoSProfile(
        depth=100, reliability=QoSReliabilityPolicy.BEST_EFFORT))
    replay = node_processes([executable('replay'), str(samples_dir / 'rewriter_b'), '--loop',
                             '--clock', '200', '--topics', 'c_strings',
                             '--wait-for-subscribers', '30'], name='replay')
    assert wait_until(lambda: len(received['/c_strings']) >= 120, 60.0, ros_node), \
        replay.stderr()
    assert replay.running()
    assert replay.stop(timeout=10.0, sig=signal.SIGINT) == 0
    assert wait_until(lambda: len(clock['/clock']) >= 10, 5.0, ros_node)
    cls = message_class('rosgraph_msgs/msg/Clock')
    times = [deserialize_message(b, cls).clock for b in clock['/clock']]
    assert all(t.sec == 0 and t.nanosec <= 240_000_000 for t in times)
    first_lap = _canonical(received['/c_strings'][:50], 'test_msgs/msg/Strings')
    assert _canonical(received['/c_strings'][50:100], 'test_msgs/msg/Strings') == first_lap


def test_record_duration_ends_by_itself(tmp_path: Path, ros_node: object,
                                        node_processes: Callable, wait_until: Callable,
                                        executable: Callable) -> None:
    publisher = ros_node.create_publisher(String, '/ticks', 10)
    record = node_processes([executable('record'), '-o', str(tmp_path / 'timed'), '/ticks',
                             '--duration', '3'], name='record')
    assert wait_until(lambda: publisher.get_subscription_count() >= 1, 30.0, ros_node)
    publisher.publish(String(data='tick'))
    assert record.wait(timeout=30) == 0, record.stderr()
    with Reader(tmp_path / 'timed') as reader:
        assert [(c.topic, c.msgcount) for c in reader.connections] == [('/ticks', 1)]
