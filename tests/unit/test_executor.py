"""DirectExecutor: what rclpy's single-threaded executor runs for our nodes, it runs the same."""

from __future__ import annotations

import threading
import time

import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.task import Future  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from std_msgs.msg import UInt64  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from swarm_msgs_py import topics  # noqa: E402
from swarm_msgs_py.executor import DirectExecutor  # noqa: E402


#: Nothing is lost between a publisher and a subscription of the same process.
KEEP_ALL = QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL,
                      reliability=ReliabilityPolicy.RELIABLE)


def spin_until(executor, condition, limit: float = 10.0) -> None:
    """Spin until ``condition()`` holds; fail after ``limit`` seconds."""
    start = time.monotonic()
    while not condition():
        assert time.monotonic() - start < limit, 'condition not reached'
        executor.spin_once(timeout_sec=0.05)


@pytest.fixture
def node_and_executor(ros_context):
    node = Node('direct', context=ros_context)
    executor = DirectExecutor(context=ros_context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()


def test_messages_arrive_once_each_in_order_with_their_info(node_and_executor):
    node, executor = node_and_executor
    plain, with_info = [], []
    pub = node.create_publisher(UInt64, 'numbers', KEEP_ALL)
    node.create_subscription(UInt64, 'numbers', lambda m: plain.append(m.data),
                             KEEP_ALL)
    node.create_subscription(UInt64, 'numbers', lambda m, info: with_info.append((m.data, info)),
                             KEEP_ALL)
    spin_until(executor, lambda: pub.get_subscription_count() == 2)
    for k in range(50):
        pub.publish(UInt64(data=k))
    spin_until(executor, lambda: len(plain) == 50 and len(with_info) == 50)
    executor.spin_once(timeout_sec=0.1)
    assert plain == list(range(50))
    assert [k for k, _ in with_info] == list(range(50))
    assert all(info['received_timestamp'] > 0 for _, info in with_info)


def test_timers_fire_and_a_destroyed_one_does_not(node_and_executor):
    node, executor = node_and_executor
    ticks, gone = [], []
    node.create_timer(0.01, lambda: ticks.append(1))
    doomed = node.create_timer(0.01, lambda: gone.append(1))
    node.destroy_timer(doomed)
    spin_until(executor, lambda: len(ticks) >= 5)
    assert gone == []


def test_spin_until_future_complete_returns_when_a_callback_completes_it(node_and_executor):
    node, executor = node_and_executor
    future = Future()
    node.create_timer(0.05, lambda: None if future.done() else future.set_result(7))
    executor.spin_until_future_complete(future, timeout_sec=10.0)
    assert future.done() and future.result() == 7
    late = Future()
    executor.spin_until_future_complete(late, timeout_sec=0.2)   # nobody completes it
    assert not late.done()


def test_a_destroyed_subscription_is_no_longer_waited_on(node_and_executor):
    node, executor = node_and_executor
    got = []
    pub = node.create_publisher(UInt64, 'gone', topics.COMMAND_QOS)
    sub = node.create_subscription(UInt64, 'gone', lambda m: got.append(m.data),
                                   topics.COMMAND_QOS)
    spin_until(executor, lambda: pub.get_subscription_count() == 1)
    pub.publish(UInt64(data=1))
    spin_until(executor, lambda: got == [1])
    node.destroy_subscription(sub)
    pub.publish(UInt64(data=2))
    for _ in range(5):
        executor.spin_once(timeout_sec=0.02)
    assert got == [1]


def test_parameter_services_answer(ros_context, node_and_executor):
    """A node spun by DirectExecutor keeps its parameters settable from outside (ros2 param)."""
    node, executor = node_and_executor
    node.declare_parameter('period', 1.0)
    node.add_on_set_parameters_callback(lambda params: SetParametersResult(
        successful=all(p.value > 0.0 for p in params), reason='must be > 0'))
    caller = Node('caller', context=ros_context)
    other = SingleThreadedExecutor(context=ros_context)
    other.add_node(caller)
    client = AsyncParameterClient(caller, 'direct')
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.02)
    server = threading.Thread(target=serve, daemon=True)
    server.start()
    try:
        assert client.wait_for_services(timeout_sec=10.0)
        future = client.set_parameters([Parameter('period', value=2.5)])
        other.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.result().results[0].successful
        refused = client.set_parameters([Parameter('period', value=-1.0)])
        other.spin_until_future_complete(refused, timeout_sec=10.0)
        assert not refused.result().results[0].successful
    finally:
        stop.set()
        server.join(timeout=5.0)
        caller.destroy_node()
    assert node.get_parameter('period').value == 2.5


def test_what_it_cannot_run_is_refused(node_and_executor):
    node, executor = node_and_executor

    async def coroutine(msg) -> None:
        return None
    sub = node.create_subscription(UInt64, 'co', coroutine, topics.COMMAND_QOS)
    with pytest.raises(TypeError, match='coroutine'):
        executor.spin_once(timeout_sec=0.0)
    node.destroy_subscription(sub)
    node.create_client(Trigger, 'trigger')
    with pytest.raises(TypeError, match='clients'):
        executor.spin_once(timeout_sec=0.0)


def test_spin_ends_when_the_context_shuts_down(ros_context, node_and_executor):
    node, executor = node_and_executor
    threading.Timer(0.2, lambda: rclpy.try_shutdown(context=ros_context)).start()
    start = time.monotonic()
    with pytest.raises(ExternalShutdownException):
        executor.spin()
    assert time.monotonic() - start < 10.0
