"""``record``: record live topics to a rosbag2 MCAP bag, like ``ros2 bag record -s mcap``.

::

    record -o OUT (--all | TOPIC ...) [--duration S] [--compression {none,zstd,lz4}]

Writes the bag folder ``OUT`` (``OUT/OUT_0.mcap`` and ``OUT/metadata.yaml``). It stops after
``--duration`` seconds, or on SIGINT or SIGTERM, and finalizes the bag in every case: the
messages already received are taken first, then the summary, index and ``metadata.yaml``
are written. The recording itself is :class:`swarm_sim.recorder.Recorder`.

rclpy's own signal handlers are not installed: SIGINT and SIGTERM only set a flag, so that
the context stays valid while the last messages are taken and the bag is closed.

Bad input (existing non-empty OUT, bad arguments) prints one line on stderr and exits 1.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from typing import List, Optional

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from swarm_msgs_py.bag import BagError
from swarm_msgs_py.executor import DirectExecutor

from .recorder import Recorder


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (ROS arguments removed)."""
    parser = argparse.ArgumentParser(
        prog='record', description='Record live topics to a rosbag2 MCAP bag, like `ros2 '
        'bag record -s mcap`.')
    parser.add_argument('-o', '--output', required=True, help='bag folder to create')
    parser.add_argument('-a', '--all', action='store_true', help='record every topic')
    parser.add_argument('topics', nargs='*', metavar='TOPIC', help='topics to record')
    parser.add_argument('-d', '--duration', type=float, default=None, metavar='S',
                        help='stop after S seconds')
    parser.add_argument('--compression', choices=('none', 'zstd', 'lz4'), default='none',
                        help='MCAP chunk compression (default: none, as rosbag2)')
    options = parser.parse_args(argv)
    if options.all == bool(options.topics):
        parser.error('give either --all or a list of topics')
    if options.duration is not None and not options.duration > 0.0:
        parser.error('--duration must be > 0')
    return options


def main(args: Optional[List[str]] = None) -> int:
    """Run ``record`` (the console script)."""
    argv = remove_ros_args(sys.argv if args is None else ['record'] + list(args))[1:]
    options = parse_args(argv)
    stop = threading.Event()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = None
    recorder = None
    executor = DirectExecutor()
    status = 0
    try:
        node = Node('record')
        executor.add_node(node)
        recorder = Recorder(node, options.output,
                            topics=None if options.all else options.topics,
                            compression=options.compression)
        end = None if options.duration is None else time.monotonic() + options.duration
        while not stop.is_set() and (end is None or time.monotonic() < end):
            executor.spin_once(timeout_sec=0.05)
        recorder.drain(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BagError as err:
        print(f'record: error: {err}', file=sys.stderr)
        status = 1
    finally:
        if recorder is not None:
            try:
                recorder.close()
                node.get_logger().info(
                    f'wrote {recorder.message_count} messages to {options.output}')
            except BagError as err:
                print(f'record: error: {err}', file=sys.stderr)
                status = 1
        if node is not None:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
