"""The planar walker: model, conditions, success rule, cost, contact stability, stabilising demonstration.

The generic protocol tests (check_env, conditions, horizon, cost derivatives, rewards, rendering,
determinism) run on ``gps/Walker-v0`` through ``tests/test_envs.py``; this file checks what is specific to it.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from env_helpers import all_conditions as _conditions

from envs.walker.demo import linearise
from envs.walker.walker import TORSO_Z

ID = "gps/Walker-v0"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ID)
    yield e
    e.close()




def _episode(env, condition, policy, state=None):
    """Run one episode with ``policy(t, x)``; return the states x_0..x_{T-1} and the last info."""
    options = {"condition": condition} if state is None else {"condition": condition, "state": state}
    _, info = env.reset(options=options)
    u = env.unwrapped
    X = [info["state"]]
    for t in range(u.horizon):
        _, _, _, _, info = env.step(np.asarray(policy(t, X[-1]), dtype=np.float32))
        X.append(info["state"])
    return np.array(X[:u.horizon]), info


def _walking_states(u, speed, T=None, height=1.2):
    """A hand-made trajectory: upright at ``height``, moving forward at ``speed``."""
    T = T or u.horizon
    X = np.zeros((T, u.state_space.shape[0]))
    X[:, 0] = speed * u.dt * np.arange(T)
    X[:, 1] = height
    X[:, u.model.nv] = speed
    X[:, -1] = u.target_speed
    return X


# --------------------------------------------------------------------------------------------- model
def test_dimensions_timing_and_model(env):
    u = env.unwrapped
    m = u.model
    assert (m.nq, m.nv, m.nu) == (9, 9, 6) and m.nbody == 8  # world + torso + 2 × (thigh, shin, foot)
    assert u.state_space.shape == (19,) and env.observation_space.shape == (19,) and env.action_space.shape == (6,)
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    np.testing.assert_array_equal(env.action_space.high, 1.0)
    assert u.horizon == 100 and u.frame_skip == 5 and m.opt.timestep == 0.01 and u.dt == pytest.approx(0.05)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert m.opt.gravity[2] == pytest.approx(-9.81)
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_WARMSTART
    assert mujoco.mj_getTotalmass(m) == pytest.approx(22.0)
    np.testing.assert_array_equal(m.actuator_gear[:, 0], [100, 100, 50, 100, 100, 50])
    types = [m.jnt_type[j] for j in range(m.njnt)]
    assert types[:2] == [mujoco.mjtJoint.mjJNT_SLIDE] * 2 and all(t == mujoco.mjtJoint.mjJNT_HINGE for t in types[2:])
    assert np.all(m.dof_damping[3:] > 0) and np.all(m.dof_armature[3:] > 0) and np.all(m.dof_damping[:3] == 0)
    implicit = gym.make(ID, integrator="implicitfast").unwrapped
    assert implicit.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    with pytest.raises(ValueError, match="integrator"):
        gym.make(ID, integrator="RK4")
    with pytest.raises(ValueError, match="observation"):
        gym.make(ID, observation="pixels")


def test_start_is_standing_on_the_floor(env):
    u = env.unwrapped
    x0 = u.initial_state(0)
    np.testing.assert_array_equal(x0[:18], np.r_[0.0, TORSO_Z, np.zeros(16)])
    d = mujoco.MjData(u.model)
    d.qpos[:] = x0[:9]
    mujoco.mj_forward(u.model, d)
    for side in "rl":  # the foot soles touch the floor
        g = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_GEOM, f"foot_{side}")
        assert d.geom_xpos[g, 2] - u.model.geom_size[g, 0] == pytest.approx(0.0, abs=1e-9)


def test_conditions_differ_only_in_the_target_speed(env):
    u = env.unwrapped
    speeds = [u.initial_state(c)[-1] for c in _conditions(u)]
    np.testing.assert_allclose(speeds, [0.6, 0.8, 1.0, 1.2, 0.7, 0.9, 1.1, 0.5, 1.3])
    x0s = np.array([u.initial_state(c) for c in _conditions(u)])
    np.testing.assert_array_equal(x0s[:, :18], np.broadcast_to(x0s[0, :18], x0s[:, :18].shape))
    # v* stays in the state while the walker moves
    env.reset(options={"condition": "test:1"})
    for _ in range(3):
        _, _, _, _, info = env.step(env.action_space.sample())
        assert info["state"][-1] == pytest.approx(0.9)


def test_blind_observation_drops_the_target():
    blind = gym.make(ID, observation="blind")
    assert blind.observation_space.shape == (18,)
    obs, info = blind.reset(options={"condition": 2})
    np.testing.assert_array_equal(obs, info["state"][:18])
    obs, _, _, _, info = blind.step(blind.action_space.sample())
    np.testing.assert_array_equal(obs, info["state"][:18])


# --------------------------------------------------------------------------------------------- success
def test_success_rule_on_trajectories(env):
    u = env.unwrapped
    for c in (0, 3, "test:3"):
        u.initial_state(c)
        v = u.target_speed
        assert u.trajectory_success(_walking_states(u, v))
        assert u.trajectory_success(_walking_states(u, 0.81 * v))
        assert not u.trajectory_success(_walking_states(u, 0.79 * v))  # too slow
        fell = _walking_states(u, v)
        fell[57, 1] = 0.79  # one step with the torso below the fall height
        assert not u.trajectory_success(fell)
        fell[57, 1] = 0.81
        assert u.trajectory_success(fell)
        assert not u.trajectory_success(_walking_states(u, v, height=0.75))
    batch = np.stack([_walking_states(u, u.target_speed), _walking_states(u, 0.5 * u.target_speed)])
    np.testing.assert_array_equal(u.trajectory_success(batch), [True, False])


def test_success_through_episodes(env):
    u = env.unwrapped
    # doing nothing: the walker collapses on every training condition
    for c in range(u.num_conditions):
        X, info = _episode(env, c, lambda t, x: np.zeros(6))
        assert info["is_success"] is False and X[:, 1].min() < u.fall_height
    # the demonstration walks at ~0.6-0.8 m/s without falling: a success for v* = 0.6, a near miss (too slow,
    # but upright) for v* = 1.2
    for c, expected in ((0, True), (3, False)):
        demo = u.demonstration(c)
        X, info = _episode(env, c, demo.act)
        assert np.abs(X - demo.X).max() < 0.05  # float32 actions: close to the nominal, not bit-equal
        assert X[:, 1].min() > 1.0
        assert info["is_success"] is expected
        assert bool(u.trajectory_success(X)) is expected
        assert u._min_height == pytest.approx(X[:, 1].min())  # the record of the lowest torso, x_0..x_{T-1}


# --------------------------------------------------------------------------------------------- cost
def test_cost_is_smallest_when_walking_upright_at_the_target_speed(env):
    u = env.unwrapped
    T = u.horizon
    u.initial_state(2)
    X = _walking_states(u, u.target_speed)
    U = np.zeros((T, 6))
    terms = u.cost(X, U)
    np.testing.assert_allclose(terms.l, 0.0, atol=1e-12)
    np.testing.assert_allclose(terms.lx, 0.0, atol=1e-12)
    rng = np.random.default_rng(0)
    for k in (0, 1, 2, 9):  # position (free), height, pitch, forward speed
        for delta in (-0.1, 0.1):
            Y = X.copy()
            Y[:, k] += delta
            l = u.cost_value(Y, U)
            assert np.all(l == 0) if k == 0 else np.all(l > 0)
    assert np.all(u.cost_value(X, rng.uniform(-1, 1, (T, 6))) > 0)
    # the state weights: speed, height, pitch, torque
    Y = X.copy()
    Y[:, 9] += 0.5
    np.testing.assert_allclose(u.cost_value(Y, U), 0.5 * 1.0 * 0.25)
    Y = X.copy()
    Y[:, 1] -= 0.1
    np.testing.assert_allclose(u.cost_value(Y, U), 0.5 * 10.0 * 0.01)
    np.testing.assert_allclose(u.cost_value(X, np.ones((T, 6))), 0.5 * 0.01 * 6)
    assert not np.any(terms.lxx[:, -1]) and not np.any(terms.lxx[:, :, -1])  # v* is not differentiated


# --------------------------------------------------------------------------------------------- contacts
def _max_penetration(u):
    d = u.data
    return max([0.0] + [-d.contact[i].dist for i in range(d.ncon)])


@pytest.mark.parametrize("integrator", ["Euler", "implicitfast"])
def test_contacts_are_stable_under_full_torque(integrator):
    e = gym.make(ID, integrator=integrator)
    u = e.unwrapped
    pushes = {"ankles down": [0, 0, -1, 0, 0, -1], "ankles up": [0, 0, 1, 0, 0, 1], "knees": [0, 1, 0, 0, 1, 0],
              "all +": [1] * 6, "all -": [-1] * 6}
    for name, a in pushes.items():
        e.reset(options={"condition": 0})
        worst = 0.0
        for _ in range(u.horizon):
            _, r, _, _, info = e.step(np.array(a, dtype=np.float32))
            assert np.all(np.isfinite(info["state"])) and np.isfinite(r) and not info["unstable"], name
            assert np.abs(info["state"][9:18]).max() < 50, name
            worst = max(worst, _max_penetration(u))
        assert worst < 0.05, f"{name}: penetration {worst:.3f} m"
    rng = np.random.default_rng(1)
    e.reset(options={"condition": 3})
    worst = 0.0
    for t in range(u.horizon):
        if t % 10 == 0:
            a = rng.choice([-1.0, 1.0], size=6).astype(np.float32)
        _, _, _, _, info = e.step(a)
        assert np.all(np.isfinite(info["state"])) and not info["unstable"]
        worst = max(worst, _max_penetration(u))
        heights = u.data.geom_xpos[1:, 2]  # every link's centre stays above the floor: no tunnelling
        assert heights.min() > 0.02
    assert worst < 0.08


def test_walking_contacts_are_shallow(env):
    u = env.unwrapped
    demo = u.demonstration(1)
    env.reset(options={"condition": 1})
    worst = 0.0
    for t in range(u.horizon):
        env.step(demo.act(t, u.state).astype(np.float32))
        worst = max(worst, _max_penetration(u))
    assert 0.0 < worst < 0.02


# --------------------------------------------------------------------------------------------- demonstration
def test_demonstration_is_a_consistent_tvlg_controller(env):
    u = env.unwrapped
    demo = u.demonstration(2)
    T, dX, dU = u.horizon, 19, 6
    assert demo.X.shape == (T, dX) and demo.U.shape == (T, dU) and demo.K.shape == (T, dU, dX)
    assert demo.k.shape == (T, dU) and demo.covariance.shape == (T, dU, dU)
    np.testing.assert_allclose(np.einsum("tij,tj->ti", demo.K, demo.X) + demo.k, demo.U, atol=1e-12)
    np.testing.assert_allclose(demo.covariance, np.broadcast_to(0.05 ** 2 * np.eye(dU), (T, dU, dU)))
    assert not np.any(demo.K[..., -1])  # no gain on the constant v*
    np.testing.assert_array_equal(demo.X[0], u.initial_state(2))
    assert np.all(np.abs(demo.U) <= 1.0)
    # open-loop replay of Ū reproduces X̄ exactly: the nominal is a trajectory of the env itself
    x = demo.X[0]
    for t in range(T - 1):
        x = u.step_state(x, demo.U[t])
        np.testing.assert_array_equal(x, demo.X[t + 1])
    assert u.demonstration(2) is demo  # cached
    assert u.average_speed(demo.X[0], demo.X[-1]) > 0.6 and demo.X[:, 1].min() > 1.1


def test_demonstration_stabilises_perturbed_starts_and_noise(env):
    u = env.unwrapped
    rng = np.random.default_rng(3)
    for c in (0, 3):
        demo = u.demonstration(c)
        x0 = u.initial_state(c).copy()
        x0[9:18] += rng.normal(scale=0.2, size=9)
        X, _ = _episode(env, c, demo.act, state=x0)
        assert X[:, 1].min() > 1.0
        # open loop from the same perturbed start, the gait falls: the feedback is what keeps it walking
        X_open, _ = _episode(env, c, lambda t, x, demo=demo: demo.U[t], state=x0)
        assert X_open[:, 1].min() < u.fall_height
        noise = rng.normal(scale=0.05, size=(u.horizon, 6))
        X, _ = _episode(env, c, lambda t, x, demo=demo, noise=noise: demo.act(t, x) + noise[t])
        assert X[:, 1].min() > u.fall_height


def test_mujoco_jacobians_are_sensible(env):
    """mjd_transitionFD chained over the frame skip agrees with central differences of the env step."""
    u = env.unwrapped
    demo = u.demonstration(1)
    for t in (10, 37):
        A, B = linearise(u, demo.X[t:t + 2], demo.U[t:t + 2])
        x, a, h = demo.X[t], demo.U[t], 1e-6
        fd_B = np.stack([(u.step_state(x, a + h * e) - u.step_state(x, a - h * e))[:18] / (2 * h) for e in np.eye(6)], -1)
        np.testing.assert_allclose(B[0], fd_B, rtol=1e-3, atol=1e-3 * np.abs(fd_B).max())
        assert np.all(np.isfinite(A)) and np.abs(A).max() < 1e3
