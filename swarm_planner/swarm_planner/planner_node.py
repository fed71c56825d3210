"""The ``planner`` node: Swarm-CPRM over the scenario; publishes the way-points, latched.

``ros2 run swarm_planner planner --ros-args -p scenario:=/path/fig5.yaml -p seed:=0``

Plans from the scenario's start to its goal (Algorithm 1, :mod:`swarm_planner.cprm`) and
publishes the way-point configurations on ``/planner/waypoints`` with transient-local
durability, so an agent that joins late still gets them. ``plan_file`` (the JSON that the
``plan`` executable writes) publishes a plan computed before instead of planning again.

Re-plans (issue 7): when agents died, the others ask on ``/planner/replan_request`` for a
plan without them, each sending the configuration it believes the swarm is in. A worker
thread (so that the node stays responsive) plans the requests of a set of dead agents one at
a time, the least tilted start first, until one gives a plan
(:class:`swarm_planner.degraded.Replanner`: the scenario without them, their bodies as
obstacles, the load settled on the rest, Swarm-CPRM to the goal within
``replan_time_limit`` of ``replan_clock``: by default local-planner time-steps, the same
search on any machine, however fast or loaded; or wall or CPU seconds) and publishes it,
latched, on ``/planner/replan`` with the ids of the agents it is for; later requests for
the same set are answered by that plan. When every agent left has had its attempt and all
failed, it says so, latched, on ``/planner/replan_failed`` (the set of dead agents), and
the sim ends the run (``no_plan``).
``spare_policy`` (:data:`swarm_planner.degraded.SPARE_POLICIES`): with ``retire``, a re-plan
with more than six agents left is for the six carriers of its start, and the agents it
leaves out let go of their rods and park; with ``retire_on_stall`` (the default) the spares
are kept until the swarm stalls on its plan. An agent that counts the swarm stalled asks
with a stall request; each gets its answer, a plan without one spare (with no spare left,
a plan for the same agents from where they stand, which replaces theirs) or, once every
agent left has failed, the failure (flagged ``stalled``: the swarm stays on its plan).
``result_path``: a JSON file listing the re-plans, rewritten (whole, by rename) as each
attempt ends and on shutdown, so that a planner killed at the end loses none of them (fig4
live in CI, session 17: a planner that did not end within 5 s of SIGTERM was killed and its
re-plans were missing from the report).
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from swarm_msgs_py import convert, topics
from swarm_msgs_py.node_main import run_node
from swarm_msgs_py.scenario import load_scenario, ScenarioError
from swarm_msgs_py.types import ContractError, Waypoints

from .cprm import CLOCKS, make_planner, Roadmap, RoadmapConfig, start_state, goal_state
from .degraded import (DegradedError, failure_to_msg, held_goal, plan_to_msg, REPLAN_CLOCK,
                       REPLAN_TIME_LIMIT, Replanner, request_from_msg, SPARE_POLICIES,
                       SPARE_POLICY)


class PlannerNode(Node):
    """Plans at start-up and latches the way-points; re-plans when agents died."""

    def __init__(self, **kwargs) -> None:
        super().__init__('planner', **kwargs)
        self.declare_parameter('scenario', '')
        self.declare_parameter('seed', 0)
        self.declare_parameter('time_limit', 120.0)
        self.declare_parameter('plan_file', '')
        self.declare_parameter('replan_time_limit', REPLAN_TIME_LIMIT)
        self.declare_parameter('replan_clock', REPLAN_CLOCK)
        self.declare_parameter('spare_policy', SPARE_POLICY)
        self.declare_parameter('result_path', '')
        path = self.get_parameter('scenario').value
        if not path:
            raise ValueError('parameter scenario: give the path of a scenario file')
        self.scenario = load_scenario(Path(path))
        self.seed = self.get_parameter('seed').value
        if self.seed < 0:
            raise ValueError(f'parameter seed: must be >= 0, got {self.seed}')
        self.time_limit = self.get_parameter('time_limit').value
        if not self.time_limit > 0:
            raise ValueError(f'parameter time_limit: must be > 0 s, got {self.time_limit}')
        self.plan_file = self.get_parameter('plan_file').value
        self.replan_time_limit = self.get_parameter('replan_time_limit').value
        if not self.replan_time_limit > 0:
            raise ValueError(f'parameter replan_time_limit: must be > 0, got '
                             f'{self.replan_time_limit}')
        self.result_path = self.get_parameter('result_path').value
        self.replan_clock = self.get_parameter('replan_clock').value
        if self.replan_clock not in CLOCKS:
            raise ValueError(f'parameter replan_clock: one of {", ".join(CLOCKS)}, got '
                             f'{self.replan_clock!r}')
        spare_policy = self.get_parameter('spare_policy').value
        if spare_policy not in SPARE_POLICIES:
            raise ValueError(f'parameter spare_policy: one of {", ".join(SPARE_POLICIES)}, '
                             f'got {spare_policy!r}')
        self.replanner = Replanner(self.scenario, self.seed, self.replan_time_limit,
                                   self.replan_clock, spare_policy=spare_policy)
        self._lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self.rejected = 0
        self.pub = self.create_publisher(Float64MultiArray, topics.WAYPOINTS,
                                         topics.LATCHED_QOS)
        self.failed_pub = self.create_publisher(Float64MultiArray, topics.REPLAN_FAILED,
                                                topics.LATCHED_QOS)
        self.replan_pub = self.create_publisher(Float64MultiArray, topics.REPLAN,
                                                topics.LATCHED_QOS)
        self.create_subscription(Float64MultiArray, topics.REPLAN_REQUEST, self._on_request,
                                 topics.REPLAN_REQUEST_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._once = self.create_timer(0.0, self._plan, clock=steady)

    def _plan(self) -> None:
        self.destroy_timer(self._once)
        if self.plan_file:
            waypoints = load_plan_file(Path(self.plan_file), self.scenario.n_agents)
            self.get_logger().info(f'{len(waypoints.configurations)} way-points from '
                                   f'{self.plan_file}')
        else:
            self.get_logger().info(f'planning {self.scenario.name} (Swarm-CPRM, at most '
                                   f'{self.time_limit:.0f} s)')
            tic = time.monotonic()
            waypoints = plan_waypoints(self.scenario, self.seed, self.time_limit)
            self.get_logger().info(f'planned {len(waypoints.configurations)} way-points in '
                                   f'{time.monotonic() - tic:.1f} s')
        self.pub.publish(convert.waypoints_to_msg(waypoints))

    def _on_request(self, msg: Float64MultiArray) -> None:
        """Queue a re-plan request; a worker plans the queue (:class:`Replanner`)."""
        n = self.scenario.n_agents
        try:
            request = request_from_msg(msg, n)
        except ContractError as err:
            self.rejected += 1
            self.get_logger().warning(f'rejected a re-plan request ({err})',
                                      throttle_duration_sec=5.0)
            return
        with self._lock:
            self.replanner.request(request)
            if self._worker is None:
                self._worker = threading.Thread(target=self._work, name='replan', daemon=True)
                self._worker.start()

    def _work(self) -> None:
        """Worker thread: plan the queued requests, publish each plan (or log why not)."""
        while True:
            with self._lock:
                request = self.replanner.next_request()
                if request is None:
                    self._worker = None
                    return
            what = (f'{f"for stall round {request.stalled} " if request.stalled else ""}'
                    f'without agents {list(request.dead)}')
            self.get_logger().info(f'planning {what} from agent {request.requester}\'s belief')
            record, live, waypoints = self.replanner.attempt(request)
            self.write_result()
            if waypoints is None:
                self.get_logger().error(f'no plan {what} from agent {request.requester}\'s '
                                        f'belief: {record["error"]}')
                if self.replanner.exhausted(request.dead, request.stalled):
                    self.get_logger().error(f'no plan will come {what}' + (
                        ': the swarm stays on its plan' if request.stalled else
                        ': every request failed'))
                    self.failed_pub.publish(failure_to_msg(request.dead, request.stalled))
                continue
            self.replan_pub.publish(plan_to_msg(live, waypoints, record.get('reserve', ())))
            self.get_logger().info(f're-planned for agents {list(live)}: '
                                   f'{len(waypoints.configurations)} way-points in '
                                   f'{record["planning_s"]:.1f} s')

    def write_result(self) -> None:
        """Write ``result_path`` (if set): the re-plans, replacing the file whole."""
        if not self.result_path:
            return
        path = Path(self.result_path)
        with self._write_lock:
            text = json.dumps({'replans': self.replanner.records(),
                               'rejected_requests': self.rejected}, indent=2) + '\n'
            partial = path.with_name(path.name + '.partial')
            partial.write_text(text)
            os.replace(partial, path)


def plan_waypoints(scenario, seed: int, time_limit: float, held: bool = False) -> Waypoints:
    """Run Swarm-CPRM on the scenario; return its way-points, or raise RuntimeError.

    The obstacles are inflated by the scenario's ``limits.inflation`` (Sec. VI-A), the margin
    the agents keep when they follow the plan on their estimates. ``held``: the goal held by
    the start's carriers where admissible (:func:`swarm_planner.degraded.held_goal`, what a
    re-plan heads for), else the weight's choice of carriers (the default).
    """
    planner = make_planner(scenario, inflation=scenario.limits.inflation)
    roadmap = Roadmap(planner, scenario.field, 'crawl', config=RoadmapConfig(
        time_limit=time_limit))
    start = start_state(planner, scenario)
    try:
        goal = held_goal(planner, scenario, start) if held else goal_state(planner, scenario)
    except DegradedError as err:       # no held goal keeps the agents' sides
        raise RuntimeError(f'Swarm-CPRM found no plan for {scenario.name}: {err}') from err
    result = roadmap.plan(start, goal, np.random.default_rng(seed))
    if not result.solved:
        raise RuntimeError(f'Swarm-CPRM found no plan for {scenario.name}: {result.reason}')
    return Waypoints(tuple(s.configuration() for s in result.waypoints))


def load_plan_file(path: Path, n_agents: int) -> Waypoints:
    """Read the way-points of a plan file: key ``waypoints``, a list of Eq. 5 vectors c.

    Each entry is the 5N-vector itself (a live run's ``plan.json``) or an object with it as
    ``c`` (``plan --json``).
    """
    try:
        doc = json.loads(path.read_text())
        rows = np.asarray([w['c'] if isinstance(w, dict) else w for w in doc['waypoints']],
                          dtype=float)
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f'parameter plan_file: cannot read way-points from {path} '
                         f'({err})') from None
    try:
        plan = Waypoints.from_matrix(rows)
    except ContractError as err:
        raise ValueError(f'parameter plan_file: {path}: {err}') from None
    if plan.n_agents != n_agents:
        raise ValueError(f'parameter plan_file: {path} plans {plan.n_agents} agents, the '
                         f'scenario has {n_agents}')
    return plan


def main(args: list[str] | None = None) -> None:
    """Run the planner node until shutdown."""
    run_node('planner', PlannerNode, args, errors=(ScenarioError, ValueError, RuntimeError),
             finish=PlannerNode.write_result)


if __name__ == '__main__':
    main()
