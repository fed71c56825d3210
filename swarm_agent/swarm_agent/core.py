"""One agent's mind, without ROS: its filter, its belief of the configuration, its step.

:class:`AgentCore` is what the ``agent`` node runs and what the in-process runner runs, the
same code. Agent i

- **predicts** with its odometry step d_i (Eq. 1) and shares the result: the only thing it
  ever tells the others (Sec. II-B);
- **updates** with its bearings Z_i(k) against the peers' shared estimates (Sec. III);
- on its **turn**, forms its belief of the whole configuration from its own estimate and
  the peers' shared ones (the load complies with the agents' estimated motion through the
  constraint model, :class:`swarm_planner.cspace.CSpace`), advances to the next way-point
  when, by the shared estimates of the instant (its own shared one too, so that every agent
  decides on the same data), every agent stands on the current one, and takes Algorithm 1's step
  toward it (:meth:`swarm_planner.local_planner.LocalPlanner.agent_step`: along zeta_i,
  leashed to the straight line from the previous way-point as the planner planned it,
  crawling on what blocks it, releasing or taking the load when eta > 6), keeping the
  inflated margin of Sec. VI-A from the obstacles and the walls and a clearance from the
  other agents (:data:`AGENT_CLEARANCE`). When the step lets go of its rod
  (mode ``'release'``), its command says so (:attr:`last_release`, the command's
  :attr:`~swarm_msgs_py.types.PlanarStep.release`) and the sim lets the load settle on the
  other rods before the move, as the belief did; a belief tilted beyond the bound by the
  estimates' errors (or with a node below the floor bound, or Phi beyond Phi_0) may still
  take the steps that make none of them worse
  (:meth:`swarm_planner.local_planner.LocalPlanner.relaxed_bounds`).

It never sees the truth: the start configuration is the scenario's (known at deployment, as
Sec. II-A assumes the platform's configuration to be), everything after comes from its own
measurements and the shared estimates.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from swarm_msgs_py.types import (AgentEstimate, Bearings, Configuration, PlanarStep,
                                 PositionFix, Scenario, Waypoints)
from swarm_planner.cprm import make_planner, start_state
from swarm_planner.cspace import CState, MoveError
from swarm_planner.local_planner import RECOVERABLE, state_from_configuration

from .localization.agent import AgentLocalizer

#: The estimators an agent can run, named as in the Fig. 2 study: Sec. III's filter with
#: Eq. 4 as printed (``paper``) or with square roots (``paper_sqrt``;
#: :mod:`.localization.paper`), and ours (``joint``, :mod:`.localization.joint`), as
#: (AgentLocalizer variant, Eq. 4 reading).
ESTIMATORS = {'paper': ('paper', 'literal'), 'paper_sqrt': ('paper', 'sqrt'),
              'joint': ('joint', 'sqrt')}
#: What an agent runs unless told otherwise: from the known deployment, without an anchor
#: fix, it localizes best of the three in fig5 (docs/RESULTS.md, the live system).
DEFAULT_ESTIMATOR = 'paper_sqrt'

#: Initial standard deviation of an agent's own position [m]: the deployment is known to
#: about this (the anchor agent, if any, knows its start exactly).
INITIAL_SIGMA = 0.005
#: An agent takes the swarm to be on a way-point when, by its belief, every agent stands
#: within this many steps epsilon of its place there (the belief rests on estimates).
ARRIVAL_STEPS = 2.0
#: The weight of Algorithm 1's rod-shortening term in an agent's own steps (N > 6;
#: :class:`swarm_planner.local_planner.LocalPlanner`'s ``shortening``; the planner's arcs
#: keep the printed 1). As printed, a free rod's slack of millimetres weighs nothing against
#: a way-point distance of decimetres. The slack is what the load falls through when a step
#: on estimates puts a carrier in tension and it lets go (the sim's rule 6), and the true
#: load then tilts beyond the beliefs'. fig4 in-process, seeds 0-9, one plan: 9 of 10 reached
#: with 20 against 7 of 10 with 1; seed 0's free rods hung 4.9 mm slack at the median against
#: 7.3 (p90 24.6 against 17.8 mm) (docs/RESULTS.md, faults, "Session 7"). Near a way-point
#: that holds the rod longer the term shortens to that length instead, or the agent stops
#: short of it (``LocalPlanner.rest_length``; "Session 8").
SHORTENING_GAIN = 20.0
#: After this many turns in a row waiting because its belief lies beyond a bound (the load
#: tilted beyond it, a node below the floor bound, Phi beyond Phi_0: the estimates' errors can
#: put it there, and every step would then be refused), an agent takes the steps that make
#: none of them worse, or, as a carrier with none toward its way-point, the step that levels
#: the load most (``LocalPlanner.agent_step(recover=True)``).
RECOVER_AFTER = 3
#: The gap an agent keeps from the other agents on its belief, as a fraction of the planner's
#: ``limits.inflation`` (which the plan keeps between agents,
#: :attr:`swarm_planner.collision.RobotGeometry.clearance`): the whole of it, not the half
#: kept from the obstacles (``limits.agent_inflation``), because both agents of a pair step
#: on estimates (two neighbours' relative position is 22-26 mm off at p99 in fig4). fig4,
#: in-process, seeds 0-4: with half, 3 of 5 runs had steps that the sim blocked as agent
#: against agent, and 3 of 5 arrived; with the whole, none and 5 of 5 (docs/RESULTS.md).
AGENT_CLEARANCE = 1.0
#: After this many turns in a row without the swarm getting closer to the way-point it heads
#: for (by the shared estimates of each turn, the sum of the agents' distances to their places
#: there falling by at least one step epsilon), short of the goal, an agent counts the swarm
#: stalled (:attr:`AgentCore.stalled`): the execution's form of the local planner's
#: ``'stalled'`` arcs. The planner's ``spare_policy='retire_on_stall'`` re-plans it without
#: one spare. fig4 in-process: without a fault only seed 4 of ten stalled (the nine that
#: reached never went that long without progress); after a death the seven of six seeds
#: did (docs/RESULTS.md, faults, "Session 10").
STALL_TURNS = 300


class AgentCore:
    """Agent i's filter, belief and step, driven by :class:`swarm_agent.sync.StepSync`.

    Parameters
    ----------
    agent_id : int
    scenario : Scenario
    seed : int
        Seeds the tie-breaking of equally good crawl directions.
    estimator : {'paper_sqrt', 'paper', 'joint'}
        The cooperative localization it runs (:data:`ESTIMATORS`).
    stall_turns : int
        Turns without progress after which it counts the swarm stalled (:data:`STALL_TURNS`).
    """

    def __init__(self, agent_id: int, scenario: Scenario, seed: int = 0,
                 estimator: str = DEFAULT_ESTIMATOR, stall_turns: int = STALL_TURNS) -> None:
        if estimator not in ESTIMATORS:
            raise ValueError(f'estimator must be one of {", ".join(ESTIMATORS)}, got '
                             f'{estimator!r}')
        if isinstance(stall_turns, bool) or int(stall_turns) != stall_turns or stall_turns < 1:
            raise ValueError(f'stall_turns must be a whole number >= 1, got {stall_turns!r}')
        self.stall_turns = int(stall_turns)
        self.i = agent_id
        self.estimator = estimator
        self.n = scenario.n_agents
        self.scenario = scenario
        # The obstacles inflated by the agents' share of the margin of Sec. VI-A: the agent
        # steps on estimates along a plan that kept the whole margin. From the other agents
        # it keeps the whole margin (AGENT_CLEARANCE).
        self.planner = make_planner(scenario, shortening=SHORTENING_GAIN,
                                    inflation=scenario.limits.agent_inflation,
                                    clearance=AGENT_CLEARANCE * scenario.limits.inflation)
        self.space = self.planner.space
        self.belief: CState = start_state(self.planner, scenario)
        sigma = 0.0 if scenario.anchor_agent == agent_id else INITIAL_SIGMA
        fixed = scenario.noise.sigma_fix is not None
        #: Whether this agent gets a position fix with each odometry step: the anchor does
        #: where the scenario has one (``noise.sigma_fix``, Sec. II-A), and then knows its
        #: position (the localizer's ``known`` variant) as the Fig. 2 study's anchor does.
        #: Without a fix every agent starts at the known deployment and the anchor runs a
        #: filter too: it only starts exact.
        self.receives_fix = fixed and scenario.anchor_agent == agent_id
        self.filter = AgentLocalizer(agent_id, self.n, scenario.noise,
                                     self.belief.agents[agent_id], sigma ** 2 * np.eye(2),
                                     variant=ESTIMATORS[estimator][0],
                                     anchor=scenario.anchor_agent if fixed else None,
                                     eq4=ESTIMATORS[estimator][1], ray_init=False)
        self.rng = np.random.default_rng([seed, agent_id])
        self.waypoints: list[CState] = []
        self.target = 0
        self.stamp_ns = 0
        self.last_mode = ''
        #: Whether the last turn's step lets go of the rod first (its command's ``release``).
        self.last_release = False
        #: Turns in a row spent waiting on a bound it may recover from (:data:`RECOVER_AFTER`).
        self.bound_waits = 0
        #: The estimate this agent last shared (its prediction, Eq. 1): what the peers'
        #: beliefs hold of it, so its own arrival test holds the same (:meth:`_arrived`).
        self.shared: AgentEstimate | None = None
        self._shared_agents = self.belief.agents.copy()
        #: Turns in a row without progress toward the way-point (:data:`STALL_TURNS`).
        self.idle_turns = 0
        self._best_gap = np.inf
        #: Turns taken on the current plan (:meth:`set_plan` counts afresh): how long a
        #: reduced swarm has kept its spares (:class:`swarm_agent.faults.StallWatch`).
        self.plan_turns = 0
        #: Plans taken (:meth:`set_plan`): whether a plan came after a stall request.
        self.plans_taken = 0

    # --- the filter (Sec. III) ---------------------------------------------------------------

    def predict(self, step: PlanarStep, fix: PositionFix | None = None) -> AgentEstimate:
        """Eq. 1's prediction with d_i; return the estimate to share (stamped like d_i).

        ``fix``: the position fix that came with d_i (:attr:`receives_fix`), the position
        after the step, with covariance sigma_fix^2 I.
        """
        if fix is not None:
            if not self.receives_fix:
                raise ValueError(f'agent {self.i} gets no position fix (only the anchor '
                                 'does, where the scenario has one)')
            self.filter.set_position(fix.position,
                                     self.scenario.noise.sigma_fix ** 2 * np.eye(2))
        self.stamp_ns = step.stamp_ns
        self.shared = self.filter.predict(step.delta, step.stamp_ns)
        return self.shared

    def update(self, bearings: Bearings, peers: dict[int, AgentEstimate]) -> None:
        """Update with Z_i(k) against the peers' shared estimates of the same instant."""
        z = np.full(self.n, np.nan)
        z[bearings.peer_ids] = bearings.angles
        self.filter.update(z, peers.values())

    def estimate(self) -> AgentEstimate:
        """Return x~_i and P_i, stamped with the newest prediction's time."""
        return self.filter.estimate()

    # --- the plan (Algorithm 1) --------------------------------------------------------------

    def set_plan(self, waypoints: Waypoints, reserve: Sequence[int] = ()) -> None:
        """Take the planner's way-points; the first one is the start, so head for the next.

        ``reserve``: the plan's reserve agents (their indices in this core's swarm), whose
        rods stay free and slack (:attr:`swarm_planner.local_planner.LocalPlanner.reserve`).
        """
        self.planner.set_reserve(reserve)
        self.waypoints = [state_from_configuration(self.space, c)
                          for c in waypoints.configurations]
        self.target = min(1, len(self.waypoints) - 1)
        self.idle_turns, self._best_gap, self.plan_turns = 0, np.inf, 0
        self.plans_taken += 1

    def has_plan(self) -> bool:
        """Tell whether the way-points have arrived."""
        return bool(self.waypoints)

    def turn(self, peers: dict[int, AgentEstimate]) -> NDArray[np.float64]:
        """Return this turn's step d_i [m], from the belief built on the shared estimates."""
        self._believe(peers)
        self.plan_turns += 1
        target = self.waypoints[self.target]
        if self._arrived(target) and self.target < len(self.waypoints) - 1:
            self.target += 1
            target = self.waypoints[self.target]
            self._best_gap = np.inf
        self._count_progress(target)
        origin = self.waypoints[max(self.target - 1, 0)]
        step = self.planner.agent_step(self.belief, self.i, target, self.rng, origin=origin,
                                       recover=self.bound_waits >= RECOVER_AFTER)
        stuck = step.mode == 'wait' and step.reason in RECOVERABLE
        self.bound_waits = self.bound_waits + 1 if stuck else 0
        self.last_mode = step.mode
        self.last_release = step.mode == 'release'
        if step.state is not None:
            self.belief = step.state
        return np.asarray(step.delta, dtype=float)

    @property
    def stalled(self) -> bool:
        """Tell whether the swarm has made no progress for ``stall_turns`` turns."""
        return self.idle_turns >= self.stall_turns

    def configuration(self) -> Configuration:
        """Return the swarm as this agent believes it (Eq. 5), as a re-plan request carries it."""
        return Configuration.from_pose(self.scenario.platform, self.belief.pose(),
                                       self.belief.agents)

    def _count_progress(self, target: CState) -> None:
        """Count the turns without progress toward ``target`` (``stall_turns``).

        Progress is the sum of the agents' distances to their places on the way-point, on the
        shared estimates of this instant (every agent counts on the same data), falling by a
        step epsilon below its best since the last progress. On the goal nothing is counted.
        """
        if self.target == len(self.waypoints) - 1 and self._arrived(target):
            self.idle_turns, self._best_gap = 0, np.inf
            return
        gap = float(np.linalg.norm(self._shared_agents - target.agents, axis=1).sum())
        if gap <= self._best_gap - self.scenario.limits.step:
            self.idle_turns, self._best_gap = 0, gap
        else:
            self.idle_turns += 1

    def _believe(self, peers: dict[int, AgentEstimate]) -> None:
        """Put the belief's agents at the estimates; its load settles on them (Sec. V-C).

        The load pose is re-solved on the carrying rods from the last believed pose (a few
        Newton iterations); where that fails (the estimates moved a free rod past its stop
        or onto L, say), the belief's agents are moved there through the constraint model,
        which also hands the load over; where that fails too (no pose holds the carrying rods
        at L on the estimates), the belief is the state on the constraint set nearest them
        (:meth:`~swarm_planner.cspace.CSpace.nearest_state`: the least-squares pose, the
        carriers a few mm along their rods); only if that fails is the last belief kept.
        Kept, it went stale: fig4 without a fault, seed 3, 495 of 5600 turns in the first
        700 steps (346 over 30 mm from the estimates), the stall's request then carried a
        load tilted 40 deg and 12 cm low (docs/RESULTS.md, faults, "Session 16").
        """
        agents = self.belief.agents.copy()
        agents[self.i] = self.filter.estimate().position
        for j, e in peers.items():
            agents[j] = e.position
        # What every agent's belief holds of the swarm this instant (:meth:`_arrived`).
        self._shared_agents = agents.copy()
        if self.shared is not None:
            self._shared_agents[self.i] = self.shared.position
        # The first of the three that fits; if none does (the estimates disagree with the
        # mechanism), the last belief is kept.
        last, carrying = self.belief, np.flatnonzero(self.belief.carrying)
        for settle in (lambda: self.space.state(agents, last.pose(), carrying),
                       lambda: self.space.move_agents(last, agents - last.agents).state,
                       lambda: self.space.nearest_state(agents, last.pose(), carrying)):
            try:
                self.belief = settle()
                break
            except MoveError:
                continue
        if self.space.tension_release:
            # A believed carrier in tension lets go, as the sim's rods do (the space's rule 5):
            # the belief's carrying set follows the agents' positions as the physics does.
            self.belief = self.space.let_go_in_tension(self.belief)

    def _arrived(self, target: CState) -> bool:
        """Tell whether every agent stands on its way-point position (ARRIVAL_STEPS).

        Judged on the shared estimates of this instant, this agent's own too (not its
        updated one, which only it has; nor the belief's agents, which stay put when the
        estimates do not fit the mechanism): every agent then decides on the same data, and the
        swarm moves on to the next way-point together. On its own updated position an agent
        could count the swarm arrived while the others, on the estimate it shared, waited
        for it, and it headed for the next way-point alone (fig4 after a death: the
        way-point deadlock of docs/RESULTS.md).
        """
        gap = np.linalg.norm(self._shared_agents - target.agents, axis=1)
        return bool(np.all(gap <= ARRIVAL_STEPS * self.scenario.limits.step))
