"""The ``sim`` node: the ground truth of a live run, and the owner of time and of the turns.

``ros2 run swarm_sim sim --ros-args -p scenario:=/path/fig5.yaml -p seed:=0
-p use_sim_time:=true``

Each time-step k (stamped t_k = k * STEP_PERIOD_NS):

1. publishes ``/clock`` = t_k and, to every agent, its N-1 bearings Z_i(k) (Eq. 2) (at step
   0 also a zero odometry step);
2. draws the random turn order (Sec. VII) and gives each agent its turn in that order
   (``/agent_<i>/turn`` = t_k), publishing the truth (``/truth/agents``, ``/truth/load``,
   markers) once the first turn is out; it waits for that agent's ``cmd_step`` stamped t_k,
   gives the next agent its turn (Algorithm 1: every agent decides from the estimates of
   t_k, so the next decision does not wait for this move's physics), lets the agent's rod go
   first if the command says so (its ``release`` flag: the load settles on the other rods,
   :meth:`swarm_sim.world.SimWorld.release`), applies the step with process noise, blocking
   a step that collides, moves the 6-PPSS load with its own kinematics (Sec. IV), and sends
   the agent its odometry step d_i (Eq. 1, the step as applied) stamped t_{k+1}, and the
   anchor agent its position fix with it where the scenario has one (``noise.sigma_fix``)
   (the protocol is :mod:`swarm_agent.sync`'s; the moves are applied in the turn order);
3. ends the run when the load is at the goal within tolerance, or at the step limit, writes
   its result (``result_path``) and exits.

The result reports the turn latency (``turn_latency_ms``): from publishing a turn to the
command's arrival in this process's middleware (the receive stamp of its message info, on
the system clock); and the round trip to the command's callback (``turn_round_trip_ms``),
which also holds the time the command waited while this node applied the previous move.

Faults (issue 7). An agent that has answered a turn before and does not answer its turn
within ``turn_timeout`` seconds of wall time (a steady timer; before its first answer it may
still be waiting for the plan), or whose command topic has lost its publisher (the graph), is
dead: :class:`swarm_sim.faults.FaultWorld` releases its rod and the load settles on the
others (:mod:`swarm_planner.degraded`'s model), it gets no more turns or measurements and
vanishes from the others' bearings (its beacon went dark); the step goes on with the next
agent. A re-plan that leaves live agents out (the planner's ``spare_policy``) retires them
when it arrives: the same release (:meth:`swarm_sim.faults.FaultWorld.retire`), reported
apart. Fewer than six left, or a load that cannot settle, ends the run (``load_fell``).
Between two steps the sim holds its clock while the agents left wait for their re-plan (from
the first request for its set of dead agents until the plan for its live agents is out, at
most ``replan_hold`` seconds; :class:`swarm_sim.faults.ReplanHold`). When the planner says
that no plan will come for the sim's set of dead agents (every request failed), the swarm
cannot move again and the run ends there (``no_plan``). An agent's stall request holds the
clock too, until its answer: a plan that retires a spare (with none left, a plan for the
agents that stalled), or the word that none comes (the swarm then goes on with its plan).
``drop_probability`` loses each bearings message with that probability (seeded by ``seed``,
:class:`swarm_agent.faults.Dropper`); the truth is drawn first, so the physics does not
depend on it. The agents' ``liveness_timeout`` must be well below ``turn_timeout``: a turn
can wait for one expired update.

It starts step 0 once every agent and ``extra_subscribers`` more (a recorder) have matched
its topics, and it is subscribed to every agent's command: discovery, not a sleep. All the
physics is :class:`swarm_sim.world.SimWorld`; this node converts and publishes.
"""

from __future__ import annotations

import json
import time
from functools import partial
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PointStamped, Pose, PoseArray, PoseStamped, Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, UInt64
from visualization_msgs.msg import MarkerArray

from swarm_agent.faults import Dropper
from swarm_msgs_py import convert, markers, topics
from swarm_msgs_py.executor import DirectExecutor
from swarm_msgs_py.node_main import run_node
from swarm_msgs_py.scenario import load_scenario
from swarm_msgs_py.types import ContractError, PlanarStep, STEP_PERIOD_NS, WORLD_FRAME
from swarm_planner.degraded import (failure_from_msg, plan_from_msg, request_from_msg,
                                    retired_agents)

from .faults import FaultWorld, ReplanHold
from .startup import check_start
from .world import SimWorld

#: Default turn deadline [s of wall time]: a turn takes milliseconds, and may wait for one
#: expired update (the agents' liveness deadline, 2 s by default).
TURN_TIMEOUT = 8.0
#: Default longest hold of the clock for a re-plan [s of wall time] (:class:`ReplanHold`).
REPLAN_HOLD = 600.0

WORLD_MARKERS = '/world/obstacles'
SCENE_MARKERS = '/viz/scene'


def latency_percentiles(lat_ms: np.ndarray, first: np.ndarray) -> dict:
    """Return p50 and p99 of the turn latencies [ms], over all turns and split by position.

    The first turn of a time-step waits for the step's exchange of estimates (the last
    mover's odometry, its prediction shared, every agent's update, Sec. III-B) before the
    agent can decide; the later turns of the step find the update done. ``first`` marks the
    first turns.
    """
    def pct(x: np.ndarray, q: float) -> float | None:
        return float(np.percentile(x, q)) if x.size else None
    return {'p50': pct(lat_ms, 50), 'p99': pct(lat_ms, 99),
            'first_of_step': {'p50': pct(lat_ms[first], 50), 'p99': pct(lat_ms[first], 99)},
            'later_in_step': {'p50': pct(lat_ms[~first], 50), 'p99': pct(lat_ms[~first], 99)}}


class SimNode(Node):
    """Ground truth, clock and turn-taking of one live run."""

    def __init__(self, **kwargs) -> None:
        super().__init__('sim', **kwargs)
        self.declare_parameter('scenario', '')
        self.declare_parameter('seed', 0)
        self.declare_parameter('max_steps', 0)
        self.declare_parameter('result_path', '')
        self.declare_parameter('extra_subscribers', 0)
        self.declare_parameter('turn_timeout', TURN_TIMEOUT)
        self.declare_parameter('drop_probability', 0.0)
        self.declare_parameter('replan_hold', REPLAN_HOLD)
        path = self.get_parameter('scenario').value
        if not path:
            raise ValueError('parameter scenario: give the path of a scenario file')
        self.scenario = load_scenario(Path(path))
        seed = self.get_parameter('seed').value
        if seed < 0:
            raise ValueError(f'parameter seed: must be >= 0, got {seed}')
        max_steps = self.get_parameter('max_steps').value or self.scenario.limits.max_steps
        if max_steps < 1:
            raise ValueError(f'parameter max_steps: must be >= 1, got {max_steps}')
        self.max_steps = max_steps
        self.extra = self.get_parameter('extra_subscribers').value
        self.result_path = self.get_parameter('result_path').value
        self.turn_timeout = float(self.get_parameter('turn_timeout').value)
        if not self.turn_timeout > 0.0:
            raise ValueError(f'parameter turn_timeout: must be > 0 s, got {self.turn_timeout}')
        drop = self.get_parameter('drop_probability').value
        if not 0.0 <= drop < 1.0:
            raise ValueError(f'parameter drop_probability: must be in [0, 1), got {drop}')
        hold = float(self.get_parameter('replan_hold').value)
        if not hold >= 0.0:
            raise ValueError(f'parameter replan_hold: must be >= 0 s, got {hold}')
        self.replan_hold = ReplanHold(hold)
        self.held = False
        check_start(self.scenario)
        self.world = FaultWorld(SimWorld(self.scenario, np.random.default_rng(seed)))
        n = self.scenario.n_agents
        self.dropper = Dropper(drop, seed, n)
        self.n = n

        # Without rclpy's default event handlers: see topics.LOCKSTEP_PUBLISHER_EVENTS.
        advertise = partial(self.create_publisher,
                            event_callbacks=topics.LOCKSTEP_PUBLISHER_EVENTS)
        subscribe = partial(self.create_subscription,
                            event_callbacks=topics.LOCKSTEP_SUBSCRIPTION_EVENTS)
        self.clock_pub = advertise(ClockMsg, topics.CLOCK, topics.CLOCK_QOS)
        self.truth_agents_pub = advertise(PoseArray, topics.TRUTH_AGENTS, topics.TRUTH_QOS)
        self.truth_load_pub = advertise(PoseStamped, topics.TRUTH_LOAD, topics.TRUTH_QOS)
        self.scene_pub = advertise(MarkerArray, SCENE_MARKERS, topics.TRUTH_QOS)
        self.world_pub = advertise(MarkerArray, WORLD_MARKERS, topics.LATCHED_QOS)
        self.odom_pubs = [advertise(Vector3Stamped, topics.odom_step_topic(i),
                                    topics.MEASUREMENT_QOS) for i in range(n)]
        self.bearing_pubs = [advertise(JointState, topics.bearings_topic(i),
                                       topics.MEASUREMENT_QOS) for i in range(n)]
        # The anchor's position fix, where the scenario has one (Sec. II-A).
        anchor = self.scenario.anchor_agent
        self.fix_pubs = {} if self.scenario.noise.sigma_fix is None else {
            anchor: advertise(PointStamped, topics.fix_topic(anchor), topics.MEASUREMENT_QOS)}
        self.turn_pubs = [advertise(UInt64, topics.turn_topic(i),
                                    topics.COMMAND_QOS) for i in range(n)]
        self.cmd_subs = [subscribe(Vector3Stamped, topics.command_topic(i),
                                   lambda msg, info, i=i: self._on_command(i, msg, info),
                                   topics.COMMAND_DURABLE_QOS) for i in range(n)]
        subscribe(Float64MultiArray, topics.REPLAN_REQUEST, self._on_replan_request,
                  topics.REPLAN_REQUEST_QOS)
        subscribe(Float64MultiArray, topics.REPLAN, self._on_replan, topics.LATCHED_QOS)
        subscribe(Float64MultiArray, topics.REPLAN_FAILED, self._on_replan_failed,
                  topics.LATCHED_QOS)
        self.world_pub.publish(markers.obstacle_markers(self.scenario.obstacles))

        self.order: list[int] = []
        self.position = 0
        self.turn_sent_ns = 0               # system clock, as the middleware's receive stamps
        self.turn_sent_wall = 0.0
        self.turn_latency_ns: list[int] = []     # the turn out -> the command in the middleware
        self.turn_round_trip_ns: list[int] = []  # the turn out -> the command's callback here
        self.turn_first: list[bool] = []    # whether that turn was the first of its step
        self.answered: set[int] = set()     # agents that answered a turn at least once
        self.rejected = 0
        self.started_wall = 0.0
        self.done = False
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._ready_timer = self.create_timer(0.02, self._check_ready, clock=steady)
        self._turn_timer = self.create_timer(min(0.1, self.turn_timeout / 4.0),
                                             self._watch_turn, clock=steady)
        self.get_logger().info(f'sim of {self.scenario.name}: waiting for {n} agents')

    # --- start-up: discovery -----------------------------------------------------------------

    def _missing(self) -> list[str]:
        """Return what the run still waits for: unmatched topics, as `topic (have/want)`."""
        want = 1 + self.extra
        missing = []
        for pubs in (self.odom_pubs, self.bearing_pubs, self.turn_pubs,
                     list(self.fix_pubs.values())):
            for p in pubs:
                if p.get_subscription_count() < want:
                    missing.append(f'{p.topic_name} ({p.get_subscription_count()}/{want})')
        missing += [f'{s.topic_name} publisher' for s in self.cmd_subs
                    if s.get_publisher_count() < 1]
        # Both truth topics: the recorder may match one before the other, and what the sim
        # publishes before a match is lost (TRUTH_QOS is volatile; a fig4 bag lacked its
        # step-0 load pose, session 20).
        missing += [f'{pub.topic_name} recorder'
                    for pub in (self.truth_agents_pub, self.truth_load_pub)
                    if pub.get_subscription_count() < self.extra]
        for i in range(self.n):
            have = self.count_subscribers(topics.estimate_topic(i))
            if have < self.n - 1 + self.extra:
                missing.append(f'{topics.estimate_topic(i)} ({have}/{self.n - 1 + self.extra})')
        return missing

    def _check_ready(self) -> None:
        missing = self._missing()
        if missing:
            self.get_logger().info(f'waiting for {len(missing)} connections, e.g. '
                                   f'{", ".join(missing[:3])}', throttle_duration_sec=2.0)
            return
        self.destroy_timer(self._ready_timer)
        self.get_logger().info('every agent is connected: step 0')
        self.started_wall = time.monotonic()
        self._begin_step()

    # --- the time-step -----------------------------------------------------------------------

    def _begin_step(self) -> None:
        """Time-step k: the clock, the bearings (Eq. 2), the first turn, then the truth.

        The truth (for evaluation and recording only) goes out after the first turn is
        given, so that its markers are not on the way of the step's first decision.
        """
        w = self.world
        t = w.k * STEP_PERIOD_NS
        self.clock_pub.publish(ClockMsg(clock=convert.ns_to_stamp(t)))
        if w.k == 0:
            for i in range(self.n):
                self._publish_odometry(PlanarStep(i, np.zeros(2), t))
        for i, bearings in w.bearings(t).items():
            if not self.dropper.drop():
                self.bearing_pubs[i].publish(convert.bearings_to_msg(bearings))
        self.order = w.turn_order()
        self.position = 0
        self._give_turn()
        self._publish_truth(t)

    def _give_turn(self) -> None:
        i = self.order[self.position]
        self.turn_sent_ns = time.time_ns()
        self.turn_sent_wall = time.monotonic()
        self.turn_pubs[i].publish(UInt64(data=self.world.k * STEP_PERIOD_NS))

    # --- faults: an agent that no longer answers --------------------------------------------

    def _watch_turn(self) -> None:
        """Steady timer: declare dead who is late on its turn or has lost its publisher.

        The agent whose turn it is died if its deadline passed (having answered before); any
        live agent whose command topic has no publisher any more died too.
        """
        if self.held:
            if not self._hold():
                self._begin_step()
            return
        if self.done or not self.order or not self.started_wall:
            return
        gone = [i for i in self.world.live if self.cmd_subs[i].get_publisher_count() == 0]
        current = self.order[self.position]
        late = time.monotonic() - self.turn_sent_wall > self.turn_timeout
        for i in gone:
            self._declare_dead(i, 'graph')
            if self.done:
                return
        if late and current in self.answered and current in self.world.live \
                and current == self.order[self.position]:
            self._declare_dead(current, 'turn_timeout')

    def _declare_dead(self, i: int, why: str) -> None:
        """Agent i died (or ``why`` is 'retired'): release its rod, drop it from the turns.

        The step goes on (or the run ends, if the load fell).
        """
        was_current = self.position < len(self.order) and self.order[self.position] == i
        if why == 'retired':
            self.world.retire(i)
        else:
            self.world.kill(i, why)
        rod = ('it holds its rod till a free rod takes the load over'
               if i in self.world.holding else 'its rod is released')
        self.get_logger().warning(
            f'agent {i} {"retired" if why == "retired" else "died"} at step {self.world.k} '
            f'({why}): {rod}, {len(self.world.live)} agents carry on' + (
                f'; the load fell: {self.world.fallen}' if self.world.fallen else ''))
        if self.world.fallen:
            self._finish()
            return
        if i not in self.order:
            return
        where = self.order.index(i)
        self.order.pop(where)
        if where < self.position:
            self.position -= 1
        if was_current:
            self._next_turn()

    def _next_turn(self) -> None:
        """Give the next turn of the step, or close the step."""
        if self.position < len(self.order):
            self._give_turn()
            return
        self.world.end_step()
        if self.world.reached() or self.world.k >= self.max_steps or self.world.no_plan:
            self._finish()
        elif not self._hold():
            self._begin_step()

    # --- re-plans: the clock holds while the swarm waits for one --------------------------

    def _hold(self) -> bool:
        """Tell whether the next step waits for a re-plan (:class:`ReplanHold`)."""
        was = self.held
        self.held = self.replan_hold.hold(list(self.world.dead), self.world.live,
                                          time.monotonic())
        if self.held != was:
            self.get_logger().info(
                f'step {self.world.k}: holding the clock for the re-plan without agents '
                f'{sorted(self.world.dead)}' if self.held else
                f'step {self.world.k}: the clock goes on')
        return self.held

    def _on_replan_request(self, msg: Float64MultiArray) -> None:
        try:
            request = request_from_msg(msg, self.n)
        except ContractError:
            return   # the planner counts and logs bad requests
        if request.stalled:
            self.replan_hold.stalled(request.dead, request.stalled)
        else:
            self.replan_hold.requested.add(request.dead)

    def _on_replan(self, msg: Float64MultiArray) -> None:
        try:
            live, _, _ = plan_from_msg(msg, self.n)
        except ContractError:
            return
        # A plan that leaves live agents out retires them (the planner's spare_policy): they
        # let go of their rods and park, as in a death (FaultWorld.retire).
        retiring = retired_agents(self.world.live, live)
        for i in retiring:
            self._declare_dead(i, 'retired')
            if self.done:
                return
        if retiring:
            self.replan_hold.answer_stalls()   # a stall's plan retires a spare
        else:   # or, with no spare left, is for the agents that stalled
            self.replan_hold.answer_stalls(tuple(sorted(set(range(self.n)) - set(live))))
        self.replan_hold.planned.add(tuple(live))
        if self.held and not self._hold():
            self._begin_step()

    def _on_replan_failed(self, msg: Float64MultiArray) -> None:
        """End the run if the planner gave up on our set of dead agents (no plan will come)."""
        try:
            dead, stalled = failure_from_msg(msg, self.n)
        except ContractError:
            return
        if stalled:
            # No plan from where the swarm stalled: it stays on its plan, the clock goes on.
            self.replan_hold.answer_stalls(dead, stalled)
            if self.held and not self._hold():
                self._begin_step()
            return
        if self.done or not self.world.give_up(dead):
            return   # an older set's failure: a plan for the agents left may still come
        self.get_logger().error(f'step {self.world.k}: no plan will come without agents '
                                f'{self.world.no_plan}: the run ends')
        if self.held:      # between two steps; otherwise the step in progress ends it
            self.held = False
            self._finish()

    def _on_command(self, i: int, msg: Vector3Stamped, info: dict) -> None:
        if self.done or not self.order or i != self.order[self.position]:
            return
        try:
            step = convert.step_from_msg(msg, i)
        except ContractError as err:
            self.rejected += 1
            self.get_logger().warning(f'agent {i}: rejected command ({err}); it stays put')
            step = None
        if step is not None and step.stamp_ns != self.world.k * STEP_PERIOD_NS:
            return   # a stale command of an earlier step
        now = time.time_ns()
        received = info.get('received_timestamp') or now
        self.turn_latency_ns.append(min(received, now) - self.turn_sent_ns)
        self.turn_round_trip_ns.append(now - self.turn_sent_ns)
        self.turn_first.append(self.position == 0)
        self.answered.add(i)
        self.position += 1
        if self.position < len(self.order):
            # Algorithm 1: the next agent decides from the estimates of t_k, not from this
            # move, so its turn goes out first and its decision overlaps the move's physics.
            self._give_turn()
        odometry = (self.world.apply(i, None) if step is None
                    else self.world.apply(i, step.delta, step.release))
        t_next = (self.world.k + 1) * STEP_PERIOD_NS
        self._publish_odometry(PlanarStep(i, odometry, t_next))
        if self.position >= len(self.order):
            self._next_turn()

    def _publish_odometry(self, step: PlanarStep) -> None:
        """Send agent i its odometry step d_i(k), and the anchor its position fix with it."""
        i = step.agent_id
        if i in self.fix_pubs:
            fix = self.world.fix(i, step.stamp_ns)
            if fix is not None:
                self.fix_pubs[i].publish(convert.fix_to_msg(fix))
        self.odom_pubs[i].publish(convert.step_to_msg(step))

    def _publish_truth(self, t: int) -> None:
        w = self.world
        c = w.configuration()
        agents = PoseArray()
        agents.header.frame_id = WORLD_FRAME
        agents.header.stamp = convert.ns_to_stamp(t)
        for x, y in c.agents:
            pose = Pose()
            pose.position.x, pose.position.y = float(x), float(y)
            pose.orientation.w = 1.0
            agents.poses.append(pose)
        self.truth_agents_pub.publish(agents)
        self.truth_load_pub.publish(convert.load_pose_to_msg(w.load_pose(), t))
        self.scene_pub.publish(markers.scene_markers(c, w.carrying(), self.scenario.agent_radius,
                                                     t))

    def _finish(self) -> None:
        self.done = True
        t = self.world.k * STEP_PERIOD_NS
        self.clock_pub.publish(ClockMsg(clock=convert.ns_to_stamp(t)))
        self._publish_truth(t)
        lat = np.array(self.turn_latency_ns, dtype=float) / 1e6
        first = np.array(self.turn_first, dtype=bool)
        result = {
            **self.world.summary(),
            'max_steps': self.max_steps,
            'sim_wall_s': time.monotonic() - self.started_wall,
            'turns': len(lat),
            'turn_latency_ms': latency_percentiles(lat, first),
            'turn_round_trip_ms': latency_percentiles(
                np.array(self.turn_round_trip_ns, dtype=float) / 1e6, first),
            'rejected_commands': self.rejected,
            'bearings_dropped': self.dropper.dropped,
            'replan_hold': self.replan_hold.as_dict(),
        }
        if self.result_path:
            Path(self.result_path).write_text(json.dumps(result, indent=2) + '\n')
        self.get_logger().info(f"run ended ({result['reason']}) at step {self.world.k}")
        for pub in (self.truth_agents_pub, self.truth_load_pub):
            pub.wait_for_all_acked(Duration(seconds=2.0))
        raise SystemExit(0)


def main(args: list[str] | None = None) -> None:
    """Run the sim until the run ends."""
    run_node('sim', SimNode, args, executor=DirectExecutor)


if __name__ == '__main__':
    main()
