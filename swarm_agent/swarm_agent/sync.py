"""One agent's lockstep with the sim: which inputs each stage of a time-step waits for.

Messages arrive on separate topics in any interleaving; this buffer turns them into one
deterministic sequence of stages, so that a run, and its replay from a bag, give the same
estimates whatever the order of arrival. Time-step k is named by its stamp t_k [ns; sim time].

The protocol (the sim's side is :mod:`swarm_sim.sim_node`):

1. **predict** (Eq. 1): the sim measures agent i's odometry step d_i as soon as it has
   applied the agent's move, stamped t_k (at the first step, a zero step stamped t_0). The
   agent predicts x~_i(k | k-1) and shares it: its estimate of its position at t_k. An
   agent that gets position fixes (the anchor, where the scenario has them) predicts once
   the fix stamped t_k is here too.
2. **update** (Sec. III-B): once it has its bearings Z_i(k) and every live peer's shared
   estimate stamped t_k (their predictions for the same instant), the agent updates.
3. **turn** (Algorithm 1): once the sim has given it its turn at t_k and its update of t_k is
   done, the agent computes its step from its own updated estimate and the peers' shared
   estimates of t_k (where every agent stood when the step began: the agents decide
   individually, not knowing what the others do this step).

So every agent shares exactly one estimate per time-step, and the peers' estimates that an
update uses refer to the same instant as its bearings.

Liveness (issue 7). Messages can be lost and peers can die, so no stage waits forever: once
the agent has predicted t_k and the step has begun (its bearings or its turn of t_k are
here), the node gives the update a deadline (``liveness_timeout``, wall clock) and then calls
:meth:`StepSync.expire`: the live peers whose estimate of t_k has not come are declared
*lost* and no longer waited for (their newest estimate stays the one used), and if the
bearings themselves were lost the update is skipped (prediction only). A lost peer is alive
again with its next estimate (:meth:`StepSync.mark_alive`); a *dead* peer (it vanished from
the bearings: its beacon went dark, :mod:`swarm_planner.degraded`) never is. Pure Python, no
rclpy.
"""

from __future__ import annotations

from typing import Iterable

from swarm_msgs_py.types import AgentEstimate, Bearings, check_agent_id, PlanarStep, PositionFix


class StepSync:
    """Buffer agent i's inputs by time-step and release each stage when it is complete.

    Parameters
    ----------
    agent_id : int
        i.
    n_agents : int
        N.
    fixes : bool
        Whether a position fix comes with every odometry step (the anchor's).
    """

    def __init__(self, agent_id: int, n_agents: int, fixes: bool = False) -> None:
        self.agent_id = check_agent_id(agent_id, n_agents)
        self.n_agents = n_agents
        self.fixes = bool(fixes)
        self._fixes: dict[int, PositionFix] = {}
        self.live: set[int] = set(range(n_agents)) - {agent_id}
        self.dead: set[int] = set()
        self.heard: set[int] = set()        # peers heard from at least once
        self.skipped = 0                    # updates skipped: their bearings never came
        self._odometry: dict[int, PlanarStep] = {}
        self._bearings: dict[int, Bearings] = {}
        self._history: dict[int, dict[int, AgentEstimate]] = {}   # peer -> stamp -> estimate
        self._turns: set[int] = set()
        self.predicted: int | None = None   # t_k of the newest prediction done
        self.updated: int | None = None     # t_k of the newest update done
        self.turned: int | None = None      # t_k of the newest turn taken

    # --- inputs ----------------------------------------------------------------------------

    def add_odometry(self, step: PlanarStep) -> None:
        """Buffer d_i stamped t_k (ignored if that step is already predicted)."""
        if self.predicted is None or step.stamp_ns > self.predicted:
            self._odometry[step.stamp_ns] = step

    def add_fix(self, fix: PositionFix) -> None:
        """Buffer the position fix stamped t_k (ignored if that step is already predicted)."""
        if self.predicted is None or fix.stamp_ns > self.predicted:
            self._fixes[fix.stamp_ns] = fix

    def add_bearings(self, bearings: Bearings) -> None:
        """Buffer Z_i(k) (ignored if that step is already updated)."""
        if self.updated is None or bearings.stamp_ns > self.updated:
            self._bearings[bearings.stamp_ns] = bearings

    def add_peer_estimate(self, estimate: AgentEstimate) -> None:
        """Buffer a peer's shared estimate (own echoes and unknown ids are the caller's)."""
        self.heard.add(estimate.agent_id)
        self._history.setdefault(estimate.agent_id, {})[estimate.stamp_ns] = estimate

    def add_turn(self, stamp_ns: int) -> None:
        """Note that the sim gave this agent its turn at step t_k."""
        if self.turned is None or stamp_ns > self.turned:
            self._turns.add(stamp_ns)

    def mark_lost(self, peers: Iterable[int]) -> None:
        """Stop waiting for these peers (their liveness deadline passed)."""
        self.live -= set(peers)

    def mark_alive(self, peer: int) -> bool:
        """Wait for this peer again (it is heard from after being lost); tell if it was lost.

        A dead peer stays dead.
        """
        peer = check_agent_id(peer, self.n_agents)
        if peer == self.agent_id or peer in self.dead or peer in self.live:
            return False
        self.live.add(peer)
        return True

    def mark_dead(self, peers: Iterable[int]) -> None:
        """Mark these peers dead: never wait for them again."""
        peers = {check_agent_id(j, self.n_agents) for j in peers} - {self.agent_id}
        self.dead |= peers
        self.live -= peers

    # --- the deadline -----------------------------------------------------------------------

    def pending(self) -> int | None:
        """Return t_k if its prediction is done and its update is not, else None."""
        if self.predicted is None or self.updated == self.predicted:
            return None
        return self.predicted

    def begun(self, t: int) -> bool:
        """Tell whether step t has begun by what came from the sim (bearings or turn of t)."""
        return t in self._bearings or t in self._turns

    def missing(self, t: int) -> set[int]:
        """Return the live peers whose estimate of t has not come."""
        return {j for j in self.live if t not in self._history.get(j, {})}

    def expire(self, t: int, unheard: bool = False) -> tuple[set[int], bool]:
        """Give up waiting for what has not come for the overdue update of t.

        A peer never heard from is still waited for unless ``unheard``: at start-up a slow
        process is not a lost one, so the node gives those a longer deadline.

        Returns
        -------
        lost : set of int
            The live peers, heard from before, whose estimate of t is missing, now lost.
        skipped : bool
            True if the bearings of t are missing too: the update of t is skipped (the
            prediction stands), so the turn of t can be taken.
        """
        if self.pending() != t:
            return set(), False
        lost = self.missing(t) if unheard else self.missing(t) & self.heard
        self.mark_lost(lost)
        if t in self._bearings:
            return lost, False
        self.updated = t
        self.skipped += 1
        self._forget_before(t)
        return lost, True

    # --- stages: each returns its inputs once, when complete, and marks itself done ----------

    def next_prediction(self) -> tuple[PlanarStep, PositionFix | None] | None:
        """Return the odometry step to predict with next and its fix (``fixes``), or None."""
        if self.predicted is not None and self.updated != self.predicted:
            return None   # the previous step is not updated yet
        later = [t for t in self._odometry if self.predicted is None or t > self.predicted]
        if not later:
            return None
        t = min(later)
        if self.fixes and t not in self._fixes:
            return None
        self.predicted = t
        return self._odometry.pop(t), self._fixes.pop(t, None)

    def next_update(self) -> tuple[Bearings, dict[int, AgentEstimate]] | None:
        """Return (Z_i(k), the peers' estimates of t_k) once they are all here, else None."""
        t = self.predicted
        if t is None or self.updated == t or t not in self._bearings:
            return None
        peers = self._peers_at(t)
        if peers is None:
            return None
        self.updated = t
        self._forget_before(t)
        return self._bearings.pop(t), peers

    def next_turn(self) -> tuple[int, dict[int, AgentEstimate]] | None:
        """Return (t_k, the peers' estimates of t_k) if the turn at t_k can be taken, else None."""
        t = self.updated
        if t is None or t not in self._turns:
            return None
        peers = self._peers_at(t)
        if peers is None:   # a peer came back to life since the update: use what is here
            peers = self._newest_at(t)
        self._turns.discard(t)
        self.turned = t
        return t, peers

    def _peers_at(self, t: int) -> dict[int, AgentEstimate] | None:
        """Each known peer's newest estimate stamped <= t; None while a live one lacks t."""
        if any(t not in self._history.get(j, {}) for j in self.live):
            return None
        return self._newest_at(t)

    def _newest_at(self, t: int) -> dict[int, AgentEstimate]:
        peers = {}
        for j, by_stamp in self._history.items():
            stamps = [s for s in by_stamp if s <= t]
            if stamps:
                peers[j] = by_stamp[max(stamps)]
        return peers

    def _forget_before(self, t: int) -> None:
        """Drop what is older than t, keeping each peer's newest older estimate (lost peers)."""
        for by_stamp in self._history.values():
            for s in sorted(s for s in by_stamp if s < t)[:-1]:
                del by_stamp[s]
        for buffer in (self._odometry, self._bearings, self._fixes):
            for s in [s for s in buffer if s < t]:
                del buffer[s]
        self._turns = {s for s in self._turns if s >= t}
