"""The reacher env: model, targets (training and the 300 test targets), success rule, cost, blind observation,
joint-limit stability and a known-model solve.

The generic protocol tests (check_env, conditions, horizon, cost derivatives, rewards, rendering) run on it
through ``tests/test_envs.py``; this file checks what is specific to it.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from env_helpers import all_conditions as _conditions
from env_helpers import rest_episode as _rest_episode

import envs  # noqa: F401  (registers the ids)
from envs.reacher.reacher import TRAIN_TARGETS, random_targets, ring_targets

ID = "gps/Reacher-v0"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ID)
    yield e
    e.close()






def _state_with_tip_at(u, point, elbow=1.0):
    x = u.state_at(u.reach_qpos(point, elbow))
    np.testing.assert_allclose(x[4:6], point, atol=1e-12)
    return x


# --------------------------------------------------------------------------------------------- model
def test_dimensions_timing_and_bounds(env):
    u = env.unwrapped
    assert u.model.nv == 2 and u.state_space.shape == (16,) and env.observation_space.shape == (16,)
    assert env.action_space.shape == (2,)
    np.testing.assert_array_equal(env.action_space.high, [1.0, 1.0])
    np.testing.assert_array_equal(env.action_space.low, [-1.0, -1.0])
    assert u.horizon == 50 and env.spec.max_episode_steps == 50
    assert u.frame_skip == 5 and u.model.opt.timestep == 0.01 and u.dt == pytest.approx(0.05)
    assert u.model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    np.testing.assert_array_equal(u.model.opt.gravity, 0.0)
    np.testing.assert_array_equal(u.model.jnt_axis, [[0, 0, 1], [0, 0, 1]])  # hinges normal to the arm plane
    assert np.all(u.model.dof_damping > 0) and np.all(u.model.dof_armature > 0)
    assert not u.model.jnt_limited[0] and u.model.jnt_limited[1]
    assert np.all(u.model.geom_contype == 0) and np.all(u.model.geom_conaffinity == 0)  # a free arm
    x0 = u.initial_state(0)
    np.testing.assert_allclose(x0[4:7], [0.21, 0.0, 0.0], atol=1e-12)  # stretched along +x


def test_reach_qpos_is_an_inverse(env):
    u = env.unwrapped
    u.initial_state(0)
    for point in random_targets(20, 1, 0.03, 0.205):
        for elbow in (1.0, -1.0):
            q = u.reach_qpos(point, elbow)
            assert np.sign(q[1]) == elbow
            np.testing.assert_allclose(u.state_at(q)[4:7], [*point, 0.0], atol=1e-12)
    with pytest.raises(ValueError, match="reach"):
        u.reach_qpos([0.25, 0.0])


# --------------------------------------------------------------------------------------------- conditions
def test_training_and_test_targets(env):
    u = env.unwrapped
    assert u.num_conditions == 8 and u.num_test_conditions == 300
    np.testing.assert_array_equal(u.train_targets, TRAIN_TARGETS)
    r_train = np.linalg.norm(u.train_targets, axis=1)
    np.testing.assert_allclose(np.sort(np.unique(r_train.round(12))), [0.09, 0.16])
    r = np.linalg.norm(u.test_targets, axis=1)
    assert np.all((r >= 0.05) & (r <= 0.19))
    angles = np.arctan2(u.test_targets[:, 1], u.test_targets[:, 0])
    assert np.histogram(angles, bins=4, range=(-np.pi, np.pi))[0].min() > 50  # spread over the workspace
    tip0 = np.array([0.21, 0.0])
    assert np.linalg.norm(np.vstack([u.train_targets, u.test_targets]) - tip0, axis=1).min() > 0.02
    # drawn once from test_seed: reproducible, and another seed draws others
    np.testing.assert_array_equal(gym.make(ID).unwrapped.test_targets, u.test_targets)
    other = gym.make(ID, test_seed=7, num_test_conditions=5).unwrapped
    assert other.num_test_conditions == 5 and not np.allclose(other.test_targets, u.test_targets[:5])
    custom = gym.make(ID, train_targets=[[0.1, 0.0], [0.0, 0.1]], test_targets=[[0.0, -0.1]]).unwrapped
    assert (custom.num_conditions, custom.num_test_conditions) == (2, 1)
    with pytest.raises(ValueError, match="train_targets"):
        gym.make(ID, train_targets=[[0.1, 0.0, 0.0]])


def test_ring_training_targets():
    rings = gym.make(ID, train_rings=4).unwrapped
    assert rings.num_conditions == 32 and rings.num_test_conditions == 300
    np.testing.assert_allclose(rings.train_targets, ring_targets(4))
    r = np.linalg.norm(rings.train_targets, axis=1)
    np.testing.assert_allclose(np.unique(r.round(12)), [0.06, 0.10, 0.14, 0.18])
    angles = np.degrees(np.arctan2(rings.train_targets[:, 1], rings.train_targets[:, 0])) % 360
    assert len(np.unique(angles.round(6))) == 32 and np.isclose(angles[8 + 1] - angles[1], 45 / 4)  # staggered
    assert np.linalg.norm(rings.train_targets - [0.21, 0.0], axis=1).min() > 0.02
    given = gym.make(ID, train_rings=4, train_targets=[[0.1, 0.0]]).unwrapped  # explicit targets win
    assert given.num_conditions == 1
    with pytest.raises(ValueError, match="positive"):
        ring_targets(0)


def test_conditions_differ_only_in_the_target(env):
    u = env.unwrapped
    x0s = np.array([u.initial_state(c) for c in _conditions(u)])
    np.testing.assert_array_equal(x0s[:, :7], np.broadcast_to(x0s[0, :7], (len(x0s), 7)))  # same arm start
    assert np.all(x0s[:, 10:] == 0)  # at rest; the target's velocity is always 0
    targets = np.vstack([u.train_targets, u.test_targets])
    np.testing.assert_allclose(x0s[:, 7:9], targets, atol=1e-12)  # the target is in the state ...
    assert np.all(x0s[:, 9] == 0)
    d = np.linalg.norm(targets[:, None] - targets[None], axis=-1)
    assert d[~np.eye(len(d), dtype=bool)].min() > 1e-4  # ... and tells every condition apart
    # the target stays in the state while the arm moves, and the model's target body follows the condition
    env.reset(options={"condition": 3})
    for _ in range(10):
        _, _, _, _, info = env.step(env.action_space.sample())
    np.testing.assert_allclose(info["state"][7:10], [*u.train_targets[3], 0.0])
    np.testing.assert_allclose(u.model.body_pos[u.target_body_id], [*u.train_targets[3], 0.0])


def test_blind_observation_has_no_target():
    blind = gym.make(ID, observation="blind")
    assert blind.observation_space.shape == (10,)
    keep = np.r_[0:7, 10:13]
    for c in (0, "test:5"):
        obs, info = blind.reset(options={"condition": c})
        np.testing.assert_array_equal(obs, info["state"][keep])
        for _ in range(3):
            obs, _, _, _, info = blind.step(blind.action_space.sample())
            np.testing.assert_array_equal(obs, info["state"][keep])
    u = blind.unwrapped
    first = u._observation(u.initial_state(0))
    for c in (1, 7, "test:0", "test:299"):
        np.testing.assert_array_equal(u._observation(u.initial_state(c)), first)
    with pytest.raises(ValueError, match="observation"):
        gym.make(ID, observation="pixels")


# --------------------------------------------------------------------------------------------- success
def test_success_rule(env):
    u = env.unwrapped
    for c in (0, 5, "test:17"):
        u.initial_state(c)
        target = u.target[:2]
        radial = target / np.linalg.norm(target)
        for offset, expected in ((0.0, True), (0.019, True), (0.021, False), (0.05, False)):
            x = _state_with_tip_at(u, target + offset * radial)
            assert u._success(x) is expected, (c, offset)
        # through the env: resting on the target succeeds, resting 2.5 cm off it does not
        assert _rest_episode(env, c, _state_with_tip_at(u, target + 0.005 * radial))["is_success"] is True
        assert _rest_episode(env, c, _state_with_tip_at(u, target - 0.025 * radial, -1.0))["is_success"] is False


def test_doing_nothing_fails_everywhere(env):
    u = env.unwrapped
    for c in range(u.num_conditions):
        info = _rest_episode(env, c, u.initial_state(c))
        assert info["is_success"] is False
        np.testing.assert_allclose(info["state"][:7], u.initial_state(c)[:7])  # the arm stays at rest
    for c in _conditions(u):
        assert not u._success(u.initial_state(c))


# --------------------------------------------------------------------------------------------- cost
def test_cost_is_smallest_at_the_target(env):
    u = env.unwrapped
    T = u.horizon
    u.initial_state(2)
    target = u.target[:2]
    radial = target / np.linalg.norm(target)
    offsets = np.array([0.08, 0.04, 0.02, 0.01, 0.003, 0.0])
    X = np.array([_state_with_tip_at(u, target + o * radial) for o in offsets])
    Z = np.zeros((len(X), T, 2))
    for t in (0, T - 1):
        l = u.cost_value(np.repeat(X[:, None], T, 1), Z)[:, t]
        assert np.all(np.diff(l) < 0), f"the cost does not fall towards the target at t={t}: {l}"
    on = u.cost(np.repeat(X[-1][None], T, 0), np.zeros((T, 2)))
    np.testing.assert_allclose(on.lx, 0.0, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(on.lxx[T - 1][4:6, 4:6]) > 0)  # a minimum in the plane
    assert on.l[T - 1] == pytest.approx(10 * on.l[0])  # the final multiplier
    rng = np.random.default_rng(3)
    moved = np.repeat(X[-1][None], 100, 0)
    moved[:, 4:6] += rng.normal(scale=0.005, size=(100, 2))
    assert np.all(u.cost_value(moved[:, None].repeat(T, 1), np.zeros((100, T, 2))) > on.l[None])
    # the torque cost is ½ wu ‖u‖² with wu = 0.01
    U = np.full((T, 2), 0.5)
    np.testing.assert_allclose(u.cost(np.repeat(X[-1][None], T, 0), U).l - on.l, 0.5 * 0.01 * 0.5)


@pytest.mark.parametrize("kwargs", [{}, {"penalty": "sqrt", "l1": 1.0, "l2": 0.0, "alpha": 1e-4},
                                    {"final_multiplier": 3.0, "action_weight": 0.1}])
def test_step_reward_is_the_vectorised_cost(kwargs):
    """env.step's scalar fast path computes exactly what cost_value computes, for every cost option."""
    env = gym.make(ID, **kwargs)
    u = env.unwrapped
    rng = np.random.default_rng(4)
    for c in (1, "test:3"):
        _, info = env.reset(options={"condition": c})
        X, U, R = [info["state"]], [], []
        for _ in range(u.horizon):
            a = rng.uniform(-1, 1, 2).astype(np.float32)
            _, r, _, _, info = env.step(a)
            X.append(info["state"])
            U.append(a.astype(np.float64))
            R.append(r)
        np.testing.assert_allclose(u.cost_value(np.array(X[:-1]), np.array(U)), -np.array(R), rtol=0, atol=1e-12)


def test_cost_options():
    with pytest.raises(ValueError, match="penalty"):
        gym.make(ID, penalty="huber")
    u = gym.make(ID, penalty="sqrt", l1=1.0, l2=0.0, alpha=1e-8).unwrapped
    u.initial_state(0)
    x = u.initial_state(0)
    d = np.linalg.norm(x[4:6] - u.target[:2])
    # the MDGPS reacher's (smoothed) pure L2 norm: l ≈ ‖d‖ + ½ wu ‖u‖²
    assert u.cost_value(x[None], np.zeros((1, 2)))[0] == pytest.approx(d, rel=1e-6)


# --------------------------------------------------------------------------------------------- physics
def test_full_torque_into_the_elbow_limit_is_stable(env):
    u = env.unwrapped
    for sign in (1.0, -1.0):
        env.reset(options={"condition": 0})
        worst = 0.0
        for _ in range(u.horizon):
            _, r, _, _, info = env.step(np.array([sign, sign], dtype=np.float32))
            x = info["state"]
            assert np.all(np.isfinite(x)) and np.isfinite(r) and not info["unstable"]
            worst = max(worst, abs(x[1]) - 3.0)
        assert 0.0 < worst < 0.05  # it reaches the ±3 rad limit and does not go through it
        assert abs(x[2]) < 4.5  # the shoulder spins at most at about τ_max / damping = 4 rad/s


def test_bang_bang_torques_stay_finite(env):
    u = env.unwrapped
    rng = np.random.default_rng(7)
    for c in (2, "test:100"):
        env.reset(options={"condition": c})
        for t in range(u.horizon):
            if t % 5 == 0:
                a = rng.choice([-1.0, 1.0], size=2).astype(np.float32)
            _, r, _, _, info = env.step(a)
            assert np.all(np.isfinite(info["state"])) and np.isfinite(r) and not info["unstable"]
            assert abs(info["state"][1]) < 3.05


def test_known_model_solves_a_training_and_a_test_target():
    """iLQR on the true model brings the fingertip onto the target (the feasibility check, two conditions)."""
    from gps_agents.algorithms.ilqg import ILQG

    env = gym.make(ID)
    agent = ILQG(env=env, seed=0, max_iter=100, conditions=[3, "test:0"])
    agent.learn(2 * 2 * env.unwrapped.horizon)
    samples = agent.last_samples
    assert samples.success[:, 0].all()
    u = env.unwrapped
    assert np.all(u.tip_distance(samples.X[:, 0, -1]) < 0.005)
