"""Two formalisms of one mechanism: the sim's J_1/J_2 kinematics against the planner's projection.

``swarm_sim.load`` integrates Sec. IV's differential kinematics in Euler angles with a Newton
corrector on J_1; ``swarm_planner.cspace`` projects onto the null space of the active
constraints (Eq. 6-7) with the load as a rigid body (p, R). Driven by the same long random
agent motion they must give the same load pose (to 1e-6; they agree to about 1e-10), the same
carrying sets for N > 6, and refuse the same moves.
"""

import numpy as np
import pytest

from swarm_msgs_py.types import LoadPose, PlatformSpec
from swarm_planner.cspace import CSpace, MoveError
from swarm_sim.load import LoadMoveError, LoadSim


def drive(platform, pose, moves, seed, simultaneous=False, tension_release=False):
    """Run both models through ``moves`` random agent moves; return the comparison."""
    sim = LoadSim(platform, tension_release=tension_release)
    space = CSpace(platform, tension_release=tension_release)
    a = sim.initial_state(pose)
    b = space.state(a.agents, a.pose(), a.carriers)
    home = a.agents.copy()
    n = platform.n_agents
    rng = np.random.default_rng(seed)
    worst, done, refused, switches = 0.0, 0, 0, 0
    tensed = 0        # steps that end with a carrier in tension
    for _ in range(moves):
        d = np.zeros((n, 2))
        agents = range(n) if simultaneous else [int(rng.integers(n))]
        for i in agents:
            step = rng.normal(size=2)
            d[i] = 0.008 * step / np.linalg.norm(step) - 0.1 * (a.agents[i] - home[i])
            if not a.carrying[i]:                 # a free agent heads in (Algorithm 1's zeta)
                d[i] = 0.3 * d[i] + space.zeta(b, i, np.zeros(2))
        err_a = err_b = None
        try:
            a2 = sim.step(a, d)
        except LoadMoveError as exc:
            err_a = exc.reason
        try:
            b2 = (space.move_agents(b, d) if simultaneous
                  else space.move_agent(b, agents[0], d[agents[0]])).state
        except MoveError as exc:
            err_b = exc.reason
        assert (err_a is None) == (err_b is None), (err_a, err_b)
        if err_a is not None:
            refused += 1
            continue
        switches += int(np.any(a2.carrying != a.carrying))
        a, b = a2, b2
        assert np.array_equal(a.carrying, b.carrying)
        assert np.array_equal(a.agents, b.agents)
        tensed += bool(np.min(space.support_forces(b)[b.carrying]) < -1e-9)
        worst = max(worst, float(np.max(np.abs(a.position - b.position))),
                    float(np.max(np.abs(a.rotation - b.rotation))))
        done += 1
    rods = a.rod_lengths(platform)[a.carrying]
    return (worst, done, refused, switches, float(np.max(np.abs(rods - platform.rod_length))),
            tensed)


def test_six_agents_one_at_a_time_give_the_same_load_pose():
    hexagon = PlatformSpec.regular_polygon(6, 0.25, 0.3)
    worst, done, refused, _, rod_err, _ = drive(
        hexagon, LoadPose.from_euler([0.0, 0.0, 0.2], 0.3, 0.05, -0.03), 1500, seed=11)
    assert done > 1400
    assert worst < 1e-6
    assert rod_err < 1e-9


def test_eight_agents_hand_over_alike_and_give_the_same_load_pose():
    octagon = PlatformSpec.regular_polygon(8, 0.3, 0.3)
    worst, done, refused, switches, rod_err, _ = drive(
        octagon, LoadPose.from_euler([0.0, 0.0, 0.2], 0.3, 0.05, -0.03), 700, seed=12)
    assert done > 600
    assert switches > 20
    assert worst < 1e-6
    assert rod_err < 1e-9


def test_eight_agents_let_a_rod_in_tension_go_alike():
    """Rule 6 of the sim, rule 5 of the planner's model: the same sets, poses and refusals."""
    octagon = PlatformSpec.regular_polygon(8, 0.3, 0.3)
    pose = LoadPose.from_euler([0.0, 0.0, 0.2], 0.3, 0.05, -0.03)
    worst, done, refused, switches, rod_err, tensed = drive(octagon, pose, 700, seed=12,
                                                            tension_release=True)
    assert done > 600
    assert switches > 20
    assert worst < 1e-6
    assert rod_err < 1e-9
    # The rule acts: fewer steps end with a carrier in tension than the same moves leave
    # without it (436 against 470: where no free rod can take over, the carrier holds).
    assert tensed < drive(octagon, pose, 700, seed=12)[5]


def test_simultaneous_moves_give_the_same_load_pose():
    hexagon = PlatformSpec.regular_polygon(6, 0.25, 0.3)
    worst, done, _, _, _, _ = drive(
        hexagon, LoadPose.from_euler([0.0, 0.0, 0.18], -0.4, -0.04, 0.06), 200, seed=13,
        simultaneous=True)
    assert done > 150
    assert worst < 1e-6


def test_both_models_refuse_a_load_below_the_floor():
    """The pose equations hold for the load mirrored through the floor; neither model goes on.

    (fig4 after a death, seed 0: one agent step took the sim's lowest node from 112 mm to
    -83 mm, and the run ended with the load under the floor.)
    """
    hexagon = PlatformSpec.regular_polygon(6, 0.25, 0.3)
    sim, space = LoadSim(hexagon), CSpace(hexagon)
    above = sim.initial_state(LoadPose.from_euler([0.0, 0.0, 0.2], 0.3, 0.05, -0.03))
    flip = np.diag([1.0, 1.0, -1.0])
    mirror = LoadPose(above.position * [1.0, 1.0, -1.0], flip @ above.rotation @ flip)
    carriers = np.flatnonzero(above.carrying)
    below = sim.state(above.agents, mirror, carriers)
    np.testing.assert_allclose(below.rod_lengths(hexagon), 0.3, atol=1e-9)   # a solution
    assert below.nodes(hexagon)[:, 2].max() < 0.0
    d = np.zeros((6, 2))
    d[0] = [0.002, 0.0]
    with pytest.raises(LoadMoveError) as sim_err:
        sim.step(below, d)
    with pytest.raises(MoveError) as space_err:
        space.move_agent(space.state(above.agents, mirror, carriers), 0, d[0])
    assert sim_err.value.reason == space_err.value.reason == 'floor'
    sim.step(above, d)                                            # above the floor: moves
    space.move_agent(space.state(above.agents, above.pose(), carriers), 0, d[0])
