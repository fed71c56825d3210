"""A live run's loop in one process, without ROS: the same cores, the same protocol.

:func:`run_inprocess` drives :class:`swarm_sim.world.SimWorld` and one
:class:`swarm_agent.core.AgentCore` per agent through exactly the stages that the ``sim`` and
``agent`` nodes exchange messages for (:mod:`swarm_agent.sync`): predict with the odometry
step and share, update with the bearings against the peers' estimates of the same instant,
then the turns in the sim's random order (each command with its ``release`` flag, as the
``cmd_step`` message carries it). With the same seed it draws the same random numbers
in the same order as the live system, so it is the reference the live run is compared with
(and what ``bench/bench_live.py`` times against it).

Deaths (issue 7): ``kills`` ({agent: step}) kill agents as ``run_scenario --fault
kill:AGENT@STEP`` does, at their turn of that step (the sim's turn deadline), in a
:class:`swarm_sim.faults.FaultWorld`. Every agent notices a death when the dead agent is
missing from its bearings, carries on in a :class:`swarm_agent.faults.Takeover` and sends its
re-plan request; the planner node's policy (:class:`swarm_planner.degraded.Replanner`) plans
them, and the plan reaches the agents ``replan_delay`` time-steps after the requests (the
steps that a live sim runs on while the planner plans). A plan that leaves live agents out
retires them when it arrives (``spare_policy='retire'``): they let go and park, and the others
notice them gone from their bearings at the next step, as a death. When every agent left has
asked and every attempt failed (:meth:`~swarm_planner.degraded.Replanner.exhausted`), nobody
can move again and the run ends there (``reason='no_plan'``), as the sim node's does. With no
kills the run is bit for bit the one without them.

Stalls: an agent that counts the swarm stalled on its plan sends its
stall request (:class:`swarm_agent.faults.StallWatch`) after its turn, as the agent node
does; it is planned before the next step (the sim node holds its clock for it), and a plan
that retires a spare retires it as above; a plan for the agents that carry (no spare was
left) replaces theirs. A stall request that fails leaves the swarm on its plan.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from swarm_agent.core import AgentCore, DEFAULT_ESTIMATOR, STALL_TURNS
from swarm_agent.faults import SPARE_TURNS, StallWatch, Takeover
from swarm_msgs_py.types import AgentEstimate, PlanarStep, Scenario, STEP_PERIOD_NS, Waypoints
from swarm_planner.degraded import DegradedError, live_agents, Replanner, retired_agents

from .faults import FaultWorld
from .world import SimWorld


@dataclass
class InProcessRun:
    """What an in-process run produced."""

    summary: dict
    #: What each agent did about deaths, and the planner's re-plans (with ``kills``).
    events: list[dict] = field(default_factory=list)
    #: Per step k, the estimates the agents shared for t_k (N, 2) [m], as the live bag has them.
    estimates: list[np.ndarray] = field(default_factory=list)
    truth: list[np.ndarray] = field(default_factory=list)       #: per step, (N, 2) [m]
    wall_s: float = 0.0
    turn_s: list[float] = field(default_factory=list)           #: per turn, agent's step [s]

    def estimation_error_mm(self) -> np.ndarray:
        """Mean over agents of |x~_i - x_i| [mm], per time-step."""
        return 1e3 * np.linalg.norm(np.stack(self.estimates) - np.stack(self.truth),
                                    axis=2).mean(axis=1)


@dataclass(frozen=True)
class StepView:
    """What :func:`run_inprocess` shows its ``observe`` after a time-step (to read, not change).

    Attributes
    ----------
    world : FaultWorld
        The truth (:meth:`~swarm_sim.faults.FaultWorld.configuration`, ``carrying()``...).
    agents : list of AgentCore
        Each agent's mind, as it started (its filter, its :attr:`~AgentCore.belief`).
    takeovers : list of Takeover or None
        Each agent's mind after a death (its ``core`` plans for the agents left), if any.
    """

    world: FaultWorld
    agents: list[AgentCore]
    takeovers: list[Takeover | None]

    @property
    def k(self) -> int:
        """The number of time-steps run."""
        return self.world.k

    @property
    def load_error(self) -> float:
        """The load's distance to its goal [m]."""
        return self.world.world.load_error()

    def minds(self) -> list[tuple[tuple[int, ...], AgentCore]]:
        """Return, per agent, the agents its mind plans for and the core that plans now.

        Its own core and every agent, or after a death its take-over's core and the live
        agents (that core's belief holds them in this order).
        """
        n = len(self.agents)
        return [(tuple(range(n)), a) if t is None else (t.live, t.core)
                for a, t in zip(self.agents, self.takeovers)]


def run_inprocess(scenario: Scenario, plan: Waypoints, seed: int = 0,
                  max_steps: int | None = None,
                  estimator: str = DEFAULT_ESTIMATOR,
                  kills: dict[int, int] | None = None, replan_delay: int = 0,
                  replanner: Replanner | None = None,
                  stall_turns: int = STALL_TURNS, spare_turns: int | None = SPARE_TURNS,
                  observe: Callable[[StepView], None] | None = None) -> InProcessRun:
    """Run the scenario in-process from a plan; return the outcome and the traces.

    Parameters
    ----------
    kills : dict, optional
        {agent: time-step} at whose turn the agent dies.
    replan_delay : int
        Time-steps from a death's re-plan requests to the plan's arrival (the agents hold
        still meanwhile).
    replanner : Replanner, optional
        The planner's side of a re-plan, after deaths or a stall (default
        ``Replanner(scenario, seed)``, as the planner node's).
    stall_turns : int
        The agents' :attr:`~swarm_agent.core.AgentCore.stall_turns`.
    spare_turns : int, optional
        Turns a swarm reduced by a fault keeps its spares on its plan before it asks to
        retire one (:class:`~swarm_agent.faults.StallWatch`, default
        :data:`~swarm_agent.faults.SPARE_TURNS`; None: never, only when it stalls).
    observe : callable, optional
        Called after every time-step with a :class:`StepView` (progress lines: a fig4 run
        with a death can take most of an hour; ``bench/bench_trace.py``'s traces). It must
        not change what it is shown.
    """
    started = time.perf_counter()
    kills = dict(kills or {})
    world = FaultWorld(SimWorld(scenario, np.random.default_rng(seed)))
    n = scenario.n_agents
    agents = [AgentCore(i, scenario, seed, estimator, stall_turns) for i in range(n)]
    for core in agents:
        core.set_plan(plan)
    if replanner is None:
        replanner = Replanner(scenario, seed)
    dead: list[set[int]] = [set() for _ in range(n)]
    takeovers: list[Takeover | None] = [None] * n
    stranded = [False] * n
    watches = [StallWatch(i, spare_turns) for i in range(n)]
    # (step, live, plan, its reserve)
    arriving: list[tuple[int, tuple[int, ...], Waypoints, tuple[int, ...]]] = []
    heard: dict[tuple[int, ...], Waypoints] = {}    # the newest plan arrived, by its agents
    reserves: dict[tuple[int, ...], tuple[int, ...]] = {}   # and its reserve agents
    limit = max_steps or scenario.limits.max_steps
    out = InProcessRun(summary={})
    shared: dict[int, AgentEstimate] = {
        core.i: core.predict(PlanarStep(core.i, np.zeros(2), 0), world.fix(core.i, 0))
        for core in agents}
    while True:
        t = world.k * STEP_PERIOD_NS
        out.truth.append(world.agents().copy())
        out.estimates.append(np.stack([shared[i].position for i in range(n)]))
        for i, bearings in world.bearings(t).items():
            i = int(i)
            core = agents[i]
            gone = set(range(n)) - set(bearings.peer_ids.tolist()) - {i} - dead[i]
            if gone:
                dead[i] |= gone
                out.events.append({'event': 'dead', 'agent': i, 'peers': sorted(gone),
                                   'step': world.k})
            if gone and not stranded[i]:
                try:
                    takeovers[i] = Takeover(core, dead[i], seed, takeovers[i], heard)
                    replanner.request(takeovers[i].request)
                except DegradedError as err:
                    # It holds still (its last takeover kept) until a plan for the agents
                    # left comes: then it believes the plan's start (Takeover's ``plans``).
                    stranded[i] = True
                    out.events.append({'event': 'stranded', 'agent': i, 'step': world.k,
                                       'error': str(err)})
            core.update(bearings, {j: e for j, e in shared.items()
                                   if j != i and j not in dead[i]})
        for record, live, waypoints in replanner.run():
            out.events.append({'event': 'replan', 'step': world.k, **record})
            if waypoints is not None:
                arriving.append((world.k + replan_delay, live, waypoints,
                                 tuple(record.get('reserve', ()))))
        if any(replanner.exhausted(d) and world.give_up(d) for d in world.replan_sets()):
            # Every request failed: nobody moves again (the sim node's no_plan).
            out.events.append({'event': 'no_plan', 'step': world.k, 'dead': world.no_plan})
            break
        due = [a for a in arriving if a[0] <= world.k]
        arriving = [a for a in arriving if a[0] > world.k]
        for _, live, waypoints, reserve in due:
            # A plan without some live agents retires them (the sim node's _on_replan):
            # they let go and park; the others see their beacons go dark next step.
            for j in retired_agents(world.live, live):
                world.retire(j)
                out.events.append({'event': 'retired', 'agent': j, 'step': world.k})
            if world.fallen:
                break
            heard[live], reserves[live] = waypoints, reserve
            for i in live:
                if stranded[i] and tuple(live_agents(n, dead[i])) == live:
                    try:
                        takeovers[i] = Takeover(agents[i], dead[i], seed, takeovers[i], heard)
                    except DegradedError:
                        continue
                    stranded[i] = False
                    out.events.append({'event': 'recovered', 'agent': i, 'step': world.k})
            # A plan for the agents that carry now replaces theirs (a stall's, with no spare
            # left to retire), as the agent node takes it.
            for i in live:
                if takeovers[i] is not None:
                    takeovers[i].offer(live, waypoints, reserve)
                elif live == tuple(range(n)) and not stranded[i]:
                    agents[i].set_plan(waypoints, reserve)
        for take in takeovers:
            if take is not None and not take.has_plan() and take.live in heard:
                take.offer(take.live, heard[take.live], reserves[take.live])
        if world.reached() or world.fallen or world.k >= limit:
            break
        peers_now = dict(shared)
        t_next = (world.k + 1) * STEP_PERIOD_NS
        for i in world.turn_order():
            if kills.get(i) == world.k:
                world.kill(i, 'turn_timeout')
                if world.fallen:
                    break
                continue
            peers = {j: e for j, e in peers_now.items() if j != i}
            tic = time.perf_counter()
            if stranded[i]:
                delta, release = np.zeros(2), False
            elif takeovers[i] is not None:
                delta = takeovers[i].turn(peers)
                release = takeovers[i].core.last_release
            else:
                delta, release = agents[i].turn(peers), agents[i].last_release
            out.turn_s.append(time.perf_counter() - tic)
            if not stranded[i]:
                stall = watches[i].request(agents[i], takeovers[i])
                if stall is not None:
                    out.events.append({'event': watches[i].asked[stall.dead], 'agent': i,
                                       'step': world.k, 'dead': list(stall.dead),
                                       'round': stall.stalled})
                    replanner.request(stall)
            odometry = world.apply(i, delta, release)
            shared[i] = agents[i].predict(PlanarStep(i, odometry, t_next),
                                          world.fix(i, t_next))
        if world.fallen:
            break
        world.end_step()
        if observe is not None:
            observe(StepView(world, agents, takeovers))
    out.summary = world.summary() if kills or world.retired else world.world.summary()
    out.wall_s = time.perf_counter() - started
    return out
