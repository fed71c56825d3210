"""The ground truth of a live run: the agents, the 6-PPSS load and the obstacles, step by step.

:class:`SimWorld` is the simulator core behind the ``sim`` node and the in-process runner:
numpy only, no rclpy. Per time-step k it

- measures every agent's N-1 bearings at the true positions (Eq. 2, :mod:`.measurements`);
- draws the random turn order (Sec. VII: randomly setting the order suffices);
- applies each agent's commanded step d_i in that order (:meth:`SimWorld.apply`): the agent
  moves by d_i + v_i, v_i ~ N(0, sigma_v^2 I) (Eq. 1); the load follows with the sim's own
  kinematics (:class:`swarm_sim.load.LoadSim`, Sec. IV: J_1/J_2 forward kinematics, the
  quasi-static hand-over for N > 6; a carrier whose command lets go of its rod first
  hands the load to the free rod that goes taut first, :meth:`SimWorld.release`, and so
  does a carrying rod in tension where the scenario's ``limits.release_in_tension`` says
  so). A step is *blocked* (the agent stays where it is and its
  odometry reads zero) when the mechanism refuses it (a free rod at its stop, a singular or
  unreachable pose) or when the new configuration collides (the five checks of Sec. V-A
  and the walls, :mod:`swarm_planner.collision`).

The start is the scenario's (its agents, or the inverse kinematics at rod length L), built by
:func:`swarm_planner.cprm.start_state` so that the sim, the planner and the agents begin from
the very same configuration; from there on the truth is the sim's own physics.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm_msgs_py.types import Bearings, Configuration, LoadPose, PositionFix, Scenario
from swarm_planner.cprm import make_planner, start_state

from .load import LoadMoveError, LoadSim, LoadState
from .measurements import measure_bearings


class SimWorld:
    """The truth of one run.

    Parameters
    ----------
    scenario : Scenario
    rng : numpy.random.Generator
        The only source of randomness (noise and turn order): a seed reproduces a run.
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.scenario = scenario
        self.rng = rng
        self.n = scenario.n_agents
        self.load = LoadSim(scenario.platform, max_substep=scenario.limits.step,
                            tension_release=scenario.limits.release_in_tension)
        planner = make_planner(scenario)
        self.collision = planner.world
        c0 = start_state(planner, scenario)
        self.state: LoadState = self.load.state(c0.agents, LoadPose(c0.position, c0.rotation),
                                                np.flatnonzero(c0.carrying))
        #: The anchor's position fixes draw from a generator of their own, so that the other
        #: noises are the same numbers with a fix as without one.
        self.fix_rng = rng.spawn(1)[0] if scenario.noise.sigma_fix is not None else None
        self.k = 0
        self.switches = 0
        self.blocked: dict[str, int] = {}
        self.path_length = 0.0
        #: The largest tilt of the true load so far [rad]: the plan keeps ``limits.max_tilt``
        #: in the belief it was made on; the truth may tilt more (the agents step on
        #: estimates).
        self.max_tilt = _tilt(self.state.rotation)

    # --- per time-step -----------------------------------------------------------------------

    def bearings(self, stamp_ns: int) -> list[Bearings]:
        """Return Z_i(k) for every agent i, measured now at the true positions (Eq. 2)."""
        z = measure_bearings(self.rng, self.state.agents, self.scenario.noise.sigma_theta)
        ids = np.arange(self.n)
        return [Bearings(i, ids[ids != i], z[i, ids != i], stamp_ns) for i in range(self.n)]

    def fix(self, i: int, stamp_ns: int) -> PositionFix | None:
        """Return agent i's absolute position fix now, if it gets one (else None).

        The anchor agent does where the scenario has a fix (``noise.sigma_fix``, Sec. II-A):
        its true position plus N(0, sigma_fix^2 I), with every odometry step it is sent.
        """
        sigma = self.scenario.noise.sigma_fix
        if self.fix_rng is None or sigma is None or i != self.scenario.anchor_agent:
            return None
        return PositionFix(i, self.state.agents[i] + self.fix_rng.normal(0.0, sigma, 2),
                           stamp_ns)

    def turn_order(self) -> list[int]:
        """Draw this time-step's random order of turns (Sec. VII)."""
        return [int(i) for i in self.rng.permutation(self.n)]

    def apply(self, i: int, delta: ArrayLike | None, release: bool = False
              ) -> NDArray[np.float64]:
        """Apply agent i's commanded step; return its odometry d_i [m] (zero if blocked).

        ``delta`` None means the agent sent nothing usable this turn: it stays put.
        ``release``: the agent lets go of its rod first (:meth:`release`), then steps; a
        refused release blocks the whole turn (the agent planned its step as a free agent).
        """
        if delta is None:
            return np.zeros(2)
        d = np.asarray(delta, dtype=float)
        moves = np.zeros((self.n, 2))
        moves[i] = d + self.rng.normal(0.0, self.scenario.noise.sigma_v, 2)   # Eq. 1
        if release and self.state.carrying[i]:
            reason = self.release(i)
            if reason:
                return self._block(reason)
        try:
            new = self.load.step(self.state, moves)
        except LoadMoveError as err:
            return self._block(err.reason)
        if self.collision.collides(new.agents, new.nodes(self.scenario.platform),
                                   (new.position, new.rotation)):
            return self._block('collision')
        self._set_state(new)
        return d

    def release(self, i: int) -> str:
        """Carrier i lets go of its rod; the load settles on the others (Sec. II-C).

        :meth:`swarm_sim.load.LoadSim.release` (the free rod that goes taut first takes
        over). Returns '' when done, else why it was refused (``'release_blocked'``, the
        state unchanged: no free rod can take over, or the settled load collides).
        """
        try:
            new = self.load.release(self.state, i)
        except LoadMoveError:
            return 'release_blocked'
        if self.collision.collides(new.agents, new.nodes(self.scenario.platform),
                                   (new.position, new.rotation)):
            return 'release_blocked'
        self._set_state(new)
        return ''

    def _set_state(self, new: LoadState) -> None:
        """Take the new truth; count a change of the carrying set and the load's path."""
        if not np.array_equal(new.carrying, self.state.carrying):
            self.switches += 1
        self.path_length += float(np.linalg.norm(new.position - self.state.position))
        self.max_tilt = max(self.max_tilt, _tilt(new.rotation))
        self.state = new

    def end_step(self) -> None:
        """Close time-step k (every agent has had its turn)."""
        self.k += 1

    def _block(self, reason: str) -> NDArray[np.float64]:
        self.blocked[reason] = self.blocked.get(reason, 0) + 1
        return np.zeros(2)

    # --- what the sim publishes --------------------------------------------------------------

    def configuration(self) -> Configuration:
        """Return the true configuration c (Eq. 5)."""
        return self.state.configuration(self.scenario.platform)

    def load_pose(self) -> LoadPose:
        """Return the true load pose (p, R)."""
        return self.state.pose()

    def carrying(self) -> NDArray[np.bool_]:
        """Return which rods carry the load now."""
        return self.state.carrying.copy()

    def load_error(self) -> float:
        """|p - p_goal| [m]: how far the load's centre is from the goal."""
        return float(np.linalg.norm(self.state.position - self.scenario.goal_pose.position))

    def reached(self) -> bool:
        """Tell whether the load is at the goal within the scenario's tolerance."""
        return self.load_error() <= self.scenario.limits.goal_tolerance

    def summary(self) -> dict:
        """Return the run's outcome, for the sim's result file and the report."""
        return {
            'reached': self.reached(),
            'reason': 'goal' if self.reached() else 'step_limit',
            'steps': self.k,
            'switches': self.switches,
            'final_load_error': self.load_error(),
            'load_path_length': self.path_length,
            'max_tilt_deg': float(np.degrees(self.max_tilt)),
            'blocked_steps': dict(sorted(self.blocked.items())),
        }


def _tilt(rotation: NDArray[np.float64]) -> float:
    """Return the angle [rad] between the load's normal R e_z and the vertical."""
    return float(np.arccos(np.clip(rotation[2, 2], -1.0, 1.0)))
