"""Faults of a live run (issue 7): what ``run_scenario --fault`` injects, and deaths in the truth.

:class:`FaultWorld` is how the sim's truth takes an agent's death. Pure Python and numpy, no
rclpy.

The faults (``--fault`` is repeatable)
--------------------------------------
``kill:AGENT@STEP``
    SIGKILL agent AGENT's process once the sim's clock reads step STEP (``run_scenario``
    does it, by pid). The sim notices by the turn deadline (the agent does not answer its
    turn within ``turn_timeout`` seconds of wall time) or by the graph (its command topic
    has no publisher any more); the physics of a death is
    :mod:`swarm_planner.degraded`'s: the robot stops, lets go of its rod, its beacon goes
    dark, its body stays as an obstacle, and the load settles on the others
    (:class:`FaultWorld`).
``silence:AGENT@STEP+STEPS``
    A communication failure (Sec. III-B): agent AGENT's radio is cut off for the time-steps
    STEP .. STEP+STEPS-1; its estimates stamped in that window do not go out and the peers'
    estimates do not reach it. It keeps its turns and its own sensors (odometry, bearings),
    and by default holds still while it hears nobody (``run_scenario --silent-move`` lets it
    step on its stale belief instead). Implemented in the agent node (its ``silence`` and
    ``silent_hold`` parameters).
``drop:P``
    A lossy network: every estimate (at the agent that publishes it) and every bearings
    message (at the sim) is lost with probability P, independently, from a generator seeded
    by the run's seed and the publisher (:class:`swarm_agent.faults.Dropper`). The lockstep
    then waits at most its liveness deadline for what was lost (:mod:`swarm_agent.sync`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_msgs_py.types import Bearings, Configuration, LoadPose, PositionFix
from swarm_planner.degraded import DegradedError, live_agents, reduce
from swarm_planner.cspace import MoveError

from .load import LoadMoveError
from .world import SimWorld


class FaultSpecError(ValueError):
    """A ``--fault`` that cannot be parsed or does not fit the scenario."""


@dataclass(frozen=True)
class Kill:
    """``kill:AGENT@STEP``."""

    agent: int
    step: int


@dataclass(frozen=True)
class Silence:
    """``silence:AGENT@STEP+STEPS``: cut off for the time-steps STEP .. STEP+STEPS-1."""

    agent: int
    step: int
    steps: int

    @property
    def param(self) -> str:
        """The agent node's ``silence`` parameter, ``STEP+STEPS``."""
        return f'{self.step}+{self.steps}'


@dataclass(frozen=True)
class Drop:
    """``drop:P``."""

    probability: float


Fault = Kill | Silence | Drop

_KILL = re.compile(r'^kill:(\d+)@(\d+)$')
_SILENCE = re.compile(r'^silence:(\d+)@(\d+)\+(\d+)$')
_DROP = re.compile(r'^drop:([0-9.eE+-]+)$')


def parse_fault(text: str) -> Fault:
    """Parse one ``--fault`` value.

    Raises
    ------
    FaultSpecError
        With the expected forms.
    """
    text = text.strip()
    if m := _KILL.match(text):
        return Kill(int(m.group(1)), int(m.group(2)))
    if m := _SILENCE.match(text):
        if int(m.group(3)) < 1:
            raise FaultSpecError(f'{text}: a silence lasts at least one step')
        return Silence(int(m.group(1)), int(m.group(2)), int(m.group(3)))
    if m := _DROP.match(text):
        try:
            p = float(m.group(1))
        except ValueError:
            p = float('nan')
        if not 0.0 <= p < 1.0:
            raise FaultSpecError(f'{text}: the drop probability must be in [0, 1)')
        return Drop(p)
    raise FaultSpecError(f'{text!r}: expected kill:AGENT@STEP, silence:AGENT@STEP+STEPS or '
                         'drop:P')


@dataclass
class FaultPlan:
    """The faults of one run, checked against the swarm size."""

    kills: dict[int, int] = field(default_factory=dict)       #: agent -> step
    silences: dict[int, Silence] = field(default_factory=dict)
    drop: float = 0.0
    #: A silenced agent holds still while cut off (the agent node's ``silent_hold``).
    silent_hold: bool = True

    @classmethod
    def from_specs(cls, specs: list[str], n_agents: int) -> FaultPlan:
        """Parse every ``--fault``; an agent is killed or silenced at most once.

        Raises
        ------
        FaultSpecError
        """
        plan = cls()
        for text in specs:
            f = parse_fault(text)
            if isinstance(f, Drop):
                if plan.drop:
                    raise FaultSpecError('drop: given more than once')
                plan.drop = f.probability
                continue
            if not 0 <= f.agent < n_agents:
                raise FaultSpecError(f'{text}: agent {f.agent} is not an agent of the '
                                     f'scenario (0..{n_agents - 1})')
            table = plan.kills if isinstance(f, Kill) else plan.silences
            if f.agent in table:
                raise FaultSpecError(f'{text}: agent {f.agent} is given twice')
            table[f.agent] = f.step if isinstance(f, Kill) else f
        return plan

    def as_dict(self) -> dict:
        """Return the faults for the report."""
        return {'kill': {str(k): v for k, v in sorted(self.kills.items())},
                'silence': {str(k): {'step': s.step, 'steps': s.steps}
                            for k, s in sorted(self.silences.items())},
                'silent_hold': self.silent_hold, 'drop': self.drop}


class ReplanHold:
    """When the sim holds its clock: while the swarm waits for a re-plan (issue 7).

    After a death every agent left asks for a plan without the dead and holds still until
    it comes. The steps that a sim runs meanwhile move nobody, but they count against the
    run's step limit, and the planner's time is wall clock: on a loaded machine a re-plan of
    30 s ran 300 of oct8free's 600 steps out, and one still planning when the limit came
    ended the run (kill 2@30, seeds 4, 6 and 8 of 10, commit 626de14). So the sim holds
    between two time-steps from the first request for its own set of dead agents until the
    plan for its live agents is out, for at most ``limit`` seconds (wall clock; then it goes
    on, and the agents keep holding still until a plan comes). A stall request
    (:attr:`swarm_planner.degraded.ReplanRequest.stalled`) holds it likewise until it is
    answered: by a plan (that retires a spare, or for the same agents), or the planner's word
    that none comes; each round of a set's stall requests is held for once.

    Parameters
    ----------
    limit : float
        Longest hold [s]; 0 never holds.
    """

    def __init__(self, limit: float) -> None:
        if not limit >= 0.0:
            raise ValueError(f'the longest hold must be >= 0 s, got {limit}')
        self.limit = float(limit)
        self.requested: set[tuple[int, ...]] = set()
        self.planned: set[tuple[int, ...]] = set()
        #: The stall requests (the agents' dead, the retired among them; the round) awaiting
        #: their answer, and those answered (a late request of one is not waited for).
        self.stalls: set[tuple[tuple[int, ...], int]] = set()
        self.answered: set[tuple[tuple[int, ...], int]] = set()
        self.since: float | None = None     #: when the current hold began [s, monotonic]
        self.holds = 0
        self.held_s = 0.0
        self.gave_up = 0

    def stalled(self, dead: tuple[int, ...], stall_round: int = 1) -> None:
        """Hold for the ``stall_round``-th stall request of the set ``dead``, till answered."""
        if (dead, stall_round) not in self.answered:
            self.stalls.add((dead, stall_round))

    def answer_stalls(self, dead: tuple[int, ...] | None = None,
                      stall_round: int | None = None) -> None:
        """Mark stall requests answered.

        None: every pending one (a plan that retires a spare); ``dead``: that set's, its
        ``stall_round`` (a failure) or every round asked so far (a plan for the same agents).
        """
        if dead is None:
            done = set(self.stalls)
        elif stall_round is None:
            asked = max((r for d, r in self.stalls | self.answered if d == dead), default=1)
            done = {(dead, r) for r in range(1, asked + 1)}
        else:
            done = {(dead, stall_round)}
        self.answered |= done
        self.stalls -= done

    def hold(self, dead: list[int], live: list[int], now: float) -> bool:
        """Tell whether the next time-step waits (and account for the hold)."""
        waiting = self.limit > 0.0 and (tuple(sorted(dead)) in self.requested
                                        and tuple(live) not in self.planned
                                        or bool(self.stalls))
        if waiting and self.since is None:
            self.since, self.holds = now, self.holds + 1
        if waiting and now - self.since <= self.limit:
            return True
        if self.since is not None:
            self.held_s += now - self.since
            self.gave_up += waiting
            self.since = None
            self.requested.discard(tuple(sorted(dead)))   # given up on: do not hold again
            self.answer_stalls()
        return False

    def as_dict(self) -> dict:
        """Return the holds for the report."""
        return {'holds': self.holds, 'held_s': self.held_s, 'gave_up': self.gave_up}


class FaultWorld:
    """The sim's truth when agents can die: a :class:`SimWorld` over the agents still alive.

    Agents keep their ids; with nobody dead every call goes straight to the wrapped world
    (the same random numbers in the same order: a run without faults is bit for bit the
    one without this wrapper). :meth:`kill` applies :mod:`swarm_planner.degraded`'s release
    to the truth: a new world over the live agents, starting from the true configuration,
    drawing from the same generator. :meth:`retire` does the same for an agent that a re-plan
    leaves out (``live`` is then the agents neither dead nor retired), but for a rod that
    carries and that no free rod can take over from: it is let go of only when that leaves
    the load held, as any release (:meth:`swarm_sim.load.LoadSim.release`'s ``'blocked'``).
    Till then the retiree parks with its rod in the mechanism (:attr:`holding`): no turns, no
    beacon, its rod under the load as the others move it.

    Parameters
    ----------
    world : SimWorld
        The full swarm's world.
    """

    def __init__(self, world: SimWorld) -> None:
        self.world = world
        self.scenario = world.scenario
        self.n = world.n
        self.live = list(range(self.n))
        #: agent -> {'step', 'carried', 'position', 'detected_by'} (:meth:`_record`).
        self.dead: dict[int, dict] = {}
        #: Agents retired by a re-plan (alive, out of the swarm), like :attr:`dead`.
        self.retired: dict[int, dict] = {}
        #: The retired whose rods still carry (:meth:`retire`): in the mechanism, not in
        #: :attr:`live`.
        self.holding: list[int] = []
        self.bodies = np.zeros((self.n, 2))
        self.takeovers = 0
        self.fallen = ''                        #: why the load fell (empty: it did not)
        #: The agents without whom no re-plan will come (:meth:`give_up`; empty: none).
        self.no_plan: list[int] = []

    # --- the deaths ---------------------------------------------------------------------------

    def kill(self, agent: int, detected_by: str) -> None:
        """Agent ``agent`` died: release its rod; the others carry (or the load falls).

        Raises
        ------
        ValueError
            ``agent`` is unknown or no longer takes part (dead or retired).
        """
        self.dead[agent] = self._record(agent, detected_by=detected_by)
        self.fallen = self._take_out(agent)   # the run ends if the load fell

    def retire(self, agent: int) -> None:
        """Agent ``agent`` is retired by a re-plan: it lets go of its rod and parks.

        The physics of a death (:mod:`swarm_planner.degraded`'s ``SPARE_POLICIES``): its rod
        leaves the mechanism, its body stays as an obstacle, its beacon goes dark; it is
        reported apart from the deaths (``retired``). But a rod that carries is let go of
        only when a free rod takes the load over, as any release is: till then the retiree
        parks holding it (:attr:`holding`; :meth:`end_step` lets go as soon as it can). The
        re-plan's retiree is a guess on the estimates: fig4, kill 2@40, seed 0 retired a
        carrier with no free rod in reach, and the load fell (docs/RESULTS.md, faults).

        Raises
        ------
        ValueError
            ``agent`` is unknown or no longer takes part.
        """
        self.retired[agent] = self._record(agent, let_go=None)
        self.live = [i for i in self.live if i != agent]
        self.holding.append(agent)
        self._let_go()

    def _record(self, agent: int, **extra: object) -> dict:
        """Return a live agent's record as it leaves: step, whether it carried, where it is.

        Raises
        ------
        ValueError
            ``agent`` is unknown or no longer takes part (dead or retired).
        """
        if agent not in self.live:
            raise ValueError(f'agent {agent} is not alive')
        return {'step': self.world.k, 'carried': bool(self.carrying()[agent]),
                'position': self.agents()[agent].tolist(), **extra}

    def _let_go(self) -> None:
        """Let the holding retirees go whose rods a free rod takes over (or that are free)."""
        for agent in list(self.holding):
            if not self._take_out(agent):
                self.holding.remove(agent)
                self.retired[agent]['let_go'] = self.world.k

    def _take_out(self, agent: int) -> str:
        """Take ``agent``'s rod out of the mechanism; return '' or why no load pose holds.

        On failure the world stays as it was (the rod in it).
        """
        agents, pose, carrying = self.agents(), self.world.load_pose(), self.carrying()
        out = {*self.dead, *self.retired} - set(self.holding) | {agent}
        try:
            reduced = reduce(self.scenario, out, agents, pose)[0]
            world = SimWorld(reduced, self.world.rng)
        except (DegradedError, MoveError, LoadMoveError) as err:
            return str(err)
        self.bodies[agent] = agents[agent]
        for name in ('k', 'switches', 'path_length', 'fix_rng'):
            setattr(world, name, getattr(self.world, name))
        world.blocked = dict(self.world.blocked)
        if carrying[agent]:
            self.takeovers += 1
        self.world = world
        self.live = [i for i in live_agents(self.n, out) if i not in self.holding]
        return ''

    def _inside(self) -> list[int]:
        """Return the agents in the mechanism (the wrapped world's, in order): live or holding."""
        return sorted([*self.live, *self.holding])

    # --- the time-step, in the full swarm's ids -----------------------------------------------

    @property
    def k(self) -> int:
        """The time-step k."""
        return self.world.k

    def bearings(self, stamp_ns: int) -> dict[int, Bearings]:
        """Z_i(k) of every live agent, by id; the dead are neither measured nor measuring."""
        z = self.world.bearings(stamp_ns)
        if len(self.live) == self.n:
            return dict(enumerate(z))
        ids = np.array(self._inside())
        out = {}
        for r, b in enumerate(z):
            if ids[r] in self.live:
                seen = np.isin(ids[b.peer_ids], self.live)
                out[int(ids[r])] = Bearings(int(ids[r]), ids[b.peer_ids][seen], b.angles[seen],
                                            b.stamp_ns)
        return out

    def fix(self, agent: int, stamp_ns: int) -> PositionFix | None:
        """Agent ``agent``'s position fix now (:meth:`SimWorld.fix`), in the full swarm's ids."""
        if agent not in self.live:
            return None
        fix = self.world.fix(self._inside().index(agent), stamp_ns)
        return None if fix is None else PositionFix(agent, fix.position, fix.stamp_ns)

    def turn_order(self) -> list[int]:
        """Draw this time-step's random order of the live agents' turns (Sec. VII)."""
        inside = self._inside()
        return [inside[r] for r in self.world.turn_order() if inside[r] in self.live]

    def apply(self, agent: int, delta: ArrayLike | None, release: bool = False
              ) -> NDArray[np.float64]:
        """Apply a live agent's commanded step (letting go first if told); return d_i [m]."""
        return self.world.apply(self._inside().index(agent), delta, release)

    def end_step(self) -> None:
        """Close the time-step; a holding retiree lets go if it can now (:meth:`retire`)."""
        self.world.end_step()
        self._let_go()

    def reached(self) -> bool:
        """Tell whether the load is at the goal (never once it fell)."""
        return not self.fallen and self.world.reached()

    # --- the truth, in the full swarm's ids ---------------------------------------------------

    def agents(self) -> NDArray[np.float64]:
        """Every agent's true position (N, 2) [m]; the dead where they stopped."""
        x = self.bodies.copy()
        x[self._inside()] = self.world.configuration().agents
        return x

    def load_pose(self) -> LoadPose:
        """Return the true load pose."""
        return self.world.load_pose()

    def carrying(self) -> NDArray[np.bool_]:
        """Which rods carry (N,); a dead agent's never."""
        mask = np.zeros(self.n, bool)
        mask[self._inside()] = self.world.carrying()
        return mask

    def configuration(self) -> Configuration:
        """Return the full swarm's c (Eq. 5); the dead agents' nodes move with the load."""
        if len(self._inside()) == self.n:
            return self.world.configuration()
        return Configuration.from_pose(self.scenario.platform, self.load_pose(), self.agents())

    def replan_sets(self) -> set[tuple[int, ...]]:
        """Return the sets of agents that the swarm's re-plans are for the swarm without.

        The dead, and the dead with the retired (whom the others see vanish as a death); empty
        while everybody takes part.
        """
        return {s for s in (tuple(sorted(self.dead)),
                            tuple(sorted({*self.dead, *self.retired}))) if s}

    def give_up(self, dead: Iterable[int]) -> bool:
        """Record that no plan will come without ``dead``; tell whether that ends this run.

        It does if ``dead`` is one of :meth:`replan_sets` (an older set's failure does not:
        a plan for the agents left may still come); the summary then says ``no_plan``.
        """
        dead = tuple(sorted(int(i) for i in dead))
        if dead not in self.replan_sets():
            return False
        self.no_plan = list(dead)
        return True

    def summary(self) -> dict:
        """Return the run's outcome: the world's, plus the deaths."""
        out = self.world.summary()
        if self.fallen:
            out.update(reached=False, reason='load_fell', load_fell=self.fallen)
        elif self.no_plan and not out['reached']:
            out.update(reason='no_plan', no_plan=self.no_plan)
        out['agents_lost'] = {str(k): v for k, v in sorted(self.dead.items())}
        out['retired'] = {str(k): v for k, v in sorted(self.retired.items())}
        out['takeovers'] = self.takeovers
        return out
