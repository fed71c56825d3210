"""A swarm that lost agents: the same load carried by the others (issue 7's fault model).

The paper's promise (Sec. I) is that the multitude of agents shares the burden when one of
them fails. This module is the one place that says what the mechanism is after agents died,
so that the sim (the truth), every agent (its belief) and the planner (the re-plan) agree.

The model of a dead agent
-------------------------
An agent whose process dies **stops where it stands and lets go of its rod**: its wheels
brake and its gripper opens (fail-safe hardware: both need the controller's power to stay
engaged), and its beacon, the light the others' cameras take bearings on, goes dark with it.
So after the death

- the load is a 6-PPSS of the remaining agents: the platform without the dead agents' anchor
  points (:func:`without_agents`), carried, as always, by six rods at L;
- if the dead agent carried, the load sinks onto the free rod closest to L, which takes over
  (:func:`settle`: the six shortest rods carry; with the others in (L, L + dL] this is the
  rod that goes taut first as the load comes down by less than dL);
- the dead robot's body stays as an obstacle: a cylinder of the agent's radius and height
  (:data:`DEAD_BODY_HEIGHT`) at the place it died;
- fewer than six agents left cannot hold the load: :class:`DegradedError` (the run ends).

Ids stay the agents' own: a reduced scenario's agent r is agent ``live[r]`` of the full one.

Messages (standard ``std_msgs/Float64MultiArray``, labelled segments, validated here)
-----------------------------------------------------------------------------------
- a **re-plan request** (an agent to the planner, ``/planner/replan_request``): dims
  ``requester`` (1), ``dead`` (m), ``c`` (5N), ``stalled`` (1); data: the requester's id, the
  dead agents' ids, the configuration it believes the swarm is in (Eq. 5, all N agents, the
  dead ones where they stopped), then r >= 1 if the swarm stalled on its plan, the set's r-th
  stall request (m may then be 0; at most :data:`STALL_ROUNDS`), else 0;
- a **re-plan** (the planner to the agents, ``/planner/replan``, latched): dims ``live``
  (M), ``waypoint`` (W), ``c`` (5M), ``reserve`` (R); data: the live agents' ids, then the
  way-points of the reduced swarm, one Eq. 5 row each, in the order of ``live``, then the
  ids of its reserve agents (``spare_policy='reserve'``; R = 0 otherwise). An agent alive
  but not in ``live`` is **retired** (:data:`SPARE_POLICIES`, :func:`retired_agents`): it
  lets go of its rod and parks, as a dead agent does (its body an obstacle, its beacon
  dark), and the others carry on without it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, replace
import itertools
import threading
import time
from typing import Iterable, Iterator, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from swarm_msgs_py.geometry import rotation_matrix
from swarm_msgs_py.types import (CARRYING_AGENTS, Configuration, ContractError, Cylinder,
                                 finite_array, LoadPose, PlatformSpec, Scenario, Waypoints)

from .cprm import (CLOCKS, make_planner, PlanResult, REST_FREE_EXTENSION,
                   Roadmap, RoadmapConfig, SamplerConfig)
from .cspace import CState, MoveError
from .local_planner import (Arc, LocalPlanner, RECOVERABLE, RESERVE_EXTENSION, sides,
                            twists)

#: Height [m] of a dead robot's body, an obstacle from then on: the collision model's agent
#: height (:meth:`swarm_planner.collision.CollisionWorld.from_scenario`'s default).
DEAD_BODY_HEIGHT = 0.05
#: The agents' twists at the goal [rad] that :func:`held_goal` tries, in turn: the first is
#: :func:`swarm_planner.cprm.goal_state`'s default; the others, within the sampler's twist
#: range (:class:`~swarm_planner.cprm.SamplerConfig`), are for a goal where it is not
#: admissible (an agent in an obstacle or a dead agent's body). Where the agents' sides
#: admit no goal at all, they do not help (fig4, kill 2@40, seed 0, session 16: every yaw
#: and twist has Phi beyond Phi_0 or collides; docs/RESULTS.md, faults, "Session 16").
GOAL_TWISTS = tuple(float(np.deg2rad(d)) for d in (30.0, 25.0, 35.0, 20.0, 40.0, 45.0))
#: The load's yaw at the goal [rad] relative to the scenario's, tried in turn by
#: :func:`held_goal` (each with every twist): the run reaches the goal on the load's
#: position alone (``limits.goal_tolerance``), so a turned load is as good a goal; turning
#: it moves the agents by up to 10 cm per 10 deg (fig4), where a twist moves them by 2-6 cm.
GOAL_YAWS = tuple(float(np.deg2rad(d)) for d in (0.0, 10.0, -10.0, 20.0, -20.0))


class DegradedError(ValueError):
    """The agents left cannot carry the load (fewer than six, or no rod can take over)."""


class TurnWaits(DegradedError):
    """The agents' sides admit no goal, and a side turn is not to be tried yet."""


def live_agents(n_agents: int, dead: Iterable[int]) -> list[int]:
    """Return the ids of the agents that are alive, in increasing order."""
    gone = {int(k) for k in dead}
    bad = sorted(k for k in gone if not 0 <= k < n_agents)
    if bad:
        raise ValueError(f'unknown agent ids {bad} (swarm of {n_agents})')
    return [i for i in range(n_agents) if i not in gone]


def without_agents(scenario: Scenario, dead: Iterable[int], agents: ArrayLike,
                   pose: LoadPose) -> Scenario:
    """Return the scenario of the swarm without ``dead``, starting where it stands now.

    Parameters
    ----------
    scenario : Scenario
        The full swarm's scenario.
    dead : iterable of int
        The dead agents' ids.
    agents : array_like, shape (N, 2)
        Every agent's position now [m; world frame]: the live ones start there, the dead
        ones' bodies stand there.
    pose : LoadPose
        The load's pose now (the start pose of the reduced scenario).

    Raises
    ------
    DegradedError
        Fewer than six agents are left.
    """
    n = scenario.n_agents
    dead = sorted({int(k) for k in dead})
    live = live_agents(n, dead)
    if len(live) < CARRYING_AGENTS:
        raise DegradedError(f'{len(live)} agents left, {CARRYING_AGENTS} are needed to carry '
                            'the load')
    x = finite_array(agents, 'agents', (n, 2))
    if not dead:
        return replace(scenario, start_pose=pose, start_agents=x)
    platform = PlatformSpec(scenario.platform.anchors[live], scenario.platform.rod_length,
                            scenario.platform.rod_slack)
    bodies = tuple(Cylinder(x[k], scenario.agent_radius, DEAD_BODY_HEIGHT) for k in dead)
    anchor = scenario.anchor_agent
    return replace(
        scenario, name=f"{scenario.name}-without-{'-'.join(map(str, dead))}",
        platform=platform, obstacles=scenario.obstacles + bodies, start_pose=pose,
        start_agents=x[live], anchor_agent=live.index(anchor) if anchor in live else None)


def fit_pose(platform: PlatformSpec, configuration: Configuration) -> LoadPose:
    """Return the load pose (p, R) that puts the anchors b_i best onto the nodes x_i^p.

    The least-squares rigid fit (Kabsch), as :meth:`swarm_planner.cspace.CSpace.
    state_from_configuration` does it; exact for a configuration on G.
    """
    b0 = platform.anchors - platform.anchors.mean(axis=0)
    n0 = configuration.nodes - configuration.nodes.mean(axis=0)
    U, _, Vt = np.linalg.svd(b0.T @ n0)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return LoadPose(configuration.nodes.mean(axis=0) - R @ platform.anchors.mean(axis=0), R)


def settle(planner: LocalPlanner, reduced: Scenario) -> CState:
    """Return the reduced swarm's configuration after the release: six rods at L carry.

    The load pose is re-solved from the scenario's start pose with the agents where they
    stand (:meth:`swarm_planner.cspace.CSpace.state`): the rods at L still carry, and when a
    carrier let go the load sinks onto the free rod that goes taut first. That is the
    shortest free rod, unless the pose on it leaves another rod shorter than L (that one
    went taut first: the rods' lengths alone do not order them, the load tilts as it sinks);
    so the free rods are tried from the shortest, and the first that holds the load with
    every other rod in [L, L + dL] takes over. (Only the shortest was tried before: in fig4,
    kill 2@40, the beliefs of five of the seven agents left could not settle, "rod 0 is
    shorter than L", and those agents held still for good.) The sink is followed down
    (:meth:`~swarm_planner.cspace.CSpace.sink`): Newton from the pose before it found no
    pose for a reserve's rod 28 mm slack (oct8free, kill 2@30 and 0@45 under
    ``spare_policy='reserve'``: five agents left stranded), where the sink reaches it.
    Where a carrier in tension lets go (the space's ``tension_release``), it does so then,
    as it would at the sim's next sub-step: the start a re-plan levels and plans from is
    where the load rests.

    Raises
    ------
    DegradedError
        No free rod holds the load with the others in range (the load falls).
    """
    sp = planner.space
    agents, pose = reduced.start_agents, reduced.start_pose
    nodes = pose.position + sp.b @ pose.rotation.T
    ell = np.linalg.norm(nodes - np.column_stack([agents, np.zeros(sp.n)]), axis=1)
    order = np.argsort(ell, kind='stable')
    held, candidates = order[:CARRYING_AGENTS - 1], order[CARRYING_AGENTS - 1:]
    first = None
    for k in candidates:
        try:
            state = sp.sink(agents, pose, np.sort(np.append(held, k)), k)
        except MoveError as err:
            first = first or err
            continue
        # Where a carrier in tension lets go, the load comes to rest on the rods it leaves.
        return sp.let_go_in_tension(state) if sp.tension_release else state
    raise DegradedError(f'the load cannot settle on the agents left ({first})')


def reduce(scenario: Scenario, dead: Iterable[int], agents: ArrayLike, pose: LoadPose
           ) -> tuple[Scenario, LocalPlanner, CState]:
    """Return the reduced scenario (starting settled), its planner and its configuration.

    Raises
    ------
    DegradedError
        The agents left cannot carry the load.
    """
    reduced = without_agents(scenario, dead, agents, pose)
    planner = make_planner(reduced)
    state = settle(planner, reduced)
    # Its start is the settled configuration (six rods at L): what every node starts from.
    return replace(reduced, start_pose=state.pose()), planner, state


def held_goal(planner: LocalPlanner, scenario: Scenario, start: CState,
              side: ArrayLike | None = None) -> CState:
    """Return c_f for a swarm that starts at ``start``: its carriers, its agents' sides.

    The goal pose with the agents by the inverse kinematics at L (as
    :func:`swarm_planner.cprm.goal_state`), with two choices made from the start and one
    made by the obstacles:

    - **the sides.** Every agent stands on the side of its node's rod (turned by +-30 deg
      from the outward direction) that it stands on at the start (:func:`~swarm_planner.
      local_planner.sides`): an agent cannot cross under its node's rod. The default
      alternates by index, which after a death flips every agent after the dead one (in
      oct8free without agent 2, agents 3-7), and the arc to such a goal blocks
      (``'unreachable'``).
    - **the carriers**, those of the start where that goal is admissible, else the weight's
      choice. The agents follow way-points by their positions and hand the load over on the
      way only where a step needs it; an agent that stands on its last way-point does not.
      A goal with other carriers than the start's is reached with the start's, which hold
      the load elsewhere: in oct8free the weight's choice frees rods 1 and 2 where the start
      frees 2 and 5, and with rods 2 and 5 free the agents exactly on the goal's positions
      hold the load 37 mm from the goal (the tolerance is 20 mm); the local planner's arc to
      it ends on the start's carriers and fails (``'branch'``), so Swarm-CPRM detours
      through other way-points.
    - **the twist and the yaw**, +-30 deg and the scenario's goal pose or, where neither
      choice of carriers makes that goal admissible (an agent in an obstacle, or in a dead
      agent's body, say), the first of the other yaws (:data:`GOAL_YAWS`) and twists
      (:data:`GOAL_TWISTS`) that does; the run's goal is the load's position alone.

    Its free rods are :data:`~swarm_planner.cprm.REST_FREE_EXTENSION` of dL beyond L. With
    a reserve (:attr:`~swarm_planner.local_planner.LocalPlanner.reserve`) the carriers are
    the others, always, and its rod rests at
    :data:`~swarm_planner.local_planner.RESERVE_EXTENSION` of dL.

    ``side``, if given, are the sides instead of the start's (+1 or -1 per agent: those
    that a side turn takes them to, :func:`turn_sides`).

    Raises
    ------
    DegradedError
        No choice is admissible: the agents' sides admit no goal, and a search from
        ``start`` cannot succeed (its way-points keep the sides, :func:`replan_roadmap`); a
        re-plan then turns some agents' sides first (:func:`turn_sides`).
        (:func:`swarm_planner.cprm.goal_state`'s goal, its sides alternating by index, was
        returned before: no arc reaches it, and fig4's retirements from mid-way searched for
        it to the end of their budgets; docs/RESULTS.md, faults, "Session 20".)
    """
    refused: Counter[str] = Counter()
    side = held_sides(start) if side is None else np.asarray(side, dtype=int)
    for goal, why in goal_candidates(planner, scenario, start, side):
        if not why:
            return goal
        refused[why] += 1
    tally = ', '.join(f'{why} {n}' for why, n in refused.most_common())
    raise DegradedError(f'no admissible goal keeps the agents\' sides {side.tolist()} '
                        f'({tally})')


def held_sides(state: CState) -> NDArray[np.int_]:
    """Return each agent's side of its node's rod in ``state``, +1 or -1 (0, on it, is +1)."""
    side = sides(state)
    return np.where(side == 0, 1, side)


def goal_candidates(planner: LocalPlanner, scenario: Scenario, start: CState,
                    side: ArrayLike | None = None) -> Iterator[tuple[CState | None, str]]:
    """Yield :func:`held_goal`'s candidate goals in its order, each with why it is refused.

    Every yaw of :data:`GOAL_YAWS` with every twist of :data:`GOAL_TWISTS`, each with the
    start's carriers, then the weight's choice (a reserve: its fixed carriers alone); the
    agents on their sides of ``start`` (:func:`held_sides`), or on ``side``. Each item is
    ``(goal, why)``: ``why`` the goal's first violation, ``''`` where it is admissible, or
    ``(None, 'no pose')`` where the inverse kinematics has none.
    """
    side = (held_sides(start) if side is None else np.asarray(side)).astype(float)
    space = planner.space
    p, R = scenario.goal_pose.position, scenario.goal_pose.rotation
    if planner.reserve.size:
        choices, extension = (planner.fixed_carriers(),), RESERVE_EXTENSION
    else:
        choices, extension = (np.flatnonzero(start.carrying), None), REST_FREE_EXTENSION
    for yaw, twist in itertools.product(GOAL_YAWS, GOAL_TWISTS):
        pose = LoadPose(p, rotation_matrix(yaw, 0.0, 0.0) @ R)
        for carrying in choices:
            try:
                goal = space.initial_state(pose, twist * side, carrying=carrying,
                                           free_extension=extension)
            except MoveError:
                yield None, 'no pose'
                continue
            yield goal, planner.violation(goal)


#: The twists [rad] that an agent turned to the other side of its rod takes, tried in turn
#: (:func:`turn_sides`): the plan's 30 deg, then nearer and farther from straight outward.
TURN_TWISTS = tuple(float(np.deg2rad(d)) for d in (30.0, 20.0, 40.0))
#: The most agents that one side turn takes across their rods (:func:`turn_sides`).
MAX_TURNED = 3
#: The local planner's time-steps that the side turns of one re-plan may spend, all their
#: arcs together (:func:`turn_sides`; each arc at most the rest of it).
TURN_BUDGET = 2000


def turn_sides(planner: LocalPlanner, scenario: Scenario, start: CState,
               rng: np.random.Generator) -> Arc:
    """Return a leg on which agents swing across their rods, to sides that admit a goal.

    A re-plan keeps the agents' sides (:func:`held_goal`, :func:`replan_roadmap`), and the
    sides a reduced swarm stands on may admit no goal: in fig4 after a death the agents drift
    across their rods' outward lines while they carry (the truth of a no-fault run: 162
    crossings in 697 steps), and 60 turns into the death's plan seed 8's six stand all on one
    side (docs/RESULTS.md, faults, "Session 21"). The arcs keep the sides only where a target
    asks for them; one that asks an agent to cross does (fig4 seed 0 without agents 2 and 6,
    levelled: agent 3 or 5 swings across in 38-52 configurations). So the sides with the
    fewest agents turned (one, then two, up to :data:`MAX_TURNED`, by index) that admit a goal
    (:func:`goal_candidates`) are tried: the target is ``start``'s load pose, every other
    agent where it stands, each turned one on the other side of its rod at the rod's length
    it has, at a twist of :data:`TURN_TWISTS`; the local planner's arc from ``start``
    (Algorithm 1, every configuration checked) to the first admissible target that it reaches
    with those sides is the leg. The arcs together spend at most :data:`TURN_BUDGET`
    time-steps. A re-plan turns only once every request of its set has been tried without a
    turn (:class:`Replanner`).

    Raises
    ------
    DegradedError
        No turn of up to :data:`MAX_TURNED` agents reaches sides that admit a goal (the
        message tallies why).
    """
    side, twist = held_sides(start), twists(start)
    carrying = np.flatnonzero(start.carrying)
    space, left = planner.space, TURN_BUDGET
    refused: Counter[str] = Counter()
    for count in range(1, MAX_TURNED + 1):
        for turned in map(list, itertools.combinations(range(start.n_agents), count)):
            new = side.copy()
            new[turned] *= -1
            if not any(not why for _, why in goal_candidates(planner, scenario, start, new)):
                refused['no goal'] += 1
                continue
            for angle in TURN_TWISTS:
                aim = twist.copy()
                aim[turned] = new[turned] * angle
                try:
                    target = space.state(space.agents_for_pose(start.pose(), aim,
                                                               start.rod_lengths),
                                         start.pose(), carrying)
                except MoveError:
                    refused['no pose'] += 1
                    continue
                why = planner.violation(target)
                if why:
                    refused[f'target {why}'] += 1
                    continue
                if left <= 0:
                    refused['budget'] += 1
                    continue
                arc = planner.arc(start, target, rng, max_rounds=left, congruent=False)
                left -= arc.rounds
                if arc.success and np.array_equal(held_sides(arc.states[-1]), new):
                    return arc
                refused[f'arc {arc.reason or "sides"}'] += 1
    tally = ', '.join(f'{why} {n}' for why, n in refused.most_common())
    raise DegradedError(f'no admissible goal keeps the agents\' sides {side.tolist()}, and no '
                        f'turn of up to {MAX_TURNED} agents reaches sides that admit one '
                        f'({tally})')


#: What the re-plans' budget counts (:class:`Replanner`'s ``clock``): the local planner's
#: time-steps (:class:`~swarm_planner.cprm.RoadmapConfig`), so that a re-plan's outcome is
#: the same on any machine, however fast or loaded. Up to session 12 it was CPU seconds, and
#: a run's outcome depended on the machine (the same search: 76 s of CPU on session 9's,
#: 181 s on session 12's; docs/RESULTS.md, faults, "Session 13").
REPLAN_CLOCK = 'steps'
#: Swarm-CPRM's budget per re-plan attempt [local-planner time-steps, :data:`REPLAN_CLOCK`].
#: fig4, kill 2@40, seed 0: the first belief's search solves in 8957 time-steps (10
#: way-points; 93 vertices); session 9's 120 s of CPU did about 14000 there, session 12's
#: about 5000. One time-step costs about 20-25 ms of CPU on session 12's machine (seven
#: agents in fig4), 8 ms on session 9's.
REPLAN_TIME_LIMIT = 10000.0
#: How many more budgets a belief's search gets when it runs out of one (the set's next
#: attempts go on with it, :meth:`Replanner.search`) before the next belief starts its own.
#: A search's time is long-tailed, so neither going on for ever nor starting over each time
#: is best: fig4 kill 2@40, on session 12's machine, seed 0's first search solves in 181
#: s of CPU (going on with it is right), while session 9's seed 1 solved in a third belief's
#: fresh search, after two that ran out (going on with the first did not solve in 840 s).
RESUMES = 1


#: What a re-plan does with the spare agents, those whose rods are free in its settled start
#: when more than six are left (:class:`Replanner`'s ``spare_policy``):
#:
#: - ``'keep'``: every live agent takes part; the plan is for all of them (one rod, or more,
#:   free), and which rods carry is, in each agent's belief, a guess on the estimates.
#: - ``'retire'``: the spares are retired: the plan is for the six carriers of the start, and
#:   a spare lets go of its rod for good and parks where it stands (:func:`retired_agents`;
#:   a rod that carries in the truth only once a free rod takes the load over,
#:   :meth:`swarm_sim.faults.FaultWorld.retire`).
#:   Six agents, six carrying rods: every belief agrees with the truth on which rods carry.
#:   A swarm that stalls on its plan is re-planned from where it stalled, the spares retired
#:   likewise (up to :data:`STALL_ROUNDS` times per set of agents, as below). The swarm has
#:   no spare left then: a further carrier's death leaves five (the load falls).
#: - ``'retire_on_stall'``: keep the spares while the plan with them goes on; when the swarm
#:   stalls on it (an agent's stall request, :attr:`ReplanRequest.stalled`,
#:   :data:`swarm_agent.core.STALL_TURNS`), re-plan from where it stalled without one spare
#:   (:func:`_slackest`; or another agent where the six left would admit no goal,
#:   :func:`goal_keeping_retiree`), and so on at each stall while spares are left; with none
#:   left, re-plan from where it stalled for the same agents (a plan that stalls again is
#:   re-planned from there too, up to :data:`STALL_ROUNDS` times per set). A second death
#:   finds a spare while the plan with the spares goes well.
#: - ``'reserve'``: after a death, keep one spare as a *reserve* and retire the others: the
#:   slackest (:func:`_slackest`), whose rod stays free and slack for the rest of the plan
#:   (:attr:`~swarm_planner.local_planner.LocalPlanner.reserve`; the plan message names
#:   it, :func:`plan_to_msg`). The six others carry, as under ``'retire'``, so every belief
#:   agrees with the truth on which rods carry while the beliefs' rod errors stay below the
#:   reserve's slack; and when a further carrier dies, the load sinks onto the reserve's
#:   rod, as onto a spare's under ``'keep'``. A stall is planned as under
#:   ``'retire_on_stall'`` (the reserve, the one spare, is then retired). Experimental: in
#:   oct8free the reserve catches the load at a second death; fig4's near-level poses hold
#:   two carriers at about zero force, so six fixed carriers are too often in tension
#:   (which hands the load to the reserve), and kill 2@40 gets no plan (seeds 0-2;
#:   docs/RESULTS.md, faults, "Session 18").
SPARE_POLICIES = ('keep', 'retire', 'retire_on_stall', 'reserve')
#: The default of :class:`Replanner`, the planner node and ``run_scenario``. fig4 in-process,
#: seeds 0-9, kill 2@40 / kill 2@40 and 5@80 / no fault (docs/RESULTS.md, faults, "Session
#: 10"): the load reached the goal 6 / 8 / 9 of 10 times with it, 5 / 8 / 9 with 'keep',
#: 10 / 0 / - with 'retire'; no load fell with it or with 'keep'. Session 11 (the levelling
#: in recovery, the floor): 5 / 8 / 10 with it, one load fell (one death, seed 1: the stall's
#: retired spare carried in the truth). Sessions 16-18 (``aaa458d``): 2 / 8 / 10 with it,
#: 9 / - / - with 'retire' (whose second death drops the load).
SPARE_POLICY = 'retire_on_stall'


def spares(state: CState, live: Sequence[int]) -> tuple[int, ...]:
    """Return the ids of the agents whose rods are free in ``state`` (a reduced swarm's).

    ``live`` are the reduced swarm's agents' ids, in its order.
    """
    return tuple(int(live[r]) for r in np.flatnonzero(~np.asarray(state.carrying, bool)))


def _slackest(state: CState, live: Sequence[int], free: Sequence[int]) -> int:
    """Return the agent of ``free`` whose rod the belief ``state`` holds longest beyond L.

    A stall retires one spare at a time, this one: the belief's carrying set is a guess on
    the estimates, and a spare that carries in the truth parks under the load, holding its
    rod till a free rod takes over (:meth:`swarm_sim.faults.FaultWorld.retire`; before
    session 14 it let go, and the load fell). fig4 without a fault, seed 4: the two spares
    of the stalled belief held their rods 0.7 and 9.3 mm beyond L; in the truth the second
    carried and the first's neighbour did not (docs/RESULTS.md, faults, "Session 10").
    """
    lengths = state.rod_lengths
    return max(free, key=lambda j: (lengths[list(live).index(j)], -j))


def choose_spares(start: CState, live: Sequence[int], mode: str, stalled: bool = False,
                  policy: str = SPARE_POLICY) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Return (retired, reserve): the spares of ``start`` that a re-plan retires and keeps.

    ``mode`` is the attempt's (:meth:`Replanner._mode`), ``policy`` the spare policy: under
    ``'retire'`` every spare retires; a stall under ``'retire_on_stall'`` or ``'reserve'``
    retires the slackest (:func:`_slackest`); a death under ``'reserve'`` keeps the slackest
    as the reserve and retires the others; ``'keep'`` retires none. A lone retiree is then
    checked by :meth:`Replanner.attempt` (:func:`goal_keeping_retiree`).
    """
    free = spares(start, live) if mode in ('retire', 'reserve') else ()
    if not free:
        return (), ()
    if stalled and policy in ('retire_on_stall', 'reserve'):
        return (_slackest(start, live, free),), ()
    if mode == 'reserve':
        reserve = _slackest(start, live, free)
        return tuple(j for j in free if j != reserve), (reserve,)
    return free, ()


def goal_keeping_retiree(scenario: Scenario, dead: Sequence[int], agents: ArrayLike,
                         start: CState, live: Sequence[int], proposed: int
                         ) -> tuple[int, Scenario, CState]:
    """Return the agent that a re-plan retiring one agent retires, ``proposed`` if it can.

    ``start`` is the settled start of the swarm ``live`` (the agents not ``dead``; ``agents``
    all N positions), ``proposed`` the spare that :func:`choose_spares` chose. Without it
    the six left must admit a goal that keeps their sides (:func:`held_goal`), or the search
    must first turn some agents across their rods (:func:`turn_sides`), a detour that a
    retiree whose six admit a goal saves: fig4, kill 2@40, seed 0, 60 turns into the death's
    plan, the six without the slackest spare stand with neighbours on the same side of their
    rods (sides + - - + - -), and every goal pose has Phi beyond Phi_0 or collides, while
    without any of four carriers (the load sinking onto that spare's rod) half of them are
    admissible (docs/RESULTS.md, faults, "Session 20"). So where ``proposed``'s six admit none, the
    other spares are tried by their slack, then the carriers, the least tilted settled
    start first (whose release disturbs the load least); the first whose six admit a goal
    retires. None does: ``proposed`` (its search turns sides first, or fails saying why).

    Returns
    -------
    retiree : int
    reduced, state : Scenario, CState
        The swarm without it, as :func:`reduce` returns them.

    Raises
    ------
    DegradedError
        None admits a goal and the load cannot settle without ``proposed``.
    """
    def without(j: int) -> tuple[Scenario, CState] | None:
        try:
            reduced, _, state = reduce(scenario, sorted({*dead, j}), agents, start.pose())
        except DegradedError:
            return None          # the load cannot settle without it
        return reduced, state

    def admits_goal(reduced: Scenario, state: CState) -> bool:
        planner, _ = replan_planner(scenario, reduced, state)
        return any(not why for _, why in goal_candidates(planner, reduced, state))

    first = without(proposed)
    if first is not None and admits_goal(*first):
        return (proposed, *first)
    free = [j for j in spares(start, live) if j != proposed]
    lengths = dict(zip(live, start.rod_lengths))
    settled = [(j, without(j)) for j in sorted(free, key=lambda j: (-lengths[j], j))]
    carriers = [(j, without(j)) for j in live if j not in free and j != proposed]
    settled += sorted(((j, w) for j, w in carriers if w is not None),
                      key=lambda jw: (_degrees_tilt(jw[1][1]), jw[0]))
    chosen = next(((j, w) for j, w in settled if w is not None and admits_goal(*w)), None)
    if chosen is not None:
        return (chosen[0], *chosen[1])
    if first is None:
        raise DegradedError(f'the load cannot settle without agent {proposed}, and no other '
                            f'agent\'s six admit a goal')
    return (proposed, *first)


def retired_agents(live_now: Iterable[int], planned: Iterable[int]) -> tuple[int, ...]:
    """Return the agents that a re-plan for ``planned`` retires, of those alive ``live_now``.

    A plan whose agents are a strict subset of the agents alive retires the others; a plan
    with an agent that is no longer alive (made before a later death) retires nobody.
    """
    now, plan = set(map(int, live_now)), set(map(int, planned))
    if not plan < now:
        return ()
    return tuple(sorted(now - plan))


#: The range of e of a reserve plan's way-points: the reserve's rod L + e dL
#: (:func:`replan_roadmap`), about :data:`~swarm_planner.local_planner.RESERVE_EXTENSION`.
RESERVE_SAMPLED = (RESERVE_EXTENSION - 0.05, RESERVE_EXTENSION + 0.05)

#: The margins a re-plan tries, as fractions of ``limits.inflation``, widest first.
MARGIN_FRACTIONS = (1.0, 0.75, 0.5, 0.25, 0.0)


def replan_planner(scenario: Scenario, reduced: Scenario, start: CState
                   ) -> tuple[LocalPlanner, dict[str, float]]:
    """Return the re-plan's local planner: the widest margins that its start lies outside.

    The first plan keeps the obstacles inflated by ``limits.inflation`` (Sec. VI-A), and the
    agents step keeping ``limits.agent_inflation`` from every obstacle, the dead bodies too
    (:class:`swarm_agent.faults.Takeover`); a re-plan on the bare obstacles passes nearer
    than that, and the agents stall where it does (fig4, kill 2@40: agents 3 and 4 waited
    for good 3-22 mm from agent 2's body). But the swarm may stand inside the margin when
    the plan is made (the dead agent's neighbours beside its body, say), and a start inside
    it is not admissible. So the margins are chosen per kind: the scenario's obstacles
    inflated by the largest of :data:`MARGIN_FRACTIONS` of ``limits.inflation`` that the
    start allows, then the dead bodies likewise (at most the obstacles' margin). One
    inflation is applied to every obstacle of the collision world, so a body's margin m is
    made by its cylinder: radius r + m - inflation (and its height likewise). The collisions
    alone decide (:meth:`~swarm_planner.local_planner.LocalPlanner.collides`): a start
    beyond the tilt bound is levelled from there, and one that collides with a margin cannot
    be (chosen by its first violation, the tilt, such a start kept the widest margins, and 8
    of fig4's stall requests after a death failed so in session 11, docs/RESULTS.md).

    Returns
    -------
    planner : LocalPlanner
    margins : dict
        ``{'obstacles': [m], 'bodies': [m]}``.
    """
    static = len(scenario.obstacles)
    bodies = reduced.obstacles[static:]
    full = scenario.limits.inflation
    margins = [f * full for f in MARGIN_FRACTIONS]
    planner = None
    for outer in margins:
        for body in [m for m in margins if m <= outer]:
            shrink = outer - body
            if any(b.radius - shrink <= 0.0 or b.height - shrink <= 0.0 for b in bodies):
                continue
            world = replace(reduced, obstacles=reduced.obstacles[:static] + tuple(
                Cylinder(b.center, b.radius - shrink, b.height - shrink) for b in bodies))
            planner = make_planner(world, inflation=outer)
            if not planner.collides(start):
                return planner, {'obstacles': outer, 'bodies': body}
    return planner, {'obstacles': 0.0, 'bodies': 0.0}


def replan_roadmap(planner: LocalPlanner, reduced: Scenario, start: CState, time_limit: float,
                   clock: str = REPLAN_CLOCK) -> Roadmap:
    """Return an empty road map for a re-plan from ``start``: its way-points keep the sides.

    Every agent stands on the side of its node's rod that it stands on in ``start``
    (:class:`~swarm_planner.cprm.SamplerConfig`'s ``sides``, as :func:`held_goal` does for
    the goal); ``time_limit`` (in the unit of ``clock``) is each query's budget. With a
    reserve (:attr:`~swarm_planner.local_planner.LocalPlanner.reserve`) every way-point's
    carriers are the others and the reserve's rod hangs :data:`RESERVE_SAMPLED` of dL beyond L.
    """
    sampler = SamplerConfig(sides=tuple(int(k) for k in held_sides(start)))
    if planner.reserve.size:
        sampler = replace(sampler, free_extension=RESERVE_SAMPLED,
                          carrying=planner.fixed_carriers())
    return Roadmap(planner, reduced.field, 'crawl', sampler,
                   RoadmapConfig(time_limit=time_limit, clock=clock))


def level_and_plan(planner: LocalPlanner, reduced: Scenario, start: CState,
                   rng: np.random.Generator, time_limit: float, clock: str = REPLAN_CLOCK,
                   turn: bool = True) -> tuple[dict[str, Arc], PlanResult, Roadmap | None]:
    """Run Swarm-CPRM from ``start``, levelled first if it lies beyond a bound.

    After a carrier's death the load sinks onto a free rod and tilts (fig4, kill 2@40: six
    of the seven settled starts beyond the 4 deg bound), and a start outside the admissible
    set is refused by the road map. Such a start (beyond the tilt, the floor or the Phi
    bound, :data:`~swarm_planner.local_planner.RECOVERABLE`) is first levelled by the local
    planner (:meth:`~swarm_planner.local_planner.LocalPlanner.level`: a descent of the tilt
    that never makes a violated bound worse, every configuration checked). Where the sides
    the agents then stand on admit no goal (:func:`held_goal`), a side turn follows
    (:func:`turn_sides`), if ``turn``. The road map plans from where the legs end; the
    checks and the bounds are the road map's own, and its way-points keep every agent's side
    where the legs left it (:func:`replan_roadmap`).

    Returns
    -------
    legs : dict of str to Arc
        In their order, ``'levelled'``: the levelling leg, and ``'turned'``: the side turn,
        each only where it was needed (a failed levelling leg, where it failed).
    result : PlanResult
        The road map's, from the end of the legs (or ``start``) to the held goal; unsolved
        with the leg's reason if a leg failed.
    roadmap : Roadmap or None
        The road map searched (:meth:`~swarm_planner.cprm.Roadmap.resume` goes on with it),
        None if a leg failed.

    Raises
    ------
    DegradedError
        No goal keeps the agents' sides, and no side turn reaches sides that admit one.
    TurnWaits
        No goal keeps the agents' sides, and ``turn`` is False.
    """
    legs: dict[str, Arc] = {}
    first = start
    if planner.violation(start) in RECOVERABLE:
        leg = legs['levelled'] = planner.level(start, rng)
        if not leg.success:
            why = (planner.violation(start, bounds=planner.relaxed_bounds(start))
                   or leg.reason)
            return legs, PlanResult(False, f'the start could not be levelled ({why})'), None
        first = leg.states[-1]
    try:
        goal = held_goal(planner, reduced, first)
    except DegradedError as err:
        if not turn:
            raise TurnWaits(f'{err}; a side turn waits till every request has been tried '
                            f'without one') from None
        legs['turned'] = turn_sides(planner, reduced, first, rng)
        first = legs['turned'].states[-1]
        goal = held_goal(planner, reduced, first)
    roadmap = replan_roadmap(planner, reduced, first, time_limit, clock)
    return legs, roadmap.plan(first, goal, rng), roadmap


@dataclass
class Search:
    """One re-plan's search from one belief's start, kept where its budget ran out.

    Attributes
    ----------
    requester : int
        The agent whose belief gave ``start``.
    margins : dict
        The search's margins (:func:`replan_planner`).
    start : CState
        Where the agents stand: the plan's first way-point.
    legs : dict of str to Arc
        The levelling leg and the side turn, where they were needed (:func:`level_and_plan`).
    roadmap : Roadmap or None
        The road map searched (None: the search failed before it, levelling).
    rng : numpy.random.Generator
        The search's randomness, where it stopped.
    result : PlanResult
        The road map's outcome so far.
    budgets : int
        The budgets it has had.
    """

    requester: int
    margins: dict
    start: CState
    legs: dict[str, Arc]
    roadmap: Roadmap | None
    rng: np.random.Generator
    result: PlanResult
    budgets: int = 1

    @property
    def resumable(self) -> bool:
        """Tell whether the search ran out of its budget on a road map it can go on with."""
        return (not self.result.solved and self.roadmap is not None
                and self.roadmap.query is not None
                and self.result.reason.startswith('time limit'))

    def waypoints(self, name: str, info: dict | None = None) -> Waypoints:
        """Return the plan: ``start``, the legs' ends, then the road map's way-points.

        The road map's first way-point is the last leg's end. ``info``, if given, gets
        ``levelled``: the levelling leg's tilt before and after [deg] and its agent steps,
        and ``turned``: the side turn's sides before and after and its agent steps.

        Raises
        ------
        RuntimeError
            The search found no plan (``name``: the reduced swarm's, for the message).
        """
        level, turn = self.legs.get('levelled'), self.legs.get('turned')
        if info is not None and level is not None:
            info['levelled'] = {'from_deg': _degrees_tilt(level.states[0]),
                                'to_deg': _degrees_tilt(level.states[-1]), 'moves': level.moves}
        if info is not None and turn is not None:
            info['turned'] = {'from': held_sides(turn.states[0]).tolist(),
                              'to': held_sides(turn.states[-1]).tolist(), 'moves': turn.moves}
        if not self.result.solved:
            raise RuntimeError(f'Swarm-CPRM found no plan for {name}: {self.result.reason}')
        ends = [leg.states[-1] for leg in self.legs.values()]
        states = ([self.start] + ends[:-1] if ends else []) + list(self.result.waypoints)
        return Waypoints(tuple(s.configuration() for s in states))


def _degrees_tilt(state: CState) -> float:
    return float(np.degrees(np.arccos(np.clip(state.rotation[2, 2], -1.0, 1.0))))


class Replanner:
    """The planner's side of the re-plans: which request to plan, and planning it.

    Every live agent asks, with its own belief of where the swarm stands; the beliefs differ
    by the agents' estimation errors, and one of them may lie outside the admissible set
    (tilted beyond the bound, say) where another does not. So a request is not final: for each
    set of dead agents the untried requests are planned one after the other, the least tilted
    belief first, until one gives a plan. A belief whose sides admit no goal waits
    (:class:`TurnWaits`); once every live agent's request has been tried, the waiting ones
    are planned again, in the same order, with a side turn (:func:`turn_sides`). Used by the
    planner node (from its worker thread) and by the in-process runner, so both follow the
    same policy.

    Parameters
    ----------
    scenario : Scenario
        The full swarm's scenario.
    seed : int
        The re-plans' seeds are ``seed + 1``, ``seed + 2``, ... in the order they are tried.
    time_limit : float
        Swarm-CPRM's budget per attempt, in the unit of ``clock`` (default
        :data:`REPLAN_TIME_LIMIT`).
    clock : {'wall', 'cpu', 'steps'}
        What the budget counts (:data:`~swarm_planner.cprm.CLOCKS`): by default
        (:data:`REPLAN_CLOCK`) the local planner's time-steps, the same on any machine; or
        wall or CPU seconds.
    retry : bool
        After a failed attempt, plan the set's next request (False: the first attempt for a
        set is final, as before this policy).
    order : {'tilt', 'arrival'}
        Which request of a set first: the least tilted start (the belief with the load
        settled on the agents left), or the first to arrive.
    spare_policy : {'keep', 'retire', 'retire_on_stall', 'reserve'}
        :data:`SPARE_POLICIES`: with more than six agents left, plan for all of them, or
        retire the spares of the request's settled start and plan for its six carriers (the
        same load pose: the spares' rods are free), or keep them until the swarm stalls and
        then retire one, or keep one as a reserve and retire the others. A retiring plan
        solves the request's set and the set with the spares too (the agents ask again once
        the spares are gone). The record of a reserve plan names it (``reserve``).

    Requests are keyed by :attr:`ReplanRequest.key`: a stall request for a set of dead
    agents is planned apart from the death's. ``'retire_on_stall'`` and ``'reserve'`` plan a
    stall request without one spare, ``'retire'`` without every spare, each, with none
    left, for the same agents (the record's ``mode`` is then ``'keep'``); under ``'keep'``
    each fails at once (``error``: the policy), so that every request gets its answer.
    """

    def __init__(self, scenario: Scenario, seed: int, time_limit: float = REPLAN_TIME_LIMIT,
                 clock: str = REPLAN_CLOCK, retry: bool = True, order: str = 'tilt',
                 spare_policy: str = SPARE_POLICY) -> None:
        if order not in ('tilt', 'arrival'):
            raise ValueError(f"order must be 'tilt' or 'arrival', got {order!r}")
        if spare_policy not in SPARE_POLICIES:
            raise ValueError(f'spare_policy must be one of {SPARE_POLICIES}, got '
                             f'{spare_policy!r}')
        self.spare_policy = spare_policy
        self.retry = bool(retry)
        self.order = order
        self.scenario = scenario
        self.seed = int(seed)
        if clock not in CLOCKS:
            raise ValueError(f'clock must be one of {CLOCKS}, got {clock!r}')
        if not time_limit > 0:
            raise ValueError(f'time_limit must be > 0, got {time_limit}')
        self.time_limit = float(time_limit)
        self.clock = clock
        #: One entry per attempt: dead, requester, status, planning_s, ...
        self.attempts: list[dict] = []
        #: The search that ran out of its budget, by reduced swarm (its scenario's name) and
        #: whether it is a stall's: the set's next attempt goes on with it (:meth:`search`).
        self._timed_out: dict[tuple[str, bool], Search] = {}
        self._untried: dict[RequestKey, list[ReplanRequest]] = {}
        #: The requests whose sides admit no goal, waiting for a second pass that may turn
        #: them (:func:`turn_sides`) once every live agent's request has been tried.
        self._waiting: dict[RequestKey, list[ReplanRequest]] = {}
        self._turning: set[tuple[RequestKey, int]] = set()
        self._solved: set[RequestKey] = set()
        self._tilts: dict[tuple[tuple[int, ...], int], float] = {}
        # The node takes requests in its callbacks and plans them in a worker thread.
        self._lock = threading.Lock()

    def request(self, request: ReplanRequest) -> None:
        """Take a request; one for a set that was planned already is ignored."""
        with self._lock:
            if request.key in self._solved:
                return
            queue = self._untried.setdefault(request.key, [])
            if all(r.requester != request.requester for r in queue) and not any(
                    _key(a) == request.key and a['requester'] == request.requester
                    for a in self.attempts):
                queue.append(request)

    def _mode(self, key: RequestKey) -> str:
        """Return how the attempts of a key treat the spares.

        ``'keep'`` or ``'retire'`` (the policy's, for a death; ``'retire_on_stall'`` keeps
        them then); for a stall ``'retire'`` under ``'retire_on_stall'`` (one spare) and
        ``'retire'`` (every spare; with none left either attempt keeps every agent) and
        ``'refused'`` under ``'keep'`` (the attempt fails at once, so that the request has
        its answer).
        """
        if key[1]:
            return 'refused' if self.spare_policy == 'keep' else 'retire'
        if self.spare_policy in ('retire', 'reserve'):
            return self.spare_policy
        return 'keep'

    def records(self) -> list[dict]:
        """Return a copy of every attempt's record (one may still be planning)."""
        with self._lock:
            return [dict(a) for a in self.attempts]

    def next_request(self) -> ReplanRequest | None:
        """Return (and take off the queue) the next request to plan, or None.

        The newest set of dead agents first (an older set's plan is for agents of whom some
        died since); within a set, the least tilted start first.
        """
        with self._lock:
            return self._next_request()

    def _start_tilt(self, request: ReplanRequest) -> float:
        """Return the tilt [rad] of the start a request gives: its belief, settled.

        After a carrier's death the load sinks onto a free rod and tilts: the belief's tilt
        before that does not rank the starts (fig4, kill 2@40: 1.9-3.9 deg before, 2.3-7.0
        after, only one of seven within the 4 deg bound). Infinite if it cannot settle.
        """
        key = (request.dead, request.requester)
        if key not in self._tilts:
            c = request.configuration
            try:
                start = reduce(self.scenario, request.dead, c.agents,
                               fit_pose(self.scenario.platform, c))[2]
                self._tilts[key] = float(np.arccos(np.clip(start.rotation[2, 2], -1.0, 1.0)))
            except (DegradedError, MoveError):
                self._tilts[key] = float('inf')
        return self._tilts[key]

    def _next_request(self) -> ReplanRequest | None:
        keys = set(self._untried) | set(self._waiting)
        for key in sorted(keys, key=lambda k: (len(k[0]), k[1]), reverse=True):
            queue = self._untried.setdefault(key, [])
            if key in self._solved:
                continue
            if not queue and self._waiting.get(key) and self._all_asked(key):
                # The second pass: the beliefs that waited for a side turn, in order.
                for r in self._waiting.pop(key):
                    self._turning.add((key, r.requester))
                    queue.append(r)
            if not queue:
                continue
            if self.order == 'tilt':
                queue.sort(key=lambda r: (self._start_tilt(r), r.requester))
            request = queue.pop(0)
            if not self.retry:
                queue.clear()
                self._solved.add(key)   # tried: no other attempt for this set
            return request
        return None

    def _all_asked(self, key: RequestKey) -> bool:
        """Tell whether every live agent of a set has had an attempt for it."""
        asked = {a['requester'] for a in self.attempts if _key(a) == key}
        return asked >= set(live_agents(self.scenario.n_agents, key[0]))

    def attempt(self, request: ReplanRequest) -> tuple[dict, tuple[int, ...], Waypoints | None]:
        """Plan one request; return its record, the live agents and the plan (None: failed)."""
        with self._lock:
            mode = self._mode(request.key)
            record = {'dead': list(request.dead), 'stalled': request.stalled,
                      'requester': request.requester, 'mode': mode, 'status': 'planning'}
            self.attempts.append(record)
            seed = self.seed + len(self.attempts)
            # A side turn (turn_sides) is the last resort of a set: its plan swings agents
            # across their rods, and another belief's may need none (oct8free, kill 2@30,
            # seed 1: the first belief's turned plan stalled with the true load at 51 deg,
            # the sixth's, without a turn, reached; docs/RESULTS.md, faults, "Session 21").
            turn = not self.retry or (request.key, request.requester) in self._turning
        live = tuple(live_agents(self.scenario.n_agents, request.dead))
        out = request.dead
        tic, cpu = time.monotonic(), time.process_time()
        try:
            if mode == 'refused':
                raise RuntimeError(f'stall requests are not planned under the spare policy '
                                   f'{self.spare_policy!r}')
            c = request.configuration
            pose = fit_pose(self.scenario.platform, c)
            reduced, _, start = reduce(self.scenario, request.dead, c.agents, pose)
            retired, reserve = choose_spares(start, live, mode, bool(request.stalled),
                                             self.spare_policy)
            if request.stalled and not retired:
                record['mode'] = 'keep'   # no spare left: from where it stands, as it is
            if len(retired) == 1 and not reserve:
                # The proposed spare or another agent; without a carrier the load sinks
                # onto a spare's rod.
                j, reduced, start = goal_keeping_retiree(self.scenario, request.dead,
                                                         c.agents, start, live, retired[0])
                retired = (j,)
            elif retired:
                # The spares' rods are free: without them the six carriers hold the load in
                # the same pose (the settle re-solves it).
                reduced, _, start = reduce(self.scenario, sorted({*request.dead, *retired}),
                                           c.agents, start.pose())
            if retired:
                out = tuple(sorted(set(request.dead) | set(retired)))
                live = tuple(live_agents(self.scenario.n_agents, out))
                record['retired'] = list(retired)
            planner, margins = replan_planner(self.scenario, reduced, start)
            if reserve:
                planner.set_reserve([live.index(j) for j in reserve])
                record['reserve'] = list(reserve)
            record['margins'] = margins
            waypoints = self.search(planner, reduced, start, seed, record, turn)
        except (DegradedError, MoveError, RuntimeError) as err:
            with self._lock:
                if isinstance(err, TurnWaits):
                    self._waiting.setdefault(request.key, []).append(request)
                record.update(status='failed', planning_s=time.monotonic() - tic,
                              cpu_s=time.process_time() - cpu, error=str(err))
            return dict(record), live, None
        with self._lock:
            for key in {request.key, (out, False)}:
                self._solved.add(key)
                self._untried.pop(key, None)
            record.update(status='published', planning_s=time.monotonic() - tic,
                          cpu_s=time.process_time() - cpu,
                          waypoints=len(waypoints.configurations))
            return dict(record), live, waypoints

    def search(self, planner: LocalPlanner, reduced: Scenario, start: CState, seed: int,
               record: dict, turn: bool = True) -> Waypoints:
        """Plan one attempt with Swarm-CPRM, its notes in ``record``; return the plan.

        A start beyond a bound is levelled first (:func:`level_and_plan`). Where the set's
        previous attempt ran out of its budget, this one goes on with that search (its
        belief, road map and randomness: :meth:`~swarm_planner.cprm.Roadmap.resume`) for
        another budget, :data:`RESUMES` times at most, instead of planning its own belief
        from nothing: the beliefs are the same swarm standing in the same place to a few
        millimetres, and what a search lacks is time (fig4, kill 2@40, seed 3: all seven
        120 s attempts ran out of time, where one search solves in 426 s; seed 0: its first
        in 181 s, docs/RESULTS.md, faults). ``record`` gets ``resumed``: the requester whose
        search went on (absent for a search of its own), ``vertices``: the road map's size
        when it ended, and ``time_steps``: the local planner's time-steps spent on it by then
        (:attr:`~swarm_planner.cprm.Roadmap.rounds`; the budget's unit by default).
        ``turn``: whether a start whose sides admit no goal may be turned (:func:`turn_sides`;
        :meth:`attempt` allows it in a set's second pass, or always without ``retry``).

        Raises
        ------
        RuntimeError
            No plan was found within the budget (:attr:`time_limit` of :attr:`clock`).
        """
        key = (reduced.name, int(record['stalled']))
        last = self._timed_out.pop(key, None)
        if last is not None and last.margins == record.get('margins'):
            last.result = last.roadmap.resume(last.rng, self.time_limit)
            last.budgets += 1
            record['resumed'] = last.requester
            search = last
        else:
            rng = np.random.default_rng(seed)
            legs, result, roadmap = level_and_plan(planner, reduced, start, rng,
                                                   self.time_limit, self.clock, turn)
            search = Search(record['requester'], record.get('margins', {}), start, legs,
                            roadmap, rng, result)
        record['vertices'] = search.result.vertices
        record['time_steps'] = 0 if search.roadmap is None else search.roadmap.rounds
        if search.resumable and search.budgets <= RESUMES:
            self._timed_out[key] = search
        return search.waypoints(reduced.name, record)

    def exhausted(self, dead: Iterable[int], stalled: int = 0) -> bool:
        """Tell whether the set ``dead`` will get no plan: no request of it is left to try.

        True once an attempt for the set has failed and none succeeded, none is running and
        none is queued, and no further request can come: every agent left has had its attempt
        (or, without ``retry``, the first attempt was final). An agent that never asks (its
        belief could not settle) keeps the set open; the sim's hold limit covers that.
        ``stalled``: r >= 1, the set's r-th stall requests instead (their failure leaves the
        swarm on its plan, a death's ends the run). Every agent left counts the stall on the
        same shared estimates, so every one is waited for here too: live, the requests come
        one by one, and the first one's failure is not the answer (fig4 live, seed 0: the
        stall given up at the first of seven beliefs).
        """
        key = (tuple(sorted(int(i) for i in dead)), int(stalled))
        with self._lock:
            mine = [a for a in self.attempts if _key(a) == key]
            if not mine or self._untried.get(key) or self._waiting.get(key) or any(
                    a['status'] != 'failed' for a in mine):
                return False
            return not self.retry or self._all_asked(key)

    def run(self) -> list[tuple[dict, tuple[int, ...], Waypoints | None]]:
        """Plan the queued requests until each set has a plan or no request is left."""
        done = []
        while (request := self.next_request()) is not None:
            done.append(self.attempt(request))
        return done


# --- messages ----------------------------------------------------------------------------------

#: A request's key (:attr:`ReplanRequest.key`): the dead agents, and 0 for a death's request
#: or r for the set's r-th stall request.
RequestKey = tuple[tuple[int, ...], int]
#: The stall requests one set of dead agents makes at most (:attr:`ReplanRequest.stalled`):
#: a swarm that stalls on the plan of its r-th stall request asks again from where it
#: stands, up to this many times (before session 22 once: a plan that stalled again was kept;
#: fig4, kill 2@40, seed 4: the six stalled on their stall's plan 0.71 m from the goal to
#: the step limit, docs/RESULTS.md, faults, "Session 22").
STALL_ROUNDS = 3


def _key(record: dict) -> RequestKey:
    """Return the key of an attempt's record."""
    return tuple(record['dead']), int(record['stalled'])


@dataclass(frozen=True)
class ReplanRequest:
    """An agent's request for a plan without the dead agents, or from where the swarm stalled.

    Attributes
    ----------
    requester : int
    dead : tuple of int
        Sorted. Empty only for a stall request.
    configuration : Configuration
        The requester's belief of the whole swarm (N agents, Eq. 5).
    stalled : int
        0 for a death's request; r >= 1 (at most :data:`STALL_ROUNDS`): the swarm made no
        progress on its plan (:data:`swarm_agent.core.STALL_TURNS`), the set's r-th stall
        request: a plan from where it stands, without one spare if one is left
        (``spare_policy='retire_on_stall'``).
    """

    requester: int
    dead: tuple[int, ...]
    configuration: Configuration
    stalled: int = 0

    @property
    def key(self) -> RequestKey:
        """Return what the planner plans the request under: (dead, stalled round)."""
        return self.dead, self.stalled


def _dims(*pairs: tuple[str, int]) -> list[MultiArrayDimension]:
    return [MultiArrayDimension(label=label, size=size, stride=size) for label, size in pairs]


def _layout(msg: Float64MultiArray, labels: Sequence[str]
            ) -> tuple[list[int], NDArray[np.float64]]:
    """Return the dimension sizes and the (finite) data of a labelled message."""
    dims = msg.layout.dim
    if [d.label for d in dims] != list(labels):
        raise ContractError('layout.dim', f'expected dimensions labelled {list(labels)}, got '
                            f'{[d.label for d in dims]}')
    if msg.layout.data_offset != 0:
        raise ContractError('layout.data_offset', 'must be 0')
    return ([int(d.size) for d in dims],
            finite_array(np.asarray(msg.data, dtype=float), 'data', (None,)))


def _ids(values: NDArray[np.float64], n_agents: int, field: str) -> tuple[int, ...]:
    ids = tuple(int(v) for v in values)
    whole = all(float(i) == v for i, v in zip(ids, values))
    if not whole or any(not 0 <= i < n_agents for i in ids):
        raise ContractError(field, f'expected agent ids in 0..{n_agents - 1}, got '
                            f'{values.tolist()}')
    if len(set(ids)) != len(ids):
        raise ContractError(field, f'repeated agent ids {list(ids)}')
    return ids


def request_to_msg(request: ReplanRequest) -> Float64MultiArray:
    """Encode a re-plan request."""
    c = request.configuration.as_vector()
    msg = Float64MultiArray()
    msg.layout.dim = _dims(('requester', 1), ('dead', len(request.dead)), ('c', c.size),
                           ('stalled', 1))
    msg.data = [float(request.requester), *map(float, request.dead), *c.tolist(),
                float(request.stalled)]
    return msg


def request_from_msg(msg: Float64MultiArray, n_agents: int) -> ReplanRequest:
    """Decode and validate a re-plan request of a swarm of ``n_agents``."""
    sizes, data = _layout(msg, ('requester', 'dead', 'c', 'stalled'))
    if sizes[0] != 1 or sizes[2] != 5 * n_agents or sizes[3] != 1 or sum(sizes) != data.size:
        raise ContractError('layout.dim', f'expected sizes (1, m, {5 * n_agents}, 1) covering '
                            f'the data, got {sizes} for {data.size} values')
    requester, dead, c, flag = np.split(data, np.cumsum(sizes)[:-1])
    who = _ids(requester, n_agents, 'requester')[0]
    gone = _ids(dead, n_agents, 'dead')
    if flag[0] not in range(STALL_ROUNDS + 1):
        raise ContractError('stalled', f'expected a whole number 0..{STALL_ROUNDS}, got '
                            f'{flag[0]}')
    stalled = int(flag[0])
    if (not gone and not stalled) or who in gone:
        raise ContractError('dead', f'expected dead agents other than the requester {who}, '
                            f'got {list(gone)}')
    return ReplanRequest(who, tuple(sorted(gone)), Configuration.from_vector(c), stalled)


def failure_to_msg(dead: Sequence[int], stalled: int = 0) -> Float64MultiArray:
    """Encode the planner's word that the set ``dead`` will get no plan (``REPLAN_FAILED``).

    ``stalled``: r >= 1, the word is about the set's r-th stall request (the swarm stays on
    its plan).
    """
    msg = Float64MultiArray()
    msg.layout.dim = _dims(('dead', len(dead)), ('stalled', 1))
    msg.data = [*(float(i) for i in sorted(dead)), float(stalled)]
    return msg


def failure_from_msg(msg: Float64MultiArray, n_agents: int) -> RequestKey:
    """Decode and validate a re-plan failure; returns its key (the dead agents, stalled)."""
    sizes, data = _layout(msg, ('dead', 'stalled'))
    if sizes[1] != 1 or sum(sizes) != data.size or data[-1] not in range(STALL_ROUNDS + 1) \
            or (sizes[0] == 0 and data[-1] == 0.0):
        raise ContractError('layout.dim', f'expected the dead agents (at least one unless '
                            f'stalled) and a stall round 0..{STALL_ROUNDS}, got {sizes} for '
                            f'{data.tolist()}')
    return tuple(sorted(_ids(data[:-1], n_agents, 'dead'))), int(data[-1])


def plan_to_msg(live: Sequence[int], waypoints: Waypoints, reserve: Sequence[int] = ()
                ) -> Float64MultiArray:
    """Encode a re-plan of the agents ``live``; ``reserve``: its reserve agents' ids."""
    rows = waypoints.as_matrix()
    if rows.shape[1] != 5 * len(live):
        raise ValueError(f'{len(live)} live agents, way-points of {rows.shape[1] // 5}')
    if not set(reserve) <= set(live):
        raise ValueError(f'the reserve {list(reserve)} is not among the live agents {list(live)}')
    if len(live) - len(reserve) < CARRYING_AGENTS:
        raise ValueError(f'a reserve of {len(reserve)} leaves fewer than six of {len(live)} '
                         'agents to carry')
    msg = Float64MultiArray()
    msg.layout.dim = _dims(('live', len(live)), ('waypoint', rows.shape[0]),
                           ('c', rows.shape[1]), ('reserve', len(reserve)))
    msg.data = [*map(float, live), *rows.ravel().tolist(), *map(float, sorted(reserve))]
    return msg


def plan_from_msg(msg: Float64MultiArray, n_agents: int
                  ) -> tuple[tuple[int, ...], Waypoints, tuple[int, ...]]:
    """Decode and validate a re-plan.

    Returns the live agents' ids, their way-points and the reserve agents' ids.
    """
    sizes, data = _layout(msg, ('live', 'waypoint', 'c', 'reserve'))
    m, w, width, r = sizes
    if width != 5 * m or m < CARRYING_AGENTS or w < 1 or m + w * width + r != data.size \
            or m - r < CARRYING_AGENTS:
        raise ContractError('layout.dim', f'expected sizes (M >= 6, W >= 1, 5M, R <= M - 6) '
                            f'covering the data, got {sizes} for {data.size} values')
    ids = _ids(data[:m], n_agents, 'live')
    if list(ids) != sorted(ids):
        raise ContractError('live', 'agent ids must be increasing')
    reserve = _ids(data[m + w * width:], n_agents, 'reserve')
    if not set(reserve) <= set(ids) or list(reserve) != sorted(reserve):
        raise ContractError('reserve', f'expected increasing ids among the live agents '
                            f'{list(ids)}, got {list(reserve)}')
    return ids, Waypoints.from_matrix(data[m:m + w * width].reshape(w, width)), reserve
