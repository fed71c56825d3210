"""swarm_planner.cspace: G, its gradients, K_G, Eq. 6-7, J_C and Phi, congruent configurations."""

from pathlib import Path

import numpy as np
import pytest

from swarm_msgs_py.scenario import load_scenario
from swarm_msgs_py.types import Configuration, LoadPose, PlatformSpec
from swarm_planner.cprm import make_planner, start_state
from swarm_planner.cspace import (J_C, CSpace, MoveError, closest_congruent,
                                  congruent_configurations, constraint_gradients,
                                  constraint_values, is_regular_polygon, phi, rigidity_pairs,
                                  split_configuration, violation)
from swarm_sim import scenarios

HEX = PlatformSpec.regular_polygon(6, 0.25, 0.3)
L = HEX.rod_length


def random_state(space, rng, twist=None):
    """A random admissible state: height, yaw, tilt <= ~10 deg, agents by the IK."""
    pose = LoadPose.from_euler([rng.uniform(-1, 1), rng.uniform(-1, 1),
                                rng.uniform(0.14, 0.24)], rng.uniform(-np.pi, np.pi),
                               rng.uniform(-0.12, 0.12), rng.uniform(-0.12, 0.12))
    return space.initial_state(pose, twist)


def test_the_rigidity_set_has_3n_minus_6_distinct_pairs_that_rigidify_in_space():
    for n in (4, 6, 8, 11):
        pairs = rigidity_pairs(n)
        assert pairs.shape == (3 * n - 6, 2)
        assert len({tuple(sorted(p)) for p in pairs.tolist()}) == 3 * n - 6
        assert np.all(pairs[:, 0] != pairs[:, 1])
    # For non-coplanar nodes these 3n - 6 distances leave exactly the 6 rigid motions free.
    rng = np.random.default_rng(0)
    nodes = rng.normal(size=(6, 3))
    c = np.concatenate([np.zeros(12), nodes.ravel()])
    spec = PlatformSpec(nodes, 0.3, 0.06)
    _, g_rig = constraint_gradients(spec, c)
    assert np.linalg.matrix_rank(g_rig[:, 12:]) == 12
    with pytest.raises(ValueError):
        rigidity_pairs(3)


def test_constraint_gradients_match_finite_differences():
    rng = np.random.default_rng(1)
    space = CSpace(HEX)
    c = np.stack([random_state(space, rng).c + rng.normal(0, 0.01, 30) for _ in range(4)])
    g_rods, g_rig = constraint_gradients(HEX, c)
    assert g_rods.shape == (4, 6, 30) and g_rig.shape == (4, 12, 30)
    h = 1e-6
    for k in range(30):
        e = np.zeros(30)
        e[k] = h
        vp, vm = constraint_values(HEX, c + e), constraint_values(HEX, c - e)
        assert np.allclose(g_rods[:, :, k], (vp.rods - vm.rods) / (2 * h), atol=1e-8)
        assert np.allclose(g_rig[:, :, k], (vp.rigidity - vm.rigidity) / (2 * h), atol=1e-8)


def test_states_lie_on_G_and_the_exchange_format_round_trips():
    rng = np.random.default_rng(2)
    space = CSpace(HEX)
    s = random_state(space, rng)
    assert violation(HEX, s.c) < 1e-12
    v = constraint_values(HEX, s.c)
    assert np.allclose(v.rods, L) and np.allclose(v.rigidity, v.rigidity_target)
    cfg = s.configuration()
    assert isinstance(cfg, Configuration) and np.allclose(cfg.as_vector(), s.c)
    agents, nodes = split_configuration(s.c)
    assert np.array_equal(agents, s.agents) and np.array_equal(nodes, s.nodes)
    noisy_nodes = s.c + np.r_[np.zeros(12), rng.normal(0, 1e-4, 18)]
    back = space.state_from_configuration(noisy_nodes)
    assert np.allclose(back.position, s.position, atol=1e-12)
    assert np.allclose(back.rotation, s.rotation, atol=1e-12)
    bent = s.c.copy()
    bent[12] += 0.01                              # node 0 off the rigid platform
    assert violation(HEX, bent) > 0.004
    short = s.c.copy()
    short[14] -= 0.02                             # node 0 down: its rod below L
    assert violation(HEX, short) > 0.01


def test_the_literal_J_C_is_singular_for_a_planar_platform_and_ours_is_not():
    rng = np.random.default_rng(3)
    space = CSpace(HEX)
    for _ in range(5):
        s = random_state(space, rng, twist=rng.uniform(-np.pi, np.pi, 6))
        literal = J_C(HEX, s.c, variant='literal')
        assert literal.shape == (30, 30)
        assert np.linalg.matrix_rank(literal) == 27          # the finding (module docstring)
        assert phi(HEX, s.c, variant='literal') > 1e12
        ours = J_C(HEX, s.c)
        assert np.linalg.matrix_rank(ours) == 30
        assert space.phi(s) < 1e6
    # The literal columns are the gradients of the squared distance maps (Sec. V-C).
    c = s.c
    g_rods, _ = constraint_gradients(HEX, c)
    lengths = constraint_values(HEX, c).rods
    assert np.allclose(literal[:, 12:18], (2 * lengths[:, None] * g_rods).T)
    assert np.allclose(literal[:, :12], np.eye(30)[:, :12])
    # Ours: G_load is orthonormal, orthogonal to the rigid motions, and spans the distance
    # gradients (which, for coplanar nodes, are only 9 independent directions of 12).
    G = ours[12:, 18:]
    assert np.allclose(G.T @ G, np.eye(12), atol=1e-12)
    a = s.nodes - s.nodes.mean(axis=0)
    for w in np.eye(3):
        assert np.allclose(G.T @ np.tile(w, 6), 0.0, atol=1e-12)
        assert np.allclose(G.T @ np.cross(w, a).ravel(), 0.0, atol=1e-12)
    _, g_rig = constraint_gradients(HEX, c)
    D = g_rig[:, 12:].T
    assert np.allclose(G @ (G.T @ D), D, atol=1e-12)


def test_phi_flags_the_singular_configurations_that_the_rod_block_has():
    space = CSpace(HEX)
    good = space.initial_state(LoadPose.from_euler([0, 0, 0.2]))
    outward = space.initial_state(LoadPose.from_euler([0, 0, 0.2], 0.3, 0.1, 0.05), twist=0.0)
    vertical = space.initial_state(LoadPose.from_euler([0, 0, L]), twist=0.0)
    assert space.phi(good) < 50 and not space.singular(good)
    for s in (outward, vertical):
        assert space.phi(s) > 1e10 and space.singular(s)
        with pytest.raises(MoveError) as err:
            space.move_agent(s, 0, [0.001, 0.0])
        assert err.value.reason in ('singular', 'unreachable')
    # Phi is vectorised over configurations.
    both = np.stack([good.c, outward.c])
    values = phi(HEX, both)
    assert values.shape == (2,) and values[0] < 50 and values[1] > 1e10


def test_the_null_space_holds_the_active_constraints_and_eq6_projects_onto_it():
    rng = np.random.default_rng(4)
    space = CSpace(HEX)
    s = random_state(space, rng)
    K = space.null_space(s)
    assert K.shape == (30, 12)                    # 2N + 6 - 6 DOF, all agents free
    assert np.allclose(K.T @ K, np.eye(12), atol=1e-12)
    g_rods, g_rig = constraint_gradients(HEX, s.c)
    assert np.allclose(g_rods @ K, 0.0, atol=1e-12)
    assert np.allclose(g_rig @ K, 0.0, atol=1e-12)
    K1 = space.null_space(s, free_agents=[2])
    assert K1.shape == (30, 2)
    moving = np.zeros(30, bool)
    moving[4:6] = True
    moving[12:] = True
    assert np.allclose(K1[~moving], 0.0)          # the held agents do not move
    V_d = rng.normal(size=30)
    V = space.project(V_d, K)
    assert np.allclose(space.project(V, K), V)    # a projection
    assert np.allclose(K.T @ (V_d - V), 0.0, atol=1e-12)


def test_the_eq7_step_stays_on_G_and_follows_the_desired_direction():
    rng = np.random.default_rng(5)
    space = CSpace(HEX)
    s = random_state(space, rng)
    V_d = np.zeros(30)
    V_d[12:] = np.tile([0.01, 0.0, 0.004], 6)     # move the load alone: the agents comply
    t = space.step(s, V_d, eps=1.0)
    assert violation(HEX, t.c) < 1e-11
    assert t.position[0] - s.position[0] > 0.005 and t.position[2] > s.position[2]
    assert np.dot(t.c - s.c, V_d) > 0.0
    # Holding all agents but one, the step moves only that agent and the load.
    t1 = space.step(s, rng.normal(0, 0.01, 30), eps=1.0, free_agents=[3])
    moved = np.linalg.norm(t1.agents - s.agents, axis=1)
    assert np.all(moved[[0, 1, 2, 4, 5]] == 0.0) and moved[3] > 0.0
    assert violation(HEX, t1.c) < 1e-11
    with pytest.raises(MoveError):
        space.step(s, np.zeros(29))


def test_move_agent_moves_exactly_that_agent_and_keeps_the_rods_and_the_platform():
    rng = np.random.default_rng(6)
    space = CSpace(HEX)
    s = random_state(space, rng)
    for _ in range(200):
        i = int(rng.integers(6))
        d = rng.normal(0, 0.004, 2)
        try:
            m = space.move_agent(s, i, d)
        except MoveError:
            continue
        t = m.state
        expect = s.agents.copy()
        expect[i] += d
        assert np.allclose(t.agents, expect, atol=0.0)
        assert np.max(np.abs(t.rod_lengths - L)) < 1e-11
        assert violation(HEX, t.c) < 1e-11
        assert np.allclose(t.rotation.T @ t.rotation, np.eye(3), atol=1e-12)
        assert m.grasped == () and m.released == ()
        s = t
    with pytest.raises(MoveError):
        space.move_agent(s, 6, [0.0, 0.0])
    with pytest.raises(MoveError):
        space.move_agent(s, 0, [np.nan, 0.0])


def test_zeta_shortens_a_free_rod_and_leaves_a_carrying_one_alone():
    octagon = PlatformSpec.regular_polygon(8, 0.3, L)
    space = CSpace(octagon)
    s = space.initial_state(LoadPose.from_euler([0, 0, 0.2]))
    v = np.array([0.003, -0.001])
    i_carry = s.carriers[0]
    assert np.allclose(space.zeta(s, i_carry, v), v)
    k = int(np.flatnonzero(~s.carrying)[0])
    z = space.zeta(s, k, np.zeros(2))
    assert np.allclose(z, -(s.rod_lengths[k] - L) * space.rod_gradients(s)[k])
    t = space.move_agent(s, k, 0.5 * z).state
    assert t.rod_lengths[k] < s.rod_lengths[k]
    # The gain weighs the shortening term alone (the way-point term as it is).
    np.testing.assert_allclose(space.zeta(s, k, v, gain=20.0) - v, 20.0 * z, atol=1e-15)
    assert np.allclose(space.zeta(s, i_carry, v, gain=20.0), v)
    # The rod gradient on the agent's coordinates matches finite differences.
    h = 1e-7
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        plus = np.linalg.norm(s.nodes[k] - np.r_[s.agents[k] + e, 0.0])
        minus = np.linalg.norm(s.nodes[k] - np.r_[s.agents[k] - e, 0.0])
        assert space.rod_gradients(s)[k, j] == pytest.approx((plus - minus) / (2 * h),
                                                             abs=1e-7)


def test_support_forces_are_the_static_balance():
    rng = np.random.default_rng(7)
    space = CSpace(HEX)
    s = random_state(space, rng)
    lam = space.support_forces(s)
    u = s.rods / s.rod_lengths[:, None]
    a = s.nodes - s.position
    assert np.allclose(lam @ u, [0, 0, 1], atol=1e-12)
    assert np.allclose((lam[:, None] * np.cross(a, u)).sum(axis=0), 0.0, atol=1e-12)


def test_eight_agents_hand_over_and_keep_six_carrying():
    octagon = PlatformSpec.regular_polygon(8, 0.3, L)
    space = CSpace(octagon)
    s = space.initial_state(LoadPose.from_euler([0, 0, 0.2], 0.2))
    assert s.carrying.sum() == 6
    rng = np.random.default_rng(8)
    grasps = 0
    for _ in range(300):
        i = int(rng.integers(8))
        d = rng.normal(0, 0.003, 2)
        if not s.carrying[i]:
            d = 0.3 * d + space.zeta(s, i, np.zeros(2))
        try:
            m = space.move_agent(s, i, d)
        except MoveError as err:
            assert err.reason in ('blocked', 'overextended', 'unreachable', 'singular')
            continue
        t = m.state
        assert len(m.grasped) == len(m.released)
        grasps += len(m.grasped)
        ell = t.rod_lengths
        assert t.carrying.sum() == 6 and np.allclose(ell[t.carrying], L, atol=1e-11)
        assert np.all(ell[~t.carrying] >= L - 1e-9)
        assert np.all(ell[~t.carrying] <= L + octagon.rod_slack + 1e-9)
        s = t
    assert grasps > 0
    # An over-extending move is refused with the rod's name.
    k = int(np.flatnonzero(~s.carrying)[0])
    away = s.agents[k] - s.nodes[k, :2]
    with pytest.raises(MoveError) as err:
        space.move_agent(s, k, 0.2 * away / np.linalg.norm(away))
    assert err.value.reason == 'overextended' and err.value.agent == k


def test_congruent_configurations_are_the_same_mechanism_relabelled():
    space = CSpace(HEX)
    assert is_regular_polygon(HEX)
    s = space.initial_state(LoadPose.from_euler([0.2, 0.1, 0.2], 0.5, 0.05, 0.02))
    rows = congruent_configurations(HEX, s.c)
    assert rows.shape == (6, 30) and np.array_equal(rows[0], s.c)
    for k in range(6):
        assert violation(HEX, rows[k]) < 1e-12
        back = space.state_from_configuration(rows[k])
        # Relabelling by k turns the load by 2 pi k / 6 about its own z axis.
        turn = s.rotation.T @ back.rotation
        assert np.allclose(turn[:2, :2], [[np.cos(np.pi * k / 3), -np.sin(np.pi * k / 3)],
                                          [np.sin(np.pi * k / 3), np.cos(np.pi * k / 3)]],
                           atol=1e-9)
    target = rows[2] + 0.001
    k, c_k = closest_congruent(HEX, s.c, target)
    assert k == 4 and np.allclose(c_k, congruent_configurations(HEX, target)[4])
    odd = PlatformSpec(HEX.anchors * np.array([1.0, 1.3, 1.0]), L, 0.06)
    assert not is_regular_polygon(odd)
    with pytest.raises(ValueError):
        congruent_configurations(odd, s.c)


def test_the_nearest_state_holds_exact_agents_and_fits_the_others_onto_g() -> None:
    """Agents that fit the mechanism are kept; ones that do not are fitted onto G."""
    sc = scenarios.load('fig5')
    planner = make_planner(sc)
    space = planner.space
    s = start_state(planner, sc)
    carrying = np.flatnonzero(s.carrying)
    same = space.nearest_state(s.agents, s.pose(), carrying)
    np.testing.assert_allclose(same.agents, s.agents, atol=1e-12)
    np.testing.assert_allclose(same.position, s.position, atol=1e-9)
    # A carrier 10 cm further out than its rod reaches on the start's pose: Newton from it
    # is refused; the fit moves every carrier along its rod's ground line onto G.
    agents = s.agents.copy()
    out = s.agents[0] - s.nodes[0, :2]
    agents[0] += 0.1 * out / np.linalg.norm(out)
    with pytest.raises(MoveError):
        space.state(agents, s.pose(), carrying)
    fitted = space.nearest_state(agents, s.pose(), carrying)
    np.testing.assert_allclose(fitted.rod_lengths, space.L, atol=1e-9)
    moved = np.linalg.norm(fitted.agents - agents, axis=1)
    assert 0.0 < moved.max() < 0.02
    foot, before = fitted.agents - fitted.nodes[:, :2], agents - fitted.nodes[:, :2]
    np.testing.assert_allclose(foot[:, 0] * before[:, 1] - foot[:, 1] * before[:, 0], 0.0,
                               atol=1e-12)
    assert np.all(np.einsum('ij,ij->i', foot, before) > 0.0)


def test_the_load_sinks_onto_a_free_rod_when_a_carrier_lets_go() -> None:
    """sink follows the five rods' motion until the free rod is at L: the load comes down."""
    oct8 = load_scenario(Path(__file__).resolve().parent.parent / 'data' / 'oct8free.yaml')
    space = CSpace(oct8.platform)
    pose = oct8.start_pose
    for extension in (0.1, 0.5):
        s = space.initial_state(pose, np.deg2rad(30.0), free_extension=extension)
        assert np.flatnonzero(~s.carrying).tolist() == [2, 5]
        mask = s.carrying.copy()
        mask[1], mask[5] = False, True             # carrier 1 lets go, rod 5 takes over
        down = space.sink(s.agents, s.pose(), np.flatnonzero(mask), 5)
        np.testing.assert_allclose(down.rod_lengths[mask], L, atol=1e-9)
        np.testing.assert_array_equal(down.agents, s.agents)
        assert down.position[2] < s.position[2] and down.rotation[2, 2] < 1.0
        # Where Newton from the pose before finds it too, it is the same pose.
        same = space.state(s.agents, s.pose(), np.flatnonzero(mask))
        np.testing.assert_allclose(same.position, down.position, atol=1e-9)
    # With rod 5 slack by 0.7 dL the five rods left reach a singular pose first: no pose.
    s = space.initial_state(pose, np.deg2rad(30.0), free_extension=0.7)
    with pytest.raises(MoveError, match='cannot come down onto rod 5'):
        space.sink(s.agents, s.pose(), np.flatnonzero(mask), 5)
    with pytest.raises(MoveError, match='not among the carrying rods'):
        space.sink(s.agents, s.pose(), np.flatnonzero(s.carrying), 5)
