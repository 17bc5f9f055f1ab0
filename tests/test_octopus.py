"""The octopus arm: model, pull-only muscles, conditions, success rule, cost, stability, Jacobians.

The generic protocol tests (check_env, conditions, horizon, cost derivatives, rewards, rendering,
determinism) run on ``gps/Octopus-v0`` through ``tests/test_envs.py``; this file checks what is specific to it.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from env_helpers import all_conditions as _conditions

from envs.walker.demo import linearise

ID = "gps/Octopus-v0"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ID)
    yield e
    e.close()




def _hold(env, condition, u_const, state=None):
    """One episode holding a constant activation; return the states x_0..x_{T-1} and the last info."""
    options = {"condition": condition} if state is None else {"condition": condition, "state": state}
    _, info = env.reset(options=options)
    X = [info["state"]]
    a = np.asarray(u_const, dtype=np.float32)
    for _ in range(env.unwrapped.horizon):
        _, _, _, _, info = env.step(a)
        X.append(info["state"])
    return np.array(X[:-1]), info


def _tendon_lengths(u, x):
    d = mujoco.MjData(u.model)
    d.qpos[:] = x[:u.model.nv]
    mujoco.mj_forward(u.model, d)
    return {mujoco.mj_id2name(u.model, mujoco.mjtObj.mjOBJ_TENDON, i): d.ten_length[i] for i in range(u.model.ntendon)}


# --------------------------------------------------------------------------------------------- model
def test_dimensions_timing_and_model(env):
    u = env.unwrapped
    m = u.model
    assert (m.nv, m.nu, m.ntendon) == (24, 18, 30) and m.nbody == 13
    assert u.state_space.shape == (50,) and env.observation_space.shape == (50,) and env.action_space.shape == (18,)
    np.testing.assert_array_equal(env.action_space.low, 0.0)
    np.testing.assert_array_equal(env.action_space.high, 1.0)
    assert np.all(m.actuator_gear[:, 0] < 0)  # pull only: u ≥ 0 shortens the tendon
    assert all(m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_TENDON for a in range(m.nu))
    assert all(m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE for j in range(m.njnt))
    assert np.all(m.tendon_stiffness > 0) and np.all(m.tendon_damping > 0) and np.all(m.dof_damping > 0)
    assert u.horizon == 100 and u.frame_skip == 5 and m.opt.timestep == 0.01 and u.dt == pytest.approx(0.05)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    np.testing.assert_array_equal(m.opt.gravity, 0.0)
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    small = gym.make(ID, num_chambers=4).unwrapped
    assert small.state_space.shape == (34,) and small.action_space.shape == (12,) and small.model.ntendon == 20
    assert gym.make(ID, integrator="Euler").unwrapped.model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    for bad in ({"integrator": "RK4"}, {"observation": "pixels"}, {"num_chambers": 0}, {"train_targets": [1, 2, 3]}):
        with pytest.raises(ValueError):
            gym.make(ID, **bad)


def test_rest_pose_and_tip(env):
    u = env.unwrapped
    x0 = u.initial_state(0)
    assert not np.any(x0[:48]) and x0[48:].tolist() == [0.55, 0.55]
    np.testing.assert_allclose(u.tip_position(x0), [1.0, 0.0], atol=1e-12)
    nodes = u.node_positions(x0)
    np.testing.assert_allclose(nodes[::2, 0], np.arange(1, 7) / 6)  # sections at i/N
    widths = nodes[::2, 1] - nodes[1::2, 1]
    assert np.all(np.diff(widths) < 0) and widths[-1] == pytest.approx(0.06)  # tapering to the tip
    # the tip is the midpoint of the last section, in world coordinates, for a displaced state too
    x = x0.copy()
    x[:24] = np.random.default_rng(0).normal(scale=0.05, size=24)
    d = mujoco.MjData(u.model)
    d.qpos[:] = x[:24]
    mujoco.mj_forward(u.model, d)
    last = [mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("d6", "v6")]
    np.testing.assert_allclose(u.tip_position(x), d.xpos[last, :2].mean(0), atol=1e-12)


def test_muscles_only_pull(env):
    u = env.unwrapped
    x0 = u.initial_state(0)
    rest = _tendon_lengths(u, x0)
    for k, (name, tendon) in enumerate([("dorsal1", "long_d1"), ("ventral1", "long_v1"), ("transverse1", "trans1")]):
        a = np.zeros(18)
        a[k] = 1.0
        x = x0
        for _ in range(10):
            x = u.step_state(x, a)
        assert _tendon_lengths(u, x)[tendon] < 0.9 * rest[tendon], name
    # dorsal contraction bends the arm to the dorsal (+y) side, ventral to the other
    tips = {}
    for side, k in (("dorsal", 0), ("ventral", 1)):
        a = np.zeros(18)
        a[k::3] = 0.5
        X, _ = _hold(env, 0, a)
        tips[side] = u.tip_position(X[-1])
    assert tips["dorsal"][1] > 0.2 and tips["ventral"][1] < -0.2
    np.testing.assert_allclose(tips["dorsal"], tips["ventral"] * [1, -1], atol=1e-9)  # mirror symmetric
    # actions are clipped to [0, 1]: a "push" does nothing
    _, info = env.reset(options={"condition": 0})
    _, _, _, _, info = env.step(-np.ones(18, dtype=np.float32))
    np.testing.assert_array_equal(info["state"], x0)


def test_conditions_are_targets_in_the_state(env):
    u = env.unwrapped
    targets = np.array([u.initial_state(c)[48:] for c in _conditions(u)])
    np.testing.assert_allclose(targets[:4], [(0.55, 0.55), (0.8, 0.35), (0.7, -0.4), (0.45, -0.6)])
    assert len(np.unique(targets, axis=0)) == len(targets)
    x0s = np.array([u.initial_state(c) for c in _conditions(u)])
    np.testing.assert_array_equal(x0s[:, :48], 0.0)
    for c in _conditions(u):
        u.initial_state(c)
        np.testing.assert_array_equal(u.model.site_pos[u.target_site, :2], u.target)  # the drawn target moves
        assert u.tip_distance(u.initial_state(c)) > 0.1  # the straight start is far from every target
    blind = gym.make(ID, observation="blind")
    obs, info = blind.reset(options={"condition": 1})
    assert obs.shape == (48,)
    np.testing.assert_array_equal(obs, info["state"][:48])


# --------------------------------------------------------------------------------------------- success
def test_success_rule(env):
    u = env.unwrapped
    for c in (0, 3, "test:4"):
        x = u.initial_state(c).copy()
        for offset, expected in ((0.0, True), (0.049, True), (0.051, False), (0.3, False)):
            for direction in (np.array([1.0, 0.0]), np.array([0.6, -0.8])):
                y = x.copy()
                y[u.tip_qpos.ravel()] = np.tile(u.target + offset * direction - u.tip_rest, 2)
                assert np.linalg.norm(u.tip_position(y) - u.target) == pytest.approx(offset, abs=1e-12)
                assert u._success(y) is expected, (c, offset)
    # doing nothing fails every training condition
    for c in range(u.num_conditions):
        assert _hold(env, c, np.zeros(18))[1]["is_success"] is False


def test_success_through_an_episode():
    """A constant activation settles somewhere; a target there is reached, one 6 cm away is not."""
    a = np.tile([0.35, 0.0, 0.2], 6)
    probe = gym.make(ID)
    X, _ = _hold(probe, 0, a)
    tip = probe.unwrapped.tip_position(X[-1])
    assert np.linalg.norm(X[-1, 24:48]) < 0.05  # nearly at rest
    for offset, expected in ((0.0, True), (0.035, True), (0.06, False)):
        e = gym.make(ID, train_targets=[tip + np.array([0.0, offset])])
        X2, info = _hold(e, 0, a)
        np.testing.assert_array_equal(X2[:, :48], X[:, :48])  # the target does not change the physics
        assert info["is_success"] is expected, offset


# --------------------------------------------------------------------------------------------- cost
def test_cost_is_smallest_at_the_target(env):
    u = env.unwrapped
    T = u.horizon
    u.initial_state(2)
    x = u.initial_state(2).copy()
    x[u.tip_qpos.ravel()] = np.tile(u.target - u.tip_rest, 2)
    X, U = np.repeat(x[None], T, 0), np.zeros((T, 18))
    terms = u.cost(X, U)
    np.testing.assert_allclose(terms.lx, 0.0, atol=1e-12)
    np.testing.assert_allclose(terms.l[-1], 10 * terms.l[0])  # the final multiplier
    assert terms.l[0] == pytest.approx(0.5 * 0.1 * np.log(1e-5))
    rng = np.random.default_rng(1)
    moved = np.repeat(X[None], 100, 0)
    moved[..., :24] += rng.normal(scale=0.01, size=(100, 1, 24))
    l_moved = u.cost_value(moved, np.zeros((100, T, 18)))
    assert np.all(l_moved >= terms.l[None] - 1e-12)
    assert np.all(u.cost_value(X, np.full((T, 18), 0.5)) > terms.l)  # effort costs
    # the cost falls as the tip approaches the target
    d = np.array([0.5, 0.2, 0.05, 0.01, 0.0])
    Xs = np.repeat(X[None], len(d), 0)
    Xs[..., u.tip_qpos[:, 0]] += d[:, None, None]
    l = u.cost_value(Xs, np.zeros((len(d), T, 18)))[:, -1]
    assert np.all(np.diff(l) < 0)
    assert not np.any(terms.lx[:, 48:]) and not np.any(terms.lxx[:, 48:])  # the target entries are constants


# --------------------------------------------------------------------------------------------- stability
@pytest.mark.parametrize("integrator", ["implicitfast", "Euler"])
def test_full_and_bang_bang_activation_stays_stable(integrator):
    e = gym.make(ID, integrator=integrator)
    u = e.unwrapped
    rng = np.random.default_rng(2)
    for name in ("all", "bang-bang"):
        e.reset(options={"condition": 0})
        for t in range(u.horizon):
            if name == "all":
                a = np.ones(18, dtype=np.float32)
            elif t % 5 == 0:
                a = rng.choice([0.0, 1.0], size=18).astype(np.float32)
            _, r, _, _, info = e.step(a)
            x = info["state"]
            assert np.all(np.isfinite(x)) and np.isfinite(r) and not info["unstable"], name
            assert np.abs(x[24:48]).max() < 20, name
            nodes = u.node_positions(x)
            assert np.abs(nodes).max() < 1.5, name  # the arm stays in one piece
            lengths = _tendon_lengths(u, x)
            rest = _tendon_lengths(u, u.initial_state(0))
            assert min(lengths[f"trans{i}"] / rest[f"trans{i}"] for i in range(1, 7)) > 0.25, name  # no collapse


def test_mujoco_jacobians_are_sensible(env):
    """mjd_transitionFD (chained over the frame skip) agrees with central differences of the env step,
    and the free arm is dissipative: no Jacobian eigenvalue grows."""
    u = env.unwrapped
    x0 = u.initial_state(1)
    rng = np.random.default_rng(4)
    x = x0
    for _ in range(15):
        x = u.step_state(x, rng.uniform(0, 0.6, 18))
    a = rng.uniform(0.1, 0.6, 18)
    A, B = linearise(u, np.stack([x, x]), np.stack([a, a]))
    h = 1e-6
    fd_A = np.stack([(u.step_state(x + h * e, a) - u.step_state(x - h * e, a))[:48] / (2 * h)
                     for e in np.eye(50)[:48]], -1)
    fd_B = np.stack([(u.step_state(x, a + h * e) - u.step_state(x, a - h * e))[:48] / (2 * h) for e in np.eye(18)], -1)
    np.testing.assert_allclose(A[0], fd_A, atol=1e-5 * np.abs(fd_A).max())
    np.testing.assert_allclose(B[0], fd_B, atol=1e-5 * np.abs(fd_B).max())
    assert np.abs(np.linalg.eigvals(A[0])).max() < 1.0 + 1e-6
    assert np.linalg.matrix_rank(B[0]) == 18  # every muscle moves the arm
