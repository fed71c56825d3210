"""``replay``: play a rosbag2 MCAP bag onto live topics, like ``ros2 bag play``.

::

    replay BAG [--rate R] [--loop] [--topics T ...] [--start-offset S] [--clock HZ]
               [--qos-profile-overrides-path FILE] [--wait-for-subscribers SECONDS]

BAG is a bag folder or a bare ``.mcap`` file, ours or one that real rosbag2 wrote. Messages
are published in log-time order with the recorded spacing divided by ``--rate``, as the
serialized bytes from the bag (no decode/encode), on the recorded topic names (a name
without a leading ``/`` is relative to the node's namespace, the root), each with the QoS
that its recorded publishers offered (:func:`swarm_sim.bag_qos.playback_qos`), or as
``--qos-profile-overrides-path FILE`` sets it: ``ros2 bag play``'s YAML, e.g.
``{/c_strings: {history: keep_all}}`` (:func:`swarm_sim.bag_qos.read_overrides`). A topic
recorded reliable, transient local and keep_last(1) is replayed so, as rosbag2 does: a
sample that a reader has not acknowledged yet is overwritten by the next, and a loaded
reader of a fast burst misses some; ``history: keep_all`` there delivers every one.

A topic is published when its type is installed (importable as ``pkg.msg.Type``). It is
skipped, with the reason logged, when the type is unknown here, when it is not CDR, or when
it is a service event topic (``.../_service_event``: ``ros2 bag play`` does not republish
those as topics, and rosbag2 stores their schema as raw ``.srv`` text).

``--clock HZ`` publishes ``/clock`` (rosgraph_msgs/Clock, the bag's time) at HZ during
playback. ``--wait-for-subscribers SECONDS`` (not in ``ros2 bag play``) waits, at most that
long, until every publisher has a matched subscription before the first message: it lets a
test or a recorder that started first connect without any sleep.

Bad input (missing or corrupt bag, an overrides file that cannot be read or names an unknown
policy or value) prints one line on stderr and exits with status 1.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from typing import Callable, Dict, List, Mapping, Optional, Sequence

import rclpy
import yaml
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, QoSReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from swarm_msgs_py.bag import BagError, BagReader, TopicInfo, message_class
from swarm_msgs_py.bag.msgdefs import is_service_event_type

from .bag_qos import describe, override_qos, playback_qos, read_overrides


def plan_topics(reader: BagReader, selected: Optional[Sequence[str]] = None
                ) -> Dict[str, Optional[str]]:
    """Decide, per topic of the bag, whether it can be published and why not.

    Parameters
    ----------
    reader : BagReader
        The open bag.
    selected : sequence of str, optional
        Only these topics (with or without a leading ``/``); the others are left out.

    Returns
    -------
    dict
        Topic name -> None (publish) or the reason it is skipped.
    """
    wanted = None if selected is None else {t.lstrip('/') for t in selected}
    plan: Dict[str, Optional[str]] = {}
    for name, info in reader.topics.items():
        if wanted is not None and name.lstrip('/') not in wanted:
            continue
        plan[name] = _skip_reason(info)
    return plan


def _skip_reason(info: TopicInfo) -> Optional[str]:
    if info.serialization_format != 'cdr':
        return f'serialization format {info.serialization_format!r} is not cdr'
    if is_service_event_type(info.type) or info.name.endswith('/_service_event'):
        raw = ' (its schema is raw .srv text)' if '\n---' in info.schema_text else ''
        return (f'service event topic of type {info.bag_type}{raw}: ros2 bag play does not '
                'republish service events')
    try:
        message_class(info.type)
    except BagError as err:
        return err.problem
    return None


class BagPlayer:
    """Publish the messages of a bag with their recorded timing.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the publishers.
    reader : BagReader
        The open bag.
    rate : float
        Playback speed factor (2 = twice as fast).
    topics : sequence of str, optional
        Only these topics.
    start_offset : float
        Start this many seconds after the bag's first message [s].
    loop : bool
        Play again from the start when the end is reached.
    clock_hz : float
        Publish ``/clock`` at this rate [Hz]; 0 for none.
    qos_overrides : mapping, optional
        Topic name (without a leading ``/``) -> policies to set on its profile
        (:func:`swarm_sim.bag_qos.read_overrides`); a topic not in the bag is warned of.

    Raises
    ------
    ValueError
        A non-positive rate, a negative offset or clock rate.
    """

    def __init__(self, node: Node, reader: BagReader, *, rate: float = 1.0,
                 topics: Optional[Sequence[str]] = None, start_offset: float = 0.0,
                 loop: bool = False, clock_hz: float = 0.0,
                 qos_overrides: Optional[Mapping[str, Mapping[str, object]]] = None) -> None:
        if not rate > 0.0:
            raise ValueError(f'--rate must be > 0, got {rate}')
        if start_offset < 0.0 or clock_hz < 0.0:
            raise ValueError('--start-offset and --clock must be >= 0')
        self.node = node
        self.reader = reader
        self.rate = rate
        self.loop = loop
        self.clock_hz = clock_hz
        self.stop_event = threading.Event()
        self.published = 0
        self.plan = plan_topics(reader, topics)
        self.publishers: Dict[str, Publisher] = {}
        log = node.get_logger()
        overrides = dict(qos_overrides or {})
        for name in sorted(set(overrides) - {n.lstrip('/') for n in reader.topics}):
            log.warning(f'QoS override of /{name}: the bag has no such topic')
        for name, reason in self.plan.items():
            info = reader.topics[name]
            if reason is not None:
                log.warning(f'skipping {name} ({info.bag_type}, {info.message_count} '
                            f'messages): {reason}')
                continue
            qos = override_qos(playback_qos(info.offered_qos_profiles),
                               overrides.get(name.lstrip('/'), {}))
            self.publishers[name] = node.create_publisher(message_class(info.type), name, qos)
            log.info(f'publishing {name} ({info.type}, {info.message_count} messages, '
                     f'{describe(qos)})')
        self._clock_pub: Optional[Publisher] = None
        if clock_hz > 0.0:
            from rosgraph_msgs.msg import Clock
            self._clock_msg = Clock
            self._clock_pub = node.create_publisher(
                Clock, '/clock', QoSProfile(depth=1,
                                            reliability=QoSReliabilityPolicy.BEST_EFFORT))
        start = reader.start_ns or 0
        self.start_ns = start + int(round(start_offset * 1e9))

    def wait_for_subscribers(self, timeout: float) -> bool:
        """Wait until every publisher has a matched subscription, at most ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not self.stop_event.is_set():
            if all(p.get_subscription_count() > 0 for p in self.publishers.values()):
                return True
            if time.monotonic() >= deadline:
                return False
            self.stop_event.wait(0.01)
        return False

    def _publish_clock(self, bag_ns: int) -> None:
        msg = self._clock_msg()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_ns), 10**9)
        self._clock_pub.publish(msg)

    def _wait_until(self, wall_target: float, bag_at: Callable[[float], int]) -> bool:
        """Wait for a wall-clock instant, publishing /clock meanwhile; False if stopped."""
        while True:
            now = time.monotonic()
            if self._clock_pub is not None and now >= self._next_clock:
                self._publish_clock(bag_at(now))
                self._next_clock = now + 1.0 / self.clock_hz
            remaining = wall_target - now
            if remaining <= 0.0:
                return not self.stop_event.is_set()
            if self._clock_pub is not None:
                remaining = min(remaining, max(0.0, self._next_clock - now))
            if self.stop_event.wait(remaining):
                return False

    def play_once(self) -> int:
        """Play the bag (from the start offset) once; return the messages published."""
        names = list(self.publishers)
        if not names:
            return 0
        wall0 = time.monotonic()
        self._next_clock = wall0

        def bag_at(wall: float) -> int:
            return self.start_ns + int((wall - wall0) * self.rate * 1e9)

        count = 0
        for message in self.reader.messages(names, start_ns=self.start_ns):
            target = wall0 + (message.log_time_ns - self.start_ns) / (self.rate * 1e9)
            if not self._wait_until(target, bag_at):
                break
            self.publishers[message.topic].publish(message.data)
            count += 1
        self.published += count
        return count

    def play(self) -> int:
        """Play once, or until stopped with ``--loop``; return all messages published."""
        while not self.stop_event.is_set():
            self.play_once()
            if not self.loop:
                break
        return self.published

    def wait_for_acks(self, timeout: float = 30.0) -> bool:
        """Wait until reliable subscribers acknowledged everything published, bounded."""
        limit = Duration(seconds=timeout)
        return all(p.wait_for_all_acked(limit) for p in self.publishers.values())


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (ROS arguments removed)."""
    parser = argparse.ArgumentParser(
        prog='replay', description='Play a rosbag2 MCAP bag (folder or .mcap file), like '
        '`ros2 bag play`.')
    parser.add_argument('bag', help='bag folder or .mcap file')
    parser.add_argument('-r', '--rate', type=float, default=1.0,
                        help='playback speed factor (default 1)')
    parser.add_argument('-l', '--loop', action='store_true', help='play in a loop')
    parser.add_argument('--topics', nargs='+', metavar='T', help='only these topics')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help='start S seconds after the first message')
    parser.add_argument('--clock', type=float, default=0.0, metavar='HZ',
                        help='publish /clock at HZ (default: off)')
    parser.add_argument('--qos-profile-overrides-path', metavar='FILE',
                        help='YAML of QoS policies per topic that replace the recorded ones '
                        '(as ros2 bag play)')
    parser.add_argument('--wait-for-subscribers', type=float, default=0.0,
                        metavar='SECONDS', help='wait at most SECONDS for every topic to '
                        'have a subscriber before playing')
    return parser.parse_args(argv)


def _read_overrides_file(path: Optional[str]) -> Dict[str, Dict[str, object]]:
    """Read ``--qos-profile-overrides-path``; ValueError saying what is wrong with it."""
    if path is None:
        return {}
    try:
        with open(path, encoding='utf-8') as stream:
            document = yaml.safe_load(stream)
    except OSError as err:
        raise ValueError(f'cannot read QoS overrides {path}: {err.strerror}') from err
    except yaml.YAMLError as err:
        raise ValueError(f'QoS overrides {path} are not YAML: '
                         f'{str(err).splitlines()[0]}') from err
    return read_overrides({} if document is None else document)


def main(args: Optional[List[str]] = None) -> int:
    """Run ``replay`` (the console script)."""
    argv = remove_ros_args(sys.argv if args is None else ['replay'] + list(args))[1:]
    options = parse_args(argv)
    try:
        overrides = _read_overrides_file(options.qos_profile_overrides_path)
        reader = BagReader(options.bag)
        reader.check()
    except (BagError, ValueError) as err:
        print(f'replay: error: {err}', file=sys.stderr)
        return 1
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = Node('replay')
        player = BagPlayer(node, reader, rate=options.rate, topics=options.topics,
                           start_offset=options.start_offset, loop=options.loop,
                           clock_hz=options.clock, qos_overrides=overrides)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: player.stop_event.set())
        if options.wait_for_subscribers > 0.0 and not player.wait_for_subscribers(
                options.wait_for_subscribers):
            node.get_logger().warning('not every topic has a subscriber; playing anyway')
        count = player.play()
        player.wait_for_acks()
        node.get_logger().info(f'published {count} messages')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (BagError, ValueError) as err:
        print(f'replay: error: {err}', file=sys.stderr)
        return 1
    finally:
        reader.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
