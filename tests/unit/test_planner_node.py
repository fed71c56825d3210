"""The planner node's result file: on disk as each re-plan attempt ends, not only at shutdown."""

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
            node._on_request(request_to_msg(ReplanRequest(requester, (), start, stalled=True)))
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
