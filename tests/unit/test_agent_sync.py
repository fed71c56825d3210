"""The agent's lockstep: the same stages in the same order, whatever the arrival order."""

from __future__ import annotations

import itertools
import random

import numpy as np

from swarm_agent.sync import StepSync
from swarm_msgs_py.types import AgentEstimate, Bearings, PlanarStep, PositionFix

T = 1000   # a step period [ns] for the test


def odometry(t, i=0):
    return PlanarStep(i, np.array([0.01, 0.0]), t)


def bearings(t, n=3, i=0):
    peers = np.array([j for j in range(n) if j != i])
    return Bearings(i, peers, np.zeros(peers.size), t)


def estimate(j, t):
    return AgentEstimate(j, np.array([float(j), float(t)]), np.eye(2), t)


def drive(sync, events):
    """Feed events one by one, running every ready stage after each; return the stage log."""
    log = []
    for kind, arg in events:
        getattr(sync, f'add_{kind}')(arg)
        log += stages(sync)
    return log


def stages(sync):
    """Run every ready stage (what the node does after any input or a deadline)."""
    log = []
    while True:
        prediction = sync.next_prediction()
        if prediction is not None:
            step, fix = prediction
            log.append(('predict', step.stamp_ns) if fix is None
                       else ('predict', step.stamp_ns, 'fix', fix.stamp_ns))
            continue
        update = sync.next_update()
        if update is not None:
            b, peers = update
            stamps = tuple(sorted((j, e.stamp_ns) for j, e in peers.items()))
            log.append(('update', b.stamp_ns, stamps))
            continue
        turn = sync.next_turn()
        if turn is not None:
            t, peers = turn
            log.append(('turn', t, tuple(sorted((j, e.stamp_ns) for j, e in peers.items()))))
            continue
        break
    return log


def step_events(k, n=3):
    t = k * T
    return [('odometry', odometry(t)), ('bearings', bearings(t, n)), ('turn', t)] + [
        ('peer_estimate', estimate(j, t)) for j in range(1, n)]


EXPECTED = [
    ('predict', 0), ('update', 0, ((1, 0), (2, 0))), ('turn', 0, ((1, 0), (2, 0))),
    ('predict', T), ('update', T, ((1, T), (2, T))), ('turn', T, ((1, T), (2, T))),
    ('predict', 2 * T), ('update', 2 * T, ((1, 2 * T), (2, 2 * T))),
    ('turn', 2 * T, ((1, 2 * T), (2, 2 * T))),
]


def test_in_order_arrival_gives_predict_update_turn_per_step():
    events = list(itertools.chain.from_iterable(step_events(k) for k in range(3)))
    assert drive(StepSync(0, 3), events) == EXPECTED


def test_any_causal_interleaving_gives_the_same_stages():
    """Shuffle every arrival that causality allows: within a step, and peers one step ahead.

    Our odometry of t_{k+1}, our bearings and turn of t_{k+1} exist only after our turn at t_k
    (the sim sends them after applying our step); a peer that moved before us this step has
    already shared its estimate of t_{k+1}.
    """
    rng = random.Random(4)
    for _ in range(300):
        early = {k: {j for j in (1, 2) if rng.random() < 0.5} for k in range(3)}
        events = []
        for k in range(3):
            batch = [('odometry', odometry(k * T)), ('bearings', bearings(k * T)),
                     ('turn', k * T)]
            batch += [('peer_estimate', estimate(j, k * T)) for j in (1, 2)
                      if k == 0 or j not in early[k - 1]]
            batch += [('peer_estimate', estimate(j, (k + 1) * T)) for j in early[k] if k < 2]
            rng.shuffle(batch)
            events += batch
        assert drive(StepSync(0, 3), events) == EXPECTED


def test_the_anchor_predicts_once_its_fix_of_the_same_instant_is_here():
    def fix(t):
        return PositionFix(0, np.array([0.5, 0.5]), t)

    sync = StepSync(0, 3, fixes=True)
    assert drive(sync, [('odometry', odometry(0)), ('fix', fix(T))]) == []   # not t_0's
    log = drive(sync, [('fix', fix(0))] + step_events(0)[1:])
    assert log == [('predict', 0, 'fix', 0), ('update', 0, ((1, 0), (2, 0))),
                   ('turn', 0, ((1, 0), (2, 0)))]
    # t_1's fix came early; its odometry completes the prediction.
    assert drive(sync, [('odometry', odometry(T))]) == [('predict', T, 'fix', T)]
    # Without fixes the prediction waits for none.
    plain = StepSync(0, 3)
    assert drive(plain, [('odometry', odometry(0))]) == [('predict', 0)]


def test_update_waits_for_every_live_peer_of_the_same_instant():
    sync = StepSync(0, 3)
    log = drive(sync, [('odometry', odometry(0)), ('bearings', bearings(0)), ('turn', 0),
                       ('peer_estimate', estimate(1, 0))])
    assert log == [('predict', 0)]
    # A stale estimate of peer 2 does not count for t_0 ... but one stamped t_0 does.
    log = drive(sync, [('peer_estimate', estimate(2, 0))])
    assert log == [('update', 0, ((1, 0), (2, 0))), ('turn', 0, ((1, 0), (2, 0)))]


def test_a_lost_peer_is_not_waited_for_and_its_newest_estimate_is_kept():
    sync = StepSync(0, 3)
    drive(sync, step_events(0))
    sync.mark_lost([2])
    log = drive(sync, [('odometry', odometry(T)), ('bearings', bearings(T)), ('turn', T),
                       ('peer_estimate', estimate(1, T))])
    assert log == [('predict', T), ('update', T, ((1, T), (2, 0))), ('turn', T, ((1, T), (2, 0)))]
    sync.mark_alive(2)
    log = drive(sync, [('odometry', odometry(2 * T)), ('bearings', bearings(2 * T)),
                       ('peer_estimate', estimate(1, 2 * T))])
    assert log == [('predict', 2 * T)]   # waits for peer 2 again


def test_no_turn_before_the_update_and_duplicates_are_ignored():
    sync = StepSync(0, 3)
    log = drive(sync, [('turn', 0), ('odometry', odometry(0)), ('odometry', odometry(0)),
                       ('peer_estimate', estimate(1, 0)), ('peer_estimate', estimate(2, 0))])
    assert log == [('predict', 0)]
    log = drive(sync, [('bearings', bearings(0)), ('bearings', bearings(0)), ('turn', 0)])
    assert log == [('update', 0, ((1, 0), (2, 0))), ('turn', 0, ((1, 0), (2, 0)))]
    # Late duplicates of a finished step change nothing.
    assert drive(sync, [('odometry', odometry(0)), ('bearings', bearings(0)), ('turn', 0)]) == []


def test_next_prediction_waits_for_the_previous_update():
    sync = StepSync(0, 3)
    log = drive(sync, [('odometry', odometry(0)), ('odometry', odometry(T))])
    assert log == [('predict', 0)]


# --- liveness (issue 7): the deadline's side of the protocol ----------------------------------

def test_expire_marks_late_peers_lost_and_the_update_goes_on():
    sync = StepSync(0, 3)
    drive(sync, step_events(0))
    log = drive(sync, [('odometry', odometry(T)), ('bearings', bearings(T)), ('turn', T),
                       ('peer_estimate', estimate(1, T))])
    assert log == [('predict', T)] and sync.pending() == T and sync.begun(T)
    assert sync.missing(T) == {2}
    lost, skipped = sync.expire(T)
    assert (lost, skipped) == ({2}, False) and sync.live == {1}
    assert stages(sync) == [('update', T, ((1, T), (2, 0))), ('turn', T, ((1, T), (2, 0)))]
    # Heard again: waited for again.
    assert sync.mark_alive(2) and not sync.mark_alive(2)
    drive(sync, [('odometry', odometry(2 * T)), ('bearings', bearings(2 * T)),
                 ('peer_estimate', estimate(1, 2 * T))])
    assert sync.pending() == 2 * T and sync.missing(2 * T) == {2}


def test_expire_without_bearings_skips_the_update_so_the_turn_can_be_taken():
    sync = StepSync(0, 3)
    drive(sync, step_events(0))
    log = drive(sync, [('odometry', odometry(T)), ('turn', T), ('peer_estimate', estimate(1, T)),
                       ('peer_estimate', estimate(2, T))])
    assert log == [('predict', T)] and sync.begun(T)
    assert sync.expire(T) == (set(), True) and sync.skipped == 1
    assert stages(sync) == [('turn', T, ((1, T), (2, T)))]
    # The bearings that come late are ignored; the next step is normal.
    assert drive(sync, [('bearings', bearings(T))]) == []
    assert drive(sync, step_events(2)) == [
        ('predict', 2 * T), ('update', 2 * T, ((1, 2 * T), (2, 2 * T))),
        ('turn', 2 * T, ((1, 2 * T), (2, 2 * T)))]


def test_a_peer_never_heard_from_is_still_waited_for():
    sync = StepSync(0, 3)
    drive(sync, [('odometry', odometry(0)), ('bearings', bearings(0)),
                 ('peer_estimate', estimate(1, 0))])
    assert sync.expire(0) == (set(), False) and sync.live == {1, 2}
    assert sync.pending() == 0


def test_a_dead_peer_is_never_waited_for_nor_alive_again():
    sync = StepSync(0, 3)
    drive(sync, step_events(0))
    sync.mark_dead([2])
    assert not sync.mark_alive(2) and sync.live == {1}
    log = drive(sync, [('odometry', odometry(T)), ('bearings', bearings(T)), ('turn', T),
                       ('peer_estimate', estimate(1, T))])
    assert log == [('predict', T), ('update', T, ((1, T), (2, 0))), ('turn', T, ((1, T), (2, 0)))]


def test_expire_of_a_step_that_is_not_pending_does_nothing():
    sync = StepSync(0, 3)
    drive(sync, step_events(0))
    assert sync.pending() is None and sync.expire(0) == (set(), False)
    assert sync.live == {1, 2}
