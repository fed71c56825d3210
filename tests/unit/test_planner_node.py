"""How a node ends: the planner's result file on disk as each re-plan ends; bounded waits."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip('rclpy')

from rclpy.parameter import Parameter  # noqa: E402

from swarm_planner.degraded import ReplanRequest, request_to_msg  # noqa: E402
from swarm_planner.planner_node import load_plan_file, PlannerNode  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / 'data'


def test_each_attempt_is_in_the_result_file_before_the_node_ends(ros_context, tmp_path):
    """A planner killed after its re-plans (CI, session 17: it outlived SIGTERM) loses none."""
    result = tmp_path / 'planner.json'
    node = PlannerNode(context=ros_context, parameter_overrides=[
        Parameter('scenario', value=str(DATA / 'oct8free.yaml')),
        Parameter('plan_file', value=str(DATA / 'oct8free_plan.json')),
        Parameter('spare_policy', value='keep'),
        Parameter('result_path', value=str(result))])
    try:
        start = load_plan_file(DATA / 'oct8free_plan.json', 8).configurations[0]
        for requester in (0, 1):
            # A stall's request, which 'keep' answers at once with a failure.
            node._on_request(request_to_msg(ReplanRequest(requester, (), start, stalled=1)))
            worker = node._worker
            if worker is not None:
                worker.join(timeout=60.0)
                assert not worker.is_alive()
            replans = json.loads(result.read_text())['replans']
            assert [r['requester'] for r in replans] == list(range(requester + 1))
            assert all(r['status'] == 'failed' and "'keep'" in r['error'] for r in replans)
        assert not result.with_name('planner.json.partial').exists()
    finally:
        node.destroy_node()


def test_a_node_spins_in_bounded_waits_until_its_context_is_shut_down():
    """A shutdown that wakes no wait still ends the node within ``SHUTDOWN_POLL_S``."""
    from swarm_msgs_py.node_main import SHUTDOWN_POLL_S, spin

    class Executor:
        """Records spin's calls; its context goes down after three waits, waking nothing."""

        def __init__(self):
            self.calls, self.waits = [], []
            self.context = self

        def ok(self):
            return len(self.waits) < 3

        def add_node(self, node):
            self.calls.append(('add', node))

        def spin_once(self, timeout_sec=None):
            self.waits.append(timeout_sec)

        def remove_node(self, node):
            self.calls.append(('remove', node))

    executor = Executor()
    spin('node', executor)
    assert executor.waits == [SHUTDOWN_POLL_S] * 3 and 0 < SHUTDOWN_POLL_S <= 1.0
    assert executor.calls == [('add', 'node'), ('remove', 'node')]
