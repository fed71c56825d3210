"""CPU per message: rclpy's SingleThreadedExecutor against swarm_msgs_py's DirectExecutor.

    .venv/bin/python bench/bench_executor.py [--messages 3000] [--json OUT]

One process, one node shaped like an agent's (11 subscriptions without event handlers, the
parameter services, a 50 ms timer); one message published and taken at a time, so that every
message costs one wake-up, as in the lockstep. Reports the CPU time and wall time per message
for each executor (the publish included). Runs each executor in a fresh process on its own
ROS domain.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def measure(kind: str, messages: int) -> dict:
    """Time ``messages`` one-at-a-time messages through executor ``kind`` (this process)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import UInt64

    from swarm_msgs_py import topics
    from swarm_msgs_py.executor import DirectExecutor

    rclpy.init()
    node = Node('bench_executor')
    got = []
    pub = node.create_publisher(UInt64, 'x', 10, event_callbacks=topics.LOCKSTEP_PUBLISHER_EVENTS)
    node.create_subscription(UInt64, 'x', lambda m: got.append(1), 10,
                             event_callbacks=topics.LOCKSTEP_SUBSCRIPTION_EVENTS)
    for k in range(10):
        node.create_subscription(UInt64, f'y{k}', lambda m: None, 10,
                                 event_callbacks=topics.LOCKSTEP_SUBSCRIPTION_EVENTS)
    node.create_timer(0.05, lambda: None)
    executor = (DirectExecutor if kind == 'direct' else SingleThreadedExecutor)()
    executor.add_node(node)
    while pub.get_subscription_count() < 1:
        executor.spin_once(timeout_sec=0.01)

    def one() -> None:
        pub.publish(UInt64(data=1))
        before = len(got)
        while len(got) == before:
            executor.spin_once(timeout_sec=1.0)
    for _ in range(200):   # warm-up
        one()
    cpu, wall = time.process_time(), time.perf_counter()
    for _ in range(messages):
        one()
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    return {'executor': kind, 'messages': messages, 'cpu_us_per_message': 1e6 * cpu / messages,
            'wall_us_per_message': 1e6 * wall / messages}


def main() -> None:
    """Run both executors, each in its own process, and print (and optionally write) them."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--messages', type=int, default=3000)
    parser.add_argument('--json', default=None)
    parser.add_argument('--one', choices=('rclpy', 'direct'), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.messages < 1:
        parser.error('--messages must be >= 1')
    if args.one:
        print(json.dumps(measure(args.one, args.messages)))
        return
    results = []
    for k, kind in enumerate(('rclpy', 'direct')):
        env = dict(os.environ, ROS_DOMAIN_ID=str(200 + (os.getpid() + k) % 30))
        done = subprocess.run([sys.executable, __file__, '--one', kind, '--messages',
                               str(args.messages)], check=True, capture_output=True, text=True,
                              env=env)
        results.append(json.loads(done.stdout.strip().splitlines()[-1]))
        r = results[-1]
        print(f"{kind:>7}: {r['cpu_us_per_message']:6.1f} us CPU, "
              f"{r['wall_us_per_message']:6.1f} us wall per message")
    if args.json:
        with open(args.json, 'w') as out:
            json.dump({'results': results, 'load_average': os.getloadavg()}, out, indent=1)


if __name__ == '__main__':
    main()
