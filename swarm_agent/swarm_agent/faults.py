"""What one agent does about faults (issue 7): gate, stale estimates, dead peers.

A gate on the peers' estimates, stale estimates, and carrying on without peers that died.
Pure Python and numpy, no rclpy.

- :class:`MahalanobisGate`: a peer moves at most epsilon per time-step (Sec. V-B), so its
  shared estimate at t_k lies near its previous one; an estimate outside the gate (a lying
  or broken publisher, a far-off position) is rejected before it reaches the filter.
- :func:`aged`: the newest estimate of a peer that is lost (silent, or its message dropped)
  is older than the instant it is used for; the peer may have moved up to epsilon per step
  since, so its covariance is inflated by (age * epsilon)^2 I before the update weighs it
  (Eq. 4 weighs a peer by its covariance). A peer cut off for long thus stops counting.
- :class:`Takeover`: once peers are dead (:mod:`swarm_planner.degraded`: they let go of
  their rods and their beacons went dark, so they vanish from the agent's bearings), the
  agent plans and steps in the reduced mechanism: the same :class:`~swarm_agent.core.
  AgentCore` code over the scenario without them, its own position taken from the agent's
  one filter (the full core's estimate). It holds still until the planner's re-plan for
  exactly that set of agents arrives.
- :class:`StallWatch`: when the agent counts the swarm stalled on its plan
  (:attr:`~swarm_agent.core.AgentCore.stalled`), it asks the planner, for its set of dead
  agents, for a plan from where the swarm stands (:attr:`~swarm_planner.degraded.
  ReplanRequest.stalled`). A plan that retires a spare reaches it as a retirement does; with
  no spare left, the plan is for the same agents and replaces theirs (:meth:`Takeover.offer`),
  and a swarm that stalls on it asks again, up to :data:`~swarm_planner.degraded.
  STALL_ROUNDS` times per set.
"""

from __future__ import annotations

import bisect
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from swarm_msgs_py.types import (AgentEstimate, CARRYING_AGENTS, Configuration, LoadPose,
                                 Scenario, STEP_PERIOD_NS, Waypoints)
from swarm_planner.cspace import MoveError
from swarm_planner.degraded import (DegradedError, fit_pose, live_agents, reduce, ReplanRequest,
                                    STALL_ROUNDS, without_agents)

from .core import AgentCore, INITIAL_SIGMA

#: Default gate: a squared Mahalanobis distance above this rejects a peer's estimate. For a
#: genuine estimate d^2 is chi^2 with 2 degrees of freedom at most (the motion bound is a
#: worst case), P(d^2 > 30) = exp(-15) = 3e-7: about one false rejection in 10^7 messages.
GATE_CHI2 = 30.0


class MahalanobisGate:
    """Gate each peer's shared estimate against its previous accepted one.

    For a peer's estimate (x, P) at t_k and its newest accepted one (x', P') at t_k' <= t_k,
    the gate is

        d^2 = (x - x')^T (P + P' + ((k - k') epsilon)^2 I)^{-1} (x - x') <= threshold,

    the peer having moved at most epsilon per step. Before any message the reference is the
    peer's start position (known at deployment, :class:`~swarm_agent.core.AgentCore`'s
    belief) with the deployment's covariance.

    Parameters
    ----------
    starts : ndarray, shape (N, 2)
        The agents' start positions [m].
    step : float
        epsilon [m].
    threshold : float
        The gate on d^2 (default :data:`GATE_CHI2`).
    """

    #: How many accepted estimates per peer are kept as references.
    KEEP = 8

    def __init__(self, starts: NDArray[np.float64], step: float,
                 threshold: float = GATE_CHI2) -> None:
        if not threshold > 0.0:
            raise ValueError(f'gate threshold must be > 0, got {threshold}')
        self.step = float(step)
        self.threshold = float(threshold)
        P0 = INITIAL_SIGMA ** 2 * np.eye(2)
        self._ref: dict[int, list[tuple[int, NDArray[np.float64], NDArray[np.float64]]]] = {
            j: [(0, np.asarray(x, dtype=float), P0)] for j, x in enumerate(starts)}

    def distance2(self, e: AgentEstimate) -> float:
        """Return d^2 of ``e`` against its peer's newest accepted estimate not after it."""
        refs = self._ref.setdefault(e.agent_id, [])
        if not refs:
            return 0.0
        at = bisect.bisect_right([s for s, _, _ in refs], e.stamp_ns) - 1
        stamp, x, P = refs[max(at, 0)]
        steps = abs(e.stamp_ns - stamp) / STEP_PERIOD_NS
        S = e.covariance + P + (steps * self.step) ** 2 * np.eye(2)
        d = e.position - x
        try:
            return float(d @ np.linalg.solve(S, d))
        except np.linalg.LinAlgError:
            return float('inf') if np.any(d) else 0.0

    def check(self, e: AgentEstimate) -> float | None:
        """Return None and remember ``e`` if it passes the gate, else its d^2."""
        d2 = self.distance2(e)
        if not d2 <= self.threshold:
            return d2
        refs = self._ref.setdefault(e.agent_id, [])
        stamps = [s for s, _, _ in refs]
        at = bisect.bisect_left(stamps, e.stamp_ns)
        if at < len(refs) and stamps[at] == e.stamp_ns:
            refs[at] = (e.stamp_ns, e.position, e.covariance)
        else:
            refs.insert(at, (e.stamp_ns, e.position, e.covariance))
        del refs[:-self.KEEP]
        return None


def aged(estimate: AgentEstimate, stamp_ns: int, step: float) -> AgentEstimate:
    """Return ``estimate`` as a statement about t = ``stamp_ns``: covariance + (age eps)^2 I.

    An estimate of the instant itself is returned unchanged (the same object).
    """
    if estimate.stamp_ns >= stamp_ns:
        return estimate
    age = (stamp_ns - estimate.stamp_ns) / STEP_PERIOD_NS
    return AgentEstimate(estimate.agent_id, estimate.position,
                         estimate.covariance + (age * step) ** 2 * np.eye(2),
                         estimate.stamp_ns)


class Dropper:
    """Decide, message by message, whether a lossy link loses it (the ``drop:P`` fault).

    Parameters
    ----------
    probability : float
        P in [0, 1); 0 never drops and draws nothing.
    seed : int
        The run's seed.
    stream : int
        Which publisher this is (an agent's id; the sim uses N): every publisher draws from
        its own generator, so the losses do not depend on the order of events.
    """

    def __init__(self, probability: float, seed: int, stream: int) -> None:
        if not 0.0 <= probability < 1.0:
            raise ValueError(f'drop probability must be in [0, 1), got {probability}')
        self.probability = float(probability)
        self.rng = np.random.default_rng([seed, stream, 0xD40])
        self.dropped = 0
        self.sent = 0

    def drop(self) -> bool:
        """Return True if this message is lost (both outcomes are counted)."""
        lost = self.probability > 0.0 and bool(self.rng.random() < self.probability)
        self.dropped += lost
        self.sent += not lost
        return lost


class Takeover:
    """Agent i's planning and steps without the dead agents (:mod:`swarm_planner.degraded`).

    Parameters
    ----------
    core : AgentCore
        The agent's core in the full swarm; its filter stays the agent's filter (it keeps
        predicting and updating; this class only plans and steps).
    dead : iterable of int
        The dead peers.
    seed : int
    previous : Takeover, optional
        The agent's takeover after earlier deaths (its belief is the newer one).
    plans : dict, optional
        The re-plans heard so far, by the agents they are for. Agents that vanish because a
        plan retired them leave a swarm that has its plan already: if this agent's belief
        cannot settle the load on the agents left (its belief took another rod for free
        than the requester's did), it believes the plan's start instead, the requester's
        belief settled on exactly these agents (fig4, kill 2@40, seed 0: agent 1 stranded
        so after a stall's retirement, and the six stalled for want of it).

    Raises
    ------
    DegradedError
        The agents left cannot carry the load (fewer than six, or it cannot settle).
    """

    def __init__(self, core: AgentCore, dead: set[int] | frozenset[int], seed: int,
                 previous: Takeover | None = None,
                 plans: dict[tuple[int, ...], Waypoints] | None = None) -> None:
        self.full = core
        self.dead = tuple(sorted(dead))
        self.live = tuple(live_agents(core.n, self.dead))
        self.r = self.live.index(core.i)
        # Where everybody is now, by this agent's belief: the full core's until a first
        # death, then the previous reduced core's (the dead where they stopped).
        if previous is None:
            agents, pose = core.belief.agents.copy(), core.belief.pose()
        else:
            agents, pose = previous.agents_now(), previous.core.belief.pose()
        try:
            self._reduce(agents, pose, seed)
        except DegradedError:
            plan = (plans or {}).get(self.live)
            if plan is None:
                raise
            start = plan.configurations[0]
            agents = agents.copy()
            agents[list(self.live)] = start.agents
            pose = fit_pose(without_agents(core.scenario, self.dead, agents, pose).platform,
                            start)
            self._reduce(agents, pose, seed)
        self.request = ReplanRequest(core.i, self.dead, Configuration.from_pose(
            core.scenario.platform, pose, agents))

    def _reduce(self, agents: NDArray[np.float64], pose: LoadPose, seed: int) -> None:
        """Make the reduced scenario and core from a belief of the whole swarm."""
        self.bodies = agents
        self.scenario: Scenario = reduce(self.full.scenario, self.dead, agents, pose)[0]
        try:
            self.core = AgentCore(self.r, self.scenario, seed, self.full.estimator,
                                  self.full.stall_turns)
        except MoveError as err:
            raise DegradedError(f'the load cannot settle on the agents left ({err})') from None

    def configuration(self) -> Configuration:
        """Return the believed configuration of the whole swarm (N agents, Eq. 5)."""
        return Configuration.from_pose(self.full.scenario.platform, self.core.belief.pose(),
                                       self.agents_now())

    def agents_now(self) -> NDArray[np.float64]:
        """Return every agent's position (N, 2) [m] by the belief; the dead where they died."""
        x = self.bodies.copy()
        x[list(self.live)] = self.core.belief.agents
        return x

    def offer(self, live: tuple[int, ...], waypoints: Waypoints,
              reserve: Sequence[int] = ()) -> bool:
        """Take a re-plan if it is for exactly the agents alive; tell whether it was taken.

        ``reserve``: the plan's reserve agents' ids. A later plan for the same agents (a
        stall's, with no spare left) replaces the first.
        """
        if tuple(live) != self.live or waypoints.n_agents != len(self.live):
            return False
        self.core.set_plan(waypoints, [self.live.index(j) for j in reserve])
        return True

    def has_plan(self) -> bool:
        """Tell whether the re-plan has arrived."""
        return self.core.has_plan()

    def turn(self, peers: dict[int, AgentEstimate]) -> NDArray[np.float64]:
        """Return this turn's step [m]: zero until the re-plan is here, then Algorithm 1's."""
        if not self.core.has_plan():
            return np.zeros(2)
        index = {j: r for r, j in enumerate(self.live)}
        reduced = {index[j]: AgentEstimate(index[j], e.position, e.covariance, e.stamp_ns)
                   for j, e in peers.items() if j in index}
        # One agent, one filter: its own position is the full core's estimate (given as the
        # reduced core's own entry, which its belief takes like a peer's).
        own = self.full.estimate()
        reduced[self.r] = AgentEstimate(self.r, own.position, own.covariance, own.stamp_ns)
        shared = self.full.shared
        self.core.shared = None if shared is None else AgentEstimate(
            self.r, shared.position, shared.covariance, shared.stamp_ns)
        return self.core.turn(reduced)


#: The default of :class:`StallWatch`'s ``spare_turns`` (the agent node's ``spare_turns``,
#: where -1 stands for None, never): a swarm reduced by a fault asks to retire a spare 60
#: turns into its plan. fig4 in-process, seeds 0-9 (docs/RESULTS.md, faults, "Session 21",
#: "Session 22"): one death (kill 2@40) 10 of 10 with it and the stall rounds (9 of 10
#: without them), against 2 of 10 till it stalls (session 17); oct8free, one death, 10 of
#: 10 (9 of 10 till it stalls);
#: without a fault no swarm is reduced and the ten runs are the same; two deaths 40 steps
#: apart are the same runs (the second death comes before the 60 turns).
SPARE_TURNS: int | None = 60


class StallWatch:
    """Agent i's stall requests, each after a plan came for the one before.

    At most :data:`~swarm_planner.degraded.STALL_ROUNDS` per set of dead agents (the empty
    set included).

    A stall request is sent when the agent counts the swarm stalled on its plan, or, with
    ``spare_turns``, when a swarm reduced by a fault with a spare (more than six agents
    left) has taken ``spare_turns`` turns on its plan: under the planner's
    ``spare_policy='retire_on_stall'`` either retires one spare: the spare has been a
    second death's stand-in while the plan after the first began, and six rigid carriers
    take the rest of the way. A retirement that finds no plan leaves the swarm on its plan
    with its spare, and the set's stall requests are then spent. A swarm that stalls again
    on a stall's plan for the same agents (no spare left) asks again from where it stands,
    the set's next round (:attr:`~swarm_planner.degraded.ReplanRequest.stalled`), up to
    :data:`~swarm_planner.degraded.STALL_ROUNDS`; a round whose request found no plan is the
    set's last. fig4, kill 2@40, W = 60: the retirement from mid-way was planned in 4 of 10
    seeds, and the load reached the goal in 6 of 10 (docs/RESULTS.md, faults, "Session
    19"); with the retiree one whose six admit a goal (:func:`swarm_planner.degraded.
    goal_keeping_retiree`) in 7 of 10 ("Session 20"); with the sides turned where none
    admits a goal (:func:`swarm_planner.degraded.turn_sides`) in 9 of 10, the default since
    ("Session 21", "Session 22"); with the stall rounds in 10 of 10 ("Session 22").

    Parameters
    ----------
    agent_id : int
    spare_turns : int, optional
        Turns on a reduced swarm's plan after which it asks to retire a spare (default
        :data:`SPARE_TURNS`; None: never, it asks only when it stalls).
    """

    def __init__(self, agent_id: int, spare_turns: int | None = SPARE_TURNS) -> None:
        if spare_turns is not None and (isinstance(spare_turns, bool)
                                        or int(spare_turns) != spare_turns or spare_turns < 0):
            raise ValueError(f'spare_turns must be a whole number >= 0 or None, got '
                             f'{spare_turns!r}')
        self.i = int(agent_id)
        self.spare_turns = None if spare_turns is None else int(spare_turns)
        #: Why this agent asked last, by the set of dead agents it asked for: ``'stalled'``
        #: or ``'spare_expired'`` (``spare_turns`` taken).
        self.asked: dict[tuple[int, ...], str] = {}
        #: The stall requests sent, by set, and the plans its core had taken at the last.
        self.rounds: dict[tuple[int, ...], int] = {}
        self._plans_at: dict[tuple[int, ...], int] = {}

    def request(self, full: AgentCore, takeover: Takeover | None) -> ReplanRequest | None:
        """Return the stall request to send now, or None.

        ``full`` is the agent's core in the whole swarm, ``takeover`` its takeover after
        deaths (or retirements), if any: whichever steps counts the stall.
        """
        mind = full if takeover is None else takeover.core
        dead = () if takeover is None else takeover.dead
        done = self.rounds.get(dead, 0)
        if done and (done >= STALL_ROUNDS or mind.plans_taken <= self._plans_at[dead]):
            return None     # the last round's plan has not come (or will not)
        if mind.stalled:
            self.asked[dead] = 'stalled'
        elif (not done and self.spare_turns is not None and takeover is not None
              and len(takeover.live) > CARRYING_AGENTS and takeover.has_plan()
              and mind.plan_turns >= self.spare_turns):
            self.asked[dead] = 'spare_expired'
        else:
            return None
        self.rounds[dead], self._plans_at[dead] = done + 1, mind.plans_taken
        configuration = full.configuration() if takeover is None else takeover.configuration()
        return ReplanRequest(self.i, dead, configuration, stalled=done + 1)
