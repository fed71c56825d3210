"""The ``agent`` node: one robot of the swarm (Sec. III and Algorithm 1), one process each.

``ros2 run swarm_agent agent --ros-args -p agent_id:=3 -p scenario:=/path/fig5.yaml
-p use_sim_time:=true``

Subscribes to its own measurements from the sim (``odom_step``, ``bearings``, and for the
anchor agent ``fix`` where the scenario has a position fix), its turn
(``turn``), the other agents' shared estimates and the plan; publishes ONLY its own estimate
(``estimate``) and, on its turn, its commanded step (``cmd_step``); after peers died, it asks
the planner for a plan without them (``/planner/replan_request``). It never reads the truth.
All the work is in :class:`swarm_agent.core.AgentCore`, :class:`swarm_agent.sync.StepSync`
and :mod:`swarm_agent.faults`; this node converts messages, validates them and calls them.
The decision of a step is made as soon as its inputs are complete (the update of t_k done,
no fault in play), before the turn comes, and the turn is answered with it; the result file
reports the decisions' and the turns' durations (``decision_ms``, ``turn_ms``).
``estimator`` chooses the cooperative localization (:data:`swarm_agent.core.ESTIMATORS`).

Faults (issue 7)
----------------
- Every message is validated (:mod:`swarm_msgs_py.convert`), and a peer's estimate must also
  pass a Mahalanobis gate (``gate_chi2``, :class:`swarm_agent.faults.MahalanobisGate`). A
  rejected message is dropped and counted by cause (topic, field, kind of fault); each cause
  is logged once when it first happens, the counts in one summary line at most every
  ``report_period`` seconds and in the result file.
- Liveness: the update of a time-step waits at most ``liveness_timeout`` seconds (wall
  clock, from when the step has begun) for the peers' estimates and its bearings; then the
  late peers are *lost* (one never heard from, at start-up, only after
  :data:`STARTUP_FACTOR` deadlines): no longer waited for, their newest estimate
  used with its covariance grown by (age epsilon)^2 (:func:`swarm_agent.faults.aged`), until
  they are heard again; missing bearings skip the update
  (:meth:`swarm_agent.sync.StepSync.expire`).
- The swarm waits for a peer that stays lost: while a peer (not dead) has been lost for
  ``hold_when_lost`` time-steps or more, the agent holds still (zero steps), so that nobody
  drags the load against an agent whose whereabouts nobody knows; a message lost now and
  then (``drop``) costs no hold. 0 never holds.
- A peer that vanishes from the bearings has died (:mod:`swarm_planner.degraded`): the agent
  carries on in the mechanism without it (:class:`swarm_agent.faults.Takeover`), holds still
  until the planner's re-plan for the agents left arrives, and asks for it (one whose belief
  cannot settle the load on the agents left, *stranded*, asks nothing and, when the re-plan
  comes, believes its start: :class:`~swarm_agent.faults.Takeover`'s ``plans``). A re-plan that
  leaves this agent out, alive (the planner's ``spare_policy`` ``retire``), retires it: it
  lets go of its rod and stands still for good (the sim takes it out of the mechanism and its
  beacon goes dark, so the others carry on without it as without a dead agent).
- A swarm that makes no progress on its plan for ``stall_turns`` turns (default
  :data:`swarm_agent.core.STALL_TURNS`; by the shared estimates) has stalled: the agent asks
  for a plan from where it stands (a stall request, :class:`swarm_agent.faults.StallWatch`;
  the sim holds its clock until the answer); the answer under the planner's
  ``spare_policy`` ``retire_on_stall`` retires a spare, or, with none left, is a plan for
  the same agents, which replaces the one they are on; stalled on that one too, it asks
  again, up to :data:`swarm_planner.degraded.STALL_ROUNDS` times per set of dead agents. With
  ``spare_turns`` >= 0 (the default :data:`swarm_agent.faults.SPARE_TURNS`, 60; -1: never)
  a swarm reduced by a fault with a spare left asks the same once it has taken that many
  turns on its plan: the spare is retired (if a plan without it is found) while the swarm
  still goes well.
- Injected faults: ``silence`` (``STEP+STEPS``: the radio is cut off for those time-steps;
  the agent's estimates stamped then do not go out and the peers' do not come in; with
  ``silent_hold`` (default) the agent holds still while it hears nobody, a fail-safe that
  keeps the peers' last estimate of it true; otherwise it goes on stepping on a stale
  belief) and
  ``drop_probability`` (each outgoing estimate is lost with that probability, from a
  generator seeded by ``seed`` and the agent id, :class:`swarm_agent.faults.Dropper`).
- ``result_path``: on shutdown, a JSON file of what happened (rejections by cause, peers
  lost and found, deaths, re-plans, estimates silenced or dropped).
"""

from __future__ import annotations

import json
import re
import time
from collections import Counter
from functools import partial
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, UInt64

from swarm_msgs_py import convert, topics
from swarm_msgs_py.executor import DirectExecutor
from swarm_msgs_py.node_main import run_node
from swarm_msgs_py.scenario import load_scenario
from swarm_msgs_py.types import (AgentEstimate, Bearings, ContractError, PlanarStep,
                                 STEP_PERIOD_NS)
from swarm_planner.degraded import DegradedError, live_agents, plan_from_msg, request_to_msg

from .core import AgentCore, DEFAULT_ESTIMATOR, ESTIMATORS, STALL_TURNS
from .faults import (aged, Dropper, GATE_CHI2, MahalanobisGate, SPARE_TURNS, StallWatch,
                     Takeover)
from .sync import StepSync

#: Default liveness deadline [s of wall time]: far above an estimate's latency (about a
#: millisecond, tens under load, a second or more for a process starved of CPU on a loaded
#: machine), so that it only fires for what is really lost.
LIVENESS_TIMEOUT = 2.0
#: A peer never heard from (at start-up) is lost only after this many liveness deadlines.
STARTUP_FACTOR = 5.0
_SILENCE = re.compile(r'^(\d+)\+(\d+)$')
_NUMBER = re.compile(r'[-+]?\d[\d.]*(e[-+]?\d+)?')


def percentiles_ms(durations_ns: list[int]) -> dict[str, float | None]:
    """Return p50 and p99 of durations given in ns, in ms (None when there are none)."""
    return {f'p{q}': float(np.percentile(durations_ns, q)) / 1e6 if durations_ns else None
            for q in (50, 99)}


def rejection_cause(topic: str, err: ContractError) -> str:
    """Return the cause a rejection is counted under: topic, field and the kind of fault.

    The kind is the reason without its parenthesised details and with numbers as ``#``, so
    that, say, every unknown agent id or every non-PSD covariance is one cause.
    """
    kind = _NUMBER.sub('#', err.reason.split(' (')[0]).strip()
    return f'{topic}: {err.field}: {kind}'


class AgentNode(Node):
    """One agent: EKF on its measurements, shares its estimate, steps on its turn."""

    def __init__(self, **kwargs) -> None:
        super().__init__('agent', **kwargs)
        self.declare_parameter('agent_id', -1)
        self.declare_parameter('scenario', '')
        self.declare_parameter('seed', 0)
        self.declare_parameter('estimator', DEFAULT_ESTIMATOR)
        self.declare_parameter('liveness_timeout', LIVENESS_TIMEOUT)
        self.declare_parameter('gate_chi2', GATE_CHI2)
        self.declare_parameter('report_period', 5.0)
        self.declare_parameter('silence', '')
        self.declare_parameter('silent_hold', True)
        self.declare_parameter('hold_when_lost', 3)
        self.declare_parameter('drop_probability', 0.0)
        self.declare_parameter('result_path', '')
        self.declare_parameter('stall_turns', STALL_TURNS)
        self.declare_parameter('spare_turns', -1 if SPARE_TURNS is None else SPARE_TURNS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.liveness_timeout = self._positive('liveness_timeout')
        self.report_period = self._positive('report_period')
        gate = self._positive('gate_chi2')
        self.silence = self._silence_window(self.get_parameter('silence').value)
        self.silent_hold = bool(self.get_parameter('silent_hold').value)
        self.hold_when_lost = int(self.get_parameter('hold_when_lost').value)
        if self.hold_when_lost < 0:
            raise ValueError(f'parameter hold_when_lost: must be >= 0 steps, got '
                             f'{self.hold_when_lost}')
        self.lost_since: dict[int, int] = {}   # peer -> the step it was lost at
        self.unsent: list[list[float]] = []   # [step, x, y, Pxx, Pxy, Pyy] not shared
        self.turn_ns: list[int] = []          # each turn: inputs complete -> command out
        self.decide_ns: list[int] = []        # each decision (at the turn or before it)
        self._early: tuple[int, dict, PlanarStep] | None = None   # (t_k, peers, command)
        drop = self.get_parameter('drop_probability').value
        if not 0.0 <= drop < 1.0:
            raise ValueError(f'parameter drop_probability: must be in [0, 1), got {drop}')
        self.result_path = self.get_parameter('result_path').value
        seed = self.get_parameter('seed').value
        if seed < 0:
            raise ValueError(f'parameter seed: must be >= 0, got {seed}')
        scenario_path = self.get_parameter('scenario').value
        if not scenario_path:
            raise ValueError('parameter scenario: give the path of a scenario file')
        scenario = load_scenario(Path(scenario_path))
        agent_id = self.get_parameter('agent_id').value
        if not 0 <= agent_id < scenario.n_agents:
            raise ValueError(f'parameter agent_id: {agent_id} is not an agent of '
                             f'{scenario.name} (0..{scenario.n_agents - 1})')
        self.agent_id = agent_id
        self.n_agents = scenario.n_agents
        self.seed = seed
        estimator = self.get_parameter('estimator').value
        if estimator not in ESTIMATORS:
            raise ValueError(f'parameter estimator: must be one of {", ".join(ESTIMATORS)}, '
                             f'got {estimator!r}')
        stall_turns = self.get_parameter('stall_turns').value
        if not stall_turns >= 1:
            raise ValueError(f'parameter stall_turns: must be >= 1, got {stall_turns}')
        spare_turns = self.get_parameter('spare_turns').value
        if not spare_turns >= -1:
            raise ValueError(f'parameter spare_turns: must be >= 0, or -1 for never, got '
                             f'{spare_turns}')
        self.core = AgentCore(agent_id, scenario, seed=seed, estimator=estimator,
                              stall_turns=stall_turns)
        self.sync = StepSync(agent_id, scenario.n_agents, fixes=self.core.receives_fix)
        self.gate = MahalanobisGate(self.core.belief.agents, scenario.limits.step, gate)
        self.dropper = Dropper(drop, seed, agent_id)
        self.rejected: Counter[str] = Counter()
        self._reported: dict[str, int] = {}
        self._last_report = time.monotonic()
        self.events: list[dict] = []        # peers lost, found, dead; re-plans
        self.counts: Counter[str] = Counter()   # estimates silenced, dropped, cut off
        self.takeover: Takeover | None = None
        self.stall_watch = StallWatch(self.agent_id,
                                      None if spare_turns < 0 else spare_turns)
        self.stranded = ''                  # why this agent can no longer carry, if it cannot
        self.retired = ''                   # why a re-plan left this agent out, if it did
        self._retired_peers: set[int] = set()   # peers that a re-plan left out
        self._replans: dict[tuple[int, ...], object] = {}   # re-plans heard, by live set
        self._reserves: dict[tuple[int, ...], tuple[int, ...]] = {}   # and their reserves
        self._waiting: tuple[int, float] | None = None   # (t_k, since) of an overdue update

        i = agent_id
        # Without rclpy's default event handlers: see topics.LOCKSTEP_PUBLISHER_EVENTS.
        advertise = partial(self.create_publisher,
                            event_callbacks=topics.LOCKSTEP_PUBLISHER_EVENTS)
        subscribe = partial(self.create_subscription,
                            event_callbacks=topics.LOCKSTEP_SUBSCRIPTION_EVENTS)
        self.estimate_pub = advertise(Odometry, topics.estimate_topic(i),
                                      topics.ESTIMATE_DURABLE_QOS)
        self.command_pub = advertise(Vector3Stamped, topics.command_topic(i),
                                     topics.COMMAND_DURABLE_QOS)
        subscribe(Vector3Stamped, topics.odom_step_topic(i), self._on_odometry,
                  topics.MEASUREMENT_QOS)
        subscribe(JointState, topics.bearings_topic(i), self._on_bearings, topics.MEASUREMENT_QOS)
        if self.core.receives_fix:
            subscribe(PointStamped, topics.fix_topic(i), self._on_fix, topics.MEASUREMENT_QOS)
        subscribe(UInt64, topics.turn_topic(i), self._on_turn, topics.COMMAND_QOS)
        subscribe(Float64MultiArray, topics.WAYPOINTS, self._on_waypoints, topics.LATCHED_QOS)
        subscribe(Float64MultiArray, topics.REPLAN, self._on_replan, topics.LATCHED_QOS)
        self.replan_pub = advertise(Float64MultiArray, topics.REPLAN_REQUEST,
                                    topics.REPLAN_REQUEST_QOS)
        for j in range(scenario.n_agents):
            if j != i:
                subscribe(Odometry, topics.estimate_topic(j),
                          lambda msg, j=j: self._on_peer_estimate(msg, j),
                          topics.ESTIMATE_DURABLE_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(min(0.05, self.liveness_timeout / 4.0), self._check_deadline,
                          clock=steady)
        self.get_logger().info(f'agent {i} of {scenario.name} ready ({scenario.n_agents} '
                               'agents)')

    def _positive(self, name: str) -> float:
        value = float(self.get_parameter(name).value)
        if not value > 0.0:
            raise ValueError(f'parameter {name}: must be > 0, got {value}')
        return value

    @staticmethod
    def _silence_window(text: str) -> tuple[int, int] | None:
        """Parse ``silence`` = ``STEP+STEPS`` into [t_first, t_end) [ns], or None."""
        if not text:
            return None
        m = _SILENCE.match(text.strip())
        if not m or int(m.group(2)) < 1:
            raise ValueError(f'parameter silence: expected STEP+STEPS (STEPS >= 1), got '
                             f'{text!r}')
        first = int(m.group(1))
        return first * STEP_PERIOD_NS, (first + int(m.group(2))) * STEP_PERIOD_NS

    def _cut_off(self, stamp_ns: int) -> bool:
        """Tell whether the radio is cut off at t = ``stamp_ns`` (the ``silence`` fault)."""
        return self.silence is not None and self.silence[0] <= stamp_ns < self.silence[1]

    # --- callbacks: convert, validate, hand over -------------------------------------------

    def _on_odometry(self, msg: Vector3Stamped) -> None:
        try:
            self.sync.add_odometry(convert.step_from_msg(msg, self.agent_id,
                                                         allow_release=False))
        except ContractError as err:
            self._reject('odom_step', err)
            return
        self._advance()

    def _on_fix(self, msg: PointStamped) -> None:
        try:
            self.sync.add_fix(convert.fix_from_msg(msg, self.agent_id))
        except ContractError as err:
            self._reject('fix', err)
            return
        self._advance()

    def _on_bearings(self, msg: JointState) -> None:
        try:
            bearings = convert.bearings_from_msg(msg, self.agent_id, self.n_agents)
        except ContractError as err:
            self._reject('bearings', err)
            return
        self._notice_deaths(bearings)
        self.sync.add_bearings(bearings)
        self._advance()

    def _on_peer_estimate(self, msg: Odometry, topic_agent: int) -> None:
        try:
            estimate = convert.estimate_from_msg(msg, self.n_agents)
        except ContractError as err:
            self._reject('estimate', err)
            return
        if estimate.agent_id != topic_agent:
            self._reject('estimate', ContractError(
                'child_frame_id', f'agent {estimate.agent_id} on the topic of agent '
                f'{topic_agent}'))
            return
        if self._cut_off(estimate.stamp_ns):
            self.counts['estimates_cut_off'] += 1
            return
        d2 = self.gate.check(estimate)
        if d2 is not None:
            self._reject('estimate', ContractError(
                'pose.pose.position', f'outside the Mahalanobis gate (d^2 = {d2:.3g} > '
                f'{self.gate.threshold:g}) of agent {estimate.agent_id}'))
            return
        if self.sync.mark_alive(estimate.agent_id):
            self.lost_since.pop(estimate.agent_id, None)
            self._event('found', estimate.agent_id, estimate.stamp_ns // STEP_PERIOD_NS)
        self.sync.add_peer_estimate(estimate)
        self._advance()

    def _on_turn(self, msg: UInt64) -> None:
        self.sync.add_turn(int(msg.data))
        self._advance()

    def _on_waypoints(self, msg: Float64MultiArray) -> None:
        try:
            self.core.set_plan(convert.waypoints_from_msg(msg, self.n_agents))
        except ContractError as err:
            self._reject('waypoints', err)
            return
        self.get_logger().info(f'plan received: {len(msg.data) // (5 * self.n_agents)} '
                               'way-points')
        self._advance()

    def _on_replan(self, msg: Float64MultiArray) -> None:
        try:
            live, waypoints, reserve = plan_from_msg(msg, self.n_agents)
        except ContractError as err:
            self._reject('replan', err)
            return
        self._replans[live] = waypoints
        self._reserves[live] = reserve
        self._recover(live)
        now = set(range(self.n_agents)) if self.takeover is None else set(self.takeover.live)
        if set(live) < now:
            out = now - set(live)
            self._retired_peers |= out - {self.agent_id}
            if self.agent_id in out and not self.retired:
                self.retired = f're-plan for agents {list(live)}'
                self._event('retired', None)
                self.get_logger().warning(f'retired by the {self.retired}: letting go of the '
                                          'rod, standing still')
        self._offer_replan(live)
        self._advance()

    # --- faults: deaths, deadlines ---------------------------------------------------------

    def _recover(self, live: tuple[int, ...]) -> None:
        """Take the plan for the agents left if stranded, believing the plan's start."""
        if not self.stranded or self.retired or live != tuple(
                live_agents(self.n_agents, self.sync.dead)):
            return
        try:
            self.takeover = Takeover(self.core, self.sync.dead, self.seed, self.takeover,
                                     self._replans)
        except DegradedError:
            return
        self.get_logger().warning(f'carrying on from the re-plan\'s start (stranded: '
                                  f'{self.stranded})')
        self.stranded = ''
        self._event('recovered', None)

    def _notice_deaths(self, bearings: Bearings) -> None:
        """Peers absent from the bearings are dead (their beacons went dark): carry on."""
        seen = set(bearings.peer_ids.tolist())
        gone = set(range(self.n_agents)) - seen - {self.agent_id} - self.sync.dead
        if not gone:
            return
        self.sync.mark_dead(gone)
        for j in gone:
            self.lost_since.pop(j, None)
        step = bearings.stamp_ns // STEP_PERIOD_NS
        for j in sorted(gone):
            self._event('retired' if j in self._retired_peers else 'dead', j, step)
        why = 'retired' if set(gone) <= self._retired_peers else 'they died'
        self.get_logger().warning(f'agents {sorted(gone)} vanished from the bearings at step '
                                  f'{step} ({why}); carrying on without '
                                  f'{sorted(self.sync.dead)}')
        if self.stranded or self.retired:
            return
        try:
            self.takeover = Takeover(self.core, self.sync.dead, self.seed, self.takeover,
                                     self._replans)
        except DegradedError as err:
            # It holds still (its last takeover kept) until a plan for the agents left
            # comes: then it believes the plan's start (_recover).
            self.stranded = str(err)
            self.get_logger().error(f'cannot carry on: {err}; holding still')
            return
        self.replan_pub.publish(request_to_msg(self.takeover.request))
        self._event('replan_requested', None, step, dead=list(self.takeover.dead))
        self._offer_replan()

    def _offer_replan(self, newest: tuple[int, ...] | None = None) -> None:
        """Take the re-plan for the agents that carry now, if it has come.

        ``newest``: the agents of the plan that just came. A plan for exactly the agents that
        carry now replaces the one they are on (a stall's, planned from where they stand when
        no spare is left to retire).
        """
        if self.stranded or self.retired:
            return
        whole = self.takeover is None
        live = tuple(range(self.n_agents)) if whole else self.takeover.live
        if (whole or self.takeover.has_plan()) and newest != live:
            return
        waypoints = self._replans.get(live)
        if waypoints is None:
            return
        if whole:
            self.core.set_plan(waypoints, self._reserves[live])
        elif not self.takeover.offer(live, waypoints, self._reserves[live]):
            return
        self._event('replan_received', None, self.sync.predicted // STEP_PERIOD_NS
                    if self.sync.predicted is not None else 0,
                    waypoints=len(waypoints.configurations),
                    reserve=list(self._reserves[live]))
        self.get_logger().info(f're-plan received for agents {list(live)}: '
                               f'{len(waypoints.configurations)} way-points'
                               + (f', reserve {list(self._reserves[live])}'
                                  if self._reserves[live] else ''))

    def _check_deadline(self) -> None:
        """Steady timer: expire an update that waited longer than ``liveness_timeout``."""
        self._report_rejections()
        t = self.sync.pending()
        began = t is not None and (self.sync.begun(t)
                                   or self.get_clock().now().nanoseconds > t)
        if not began:
            self._waiting = None
            return
        now = time.monotonic()
        if self._waiting is None or self._waiting[0] != t:
            self._waiting = (t, now)
            return
        waited = now - self._waiting[1]
        if waited < self.liveness_timeout:
            return
        unheard = waited >= STARTUP_FACTOR * self.liveness_timeout
        lost, skipped = self.sync.expire(t, unheard)
        if not (lost or skipped):
            return   # only peers never heard from are missing: wait on, up to the longer limit
        self._waiting = None
        step = t // STEP_PERIOD_NS
        for j in sorted(lost):
            self.lost_since[j] = step
            self._event('lost', j, step)
        if lost:
            self.get_logger().warning(f'step {step}: no estimate from agents {sorted(lost)} '
                                      f'within {self.liveness_timeout:g} s: lost until heard '
                                      'again')
        if skipped:
            self.get_logger().warning(f'step {step}: bearings lost: update skipped',
                                      throttle_duration_sec=5.0)
        self._advance()

    def _event(self, kind: str, peer: int | None, step: int | None = None, **more) -> None:
        if step is None:
            step = (self.sync.predicted or 0) // STEP_PERIOD_NS
        self.events.append({'event': kind, 'peer': peer, 'step': int(step), **more})

    # --- the lockstep ----------------------------------------------------------------------

    def _advance(self) -> None:
        """Run every stage whose inputs are complete, in the order of the protocol."""
        while True:
            prediction = self.sync.next_prediction()
            if prediction is not None:
                self._share(self.core.predict(*prediction))
                continue
            update = self.sync.next_update()
            if update is not None:
                bearings, peers = update
                eps = self.core.scenario.limits.step
                self.core.update(bearings, {j: aged(e, bearings.stamp_ns, eps)
                                            for j, e in peers.items()
                                            if j not in self.sync.dead})
                if self._may_decide_early():
                    self._early = (bearings.stamp_ns, peers,
                                   self._decide(peers, bearings.stamp_ns))
                continue
            turn = self.sync.next_turn() if self.core.has_plan() else None
            if turn is not None:
                stamp, peers = turn
                tic = time.perf_counter_ns()
                early, self._early = self._early, None
                if early is not None and early[0] == stamp:
                    if early[1].keys() != peers.keys() or any(
                            early[1][j] is not e for j, e in peers.items()):
                        self.counts['early_decisions_stale'] += 1
                    self.counts['early_decisions'] += 1
                    command = early[2]
                else:
                    command = self._decide(peers, stamp)
                self.command_pub.publish(convert.step_to_msg(command))
                self.turn_ns.append(time.perf_counter_ns() - tic)
                continue
            return

    def _may_decide_early(self) -> bool:
        """Tell whether this step's decision can be made now, before the turn comes.

        Its inputs are complete once the update of t_k is done: the agent decides from the
        peers' estimates of t_k and its own (Algorithm 1), and nothing that arrives before
        its turn changes them while no fault is in play (no peer lost or dead, no silence,
        a plan and no re-plan), so the decision is the same whenever it is made. Deciding
        early takes it off the turn's path: the turn is then answered at once.
        """
        return (self.core.has_plan() and self.takeover is None and not self.stranded
                and not self.lost_since and not self.sync.dead and self.silence is None
                and len(self.sync.live) == self.n_agents - 1)

    def _decide(self, peers: dict[int, AgentEstimate], stamp_ns: int) -> PlanarStep:
        tic = time.perf_counter_ns()
        command = self._step(peers, stamp_ns)
        self.decide_ns.append(time.perf_counter_ns() - tic)
        return command

    def _share(self, estimate: AgentEstimate) -> None:
        """Publish the prediction, unless the radio is cut off or the network loses it."""
        if self._cut_off(estimate.stamp_ns):
            self.counts['estimates_silenced'] += 1
            P = estimate.covariance
            self.unsent.append([estimate.stamp_ns // STEP_PERIOD_NS, *estimate.position.tolist(),
                                P[0, 0], P[0, 1], P[1, 1]])
        elif self.dropper.drop():
            self.counts['estimates_dropped'] += 1
        else:
            self.estimate_pub.publish(convert.estimate_to_msg(estimate))

    def _step(self, peers: dict[int, AgentEstimate], stamp_ns: int) -> PlanarStep:
        """Return this turn's command: the full swarm's step, the reduced one's, or none.

        None (zero, holding its rod) when stranded or retired (the sim has released its
        rod then), cut off with ``silent_hold``, or while a
        peer has been lost for ``hold_when_lost`` steps. ``release`` says whether the step
        lets go of the rod first (Algorithm 1's release, eta > 6).
        """
        hold = PlanarStep(self.agent_id, np.zeros(2), stamp_ns)
        if self.stranded or self.retired or (self.silent_hold and self._cut_off(stamp_ns)):
            return hold
        k = stamp_ns // STEP_PERIOD_NS
        if self.hold_when_lost and any(k - since >= self.hold_when_lost
                                       for since in self.lost_since.values()):
            self.counts['turns_held'] += 1
            return hold
        core = self.core if self.takeover is None else self.takeover.core
        delta = self.core.turn(peers) if self.takeover is None else self.takeover.turn(peers)
        stall = self.stall_watch.request(self.core, self.takeover)
        if stall is not None:
            self.replan_pub.publish(request_to_msg(stall))
            why = self.stall_watch.asked[stall.dead]
            self._event('stall_requested', None, k, dead=list(stall.dead), why=why,
                        round=stall.stalled)
            self.get_logger().warning(
                f'step {k}: ' + (f'no progress on the plan for {self.core.stall_turns} turns: '
                                 f'asking for a plan from here (round {stall.stalled})'
                                 if why == 'stalled' else
                                 f'{self.stall_watch.spare_turns} turns on the plan with a '
                                 'spare: asking for a plan without it'))
        return PlanarStep(self.agent_id, delta, stamp_ns, release=core.last_release)

    def _reject(self, topic: str, err: ContractError) -> None:
        """Drop a message and count it by cause; log a cause once, when it first happens."""
        cause = rejection_cause(topic, err)
        self.rejected[cause] += 1
        if self.rejected[cause] == 1:
            self.get_logger().warning(f'rejected a message on {cause} ({err.reason}); further '
                                      'ones are counted, not logged')

    def _report_rejections(self, final: bool = False) -> None:
        """Log the rejection counts that changed, at most once per ``report_period``."""
        now = time.monotonic()
        if not final and now - self._last_report < self.report_period:
            return
        self._last_report = now
        changed = {c: n for c, n in self.rejected.items() if self._reported.get(c) != n}
        if changed or (final and self.rejected):
            counts = '; '.join(f'{c}: {n}' for c, n in sorted(self.rejected.items()))
            self.get_logger().info(f'rejections so far: {counts}')
            self._reported = dict(self.rejected)

    def result(self) -> dict:
        """Return what happened to this agent (the result file's content)."""
        return {
            'agent_id': self.agent_id,
            'rejected': dict(sorted(self.rejected.items())),
            'events': self.events,
            'dead': sorted(self.sync.dead),
            'lost_now': sorted(set(range(self.n_agents)) - self.sync.live - self.sync.dead
                               - {self.agent_id}),
            'stranded': self.stranded,
            'retired': self.retired,
            'replanned': self.takeover is not None and self.takeover.has_plan(),
            'updates_skipped': self.sync.skipped,
            'unshared_estimates': self.unsent,
            'turn_ms': percentiles_ms(self.turn_ns),
            'decision_ms': percentiles_ms(self.decide_ns),
            **dict(sorted(self.counts.items())),
        }

    def write_result(self) -> None:
        """Log the final counts and write ``result_path`` (if set)."""
        self._report_rejections(final=True)
        if self.result_path:
            Path(self.result_path).write_text(json.dumps(self.result(), indent=2) + '\n')

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name in ('liveness_timeout', 'report_period'):
                if not isinstance(p.value, float) or not p.value > 0.0:
                    return SetParametersResult(successful=False,
                                               reason=f'{p.name} must be a float > 0 [s]')
                continue
            if p.name != 'use_sim_time':
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} is fixed for the life of the node')
        for p in params:
            if p.name == 'liveness_timeout':
                self.liveness_timeout = p.value
            elif p.name == 'report_period':
                self.report_period = p.value
        return SetParametersResult(successful=True)


def main(args: list[str] | None = None) -> None:
    """Run one agent node until shutdown."""
    run_node('agent', AgentNode, args, executor=DirectExecutor, finish=AgentNode.write_result)


if __name__ == '__main__':
    main()
