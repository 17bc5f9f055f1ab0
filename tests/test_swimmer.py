"""The planar swimmer: model, fluid, conditions, underactuation, success rule, cost, blind observation, stability.

The generic protocol tests (check_env, conditions, horizon, cost derivatives, rewards, rendering,
determinism) run on it through ``tests/test_envs.py``; this file checks what is specific to it.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from env_helpers import all_conditions as _conditions

import envs  # noqa: F401  (registers the gps/* ids)
from envs.swimmer.swimmer import swimmer_xml

ENV_ID = "gps/Swimmer-v0"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID)
    yield e
    e.close()




def _episode(env, condition, actions, state=None):
    """Run a whole episode of ``actions`` (a function of t, or one action for every step); return the states
    x_0..x_T and the last info."""
    u = env.unwrapped
    options = {"condition": condition} if state is None else {"condition": condition, "state": state}
    _, info = env.reset(options=options)
    states = [info["state"]]
    for t in range(u.horizon):
        a = actions(t) if callable(actions) else actions
        _, _, _, _, info = env.step(np.asarray(a, dtype=np.float32))
        states.append(info["state"])
    return np.array(states), info


def _travelling_wave(frequency=2.0, phase=1.2, dt=0.05):
    return lambda t: np.sin(2 * np.pi * frequency * t * dt - np.array([0.0, phase]))


def _at_rest(u, x, y, heading=0.0):
    state = np.zeros(u.state_space.shape)
    state[:3] = x, y, heading
    return state


# --------------------------------------------------------------------------------------------- model
def test_dimensions_timing_and_fluid(env):
    u = env.unwrapped
    m = u.model
    assert m.nq == m.nv == 5 and u.state_space.shape == (10,) and env.observation_space.shape == (10,)
    assert env.action_space.shape == (2,)
    np.testing.assert_array_equal(env.action_space.high, 1.0)
    np.testing.assert_array_equal(env.action_space.low, -1.0)
    np.testing.assert_array_equal(m.actuator_gear[:, 0], 80.0)
    assert u.horizon == 100 and u.frame_skip == 20 and m.opt.timestep == 0.0025 and u.dt == pytest.approx(0.05)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    np.testing.assert_array_equal(m.opt.gravity, 0.0)
    assert m.opt.density == 1000.0 and m.opt.viscosity == 0.1
    types = [mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_SLIDE] + [mujoco.mjtJoint.mjJNT_HINGE] * 3
    assert list(m.jnt_type) == types
    np.testing.assert_array_equal(m.jnt_stiffness[:3], 0.0)  # the root moves freely ...
    np.testing.assert_array_equal(m.dof_damping[:3], 0.0)
    assert np.all(m.jnt_stiffness[3:] > 0) and np.all(m.dof_damping[3:] > 0)  # ... the spine is elastic
    assert not np.any(m.geom_contype) and not np.any(m.geom_conaffinity)  # no contacts at all
    assert u.body_length == pytest.approx(1.5)
    assert 1.0 <= np.linalg.norm(u.target) / u.body_length <= 2.0  # the target is 1-2 body lengths away


def test_more_links():
    u = gym.make(ENV_ID, num_links=5).unwrapped
    assert u.state_space.shape == (14,) and u.action_space.shape == (4,) and u.model.nbody == 6
    assert u.body_length == pytest.approx(2.5)
    x0 = u.initial_state(1)
    assert x0[2] == u.train_headings[1] and not np.any(x0[3:])
    with pytest.raises(ValueError, match="num_links"):
        gym.make(ENV_ID, num_links=1)


def test_the_nose_is_the_root(env):
    """(x, y) in the state are the front tip of the head, for any heading and shape."""
    u = env.unwrapped
    rng = np.random.default_rng(0)
    data = mujoco.MjData(u.model)
    sid = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_SITE, "nose")
    head = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_GEOM, "head")
    for _ in range(5):
        data.qpos[:] = rng.normal(size=5)
        mujoco.mj_forward(u.model, data)
        np.testing.assert_allclose(data.site_xpos[sid][:2], data.qpos[:2], atol=1e-12)
        # the head capsule ends at the nose: its centre is half a link behind it, along the heading
        back = -np.array([np.cos(data.qpos[2]), np.sin(data.qpos[2])]) * 0.25
        np.testing.assert_allclose(data.geom_xpos[head][:2], data.qpos[:2] + back, atol=1e-12)


# --------------------------------------------------------------------------------------------- fluid
def test_fluid_drag_is_anisotropic(env):
    """A straight swimmer coasting sideways slows down much faster than one coasting lengthwise."""
    u = env.unwrapped
    speeds = {}
    for name, velocity in (("lengthwise", (1.0, 0.0)), ("sideways", (0.0, 1.0))):
        x = _at_rest(u, 0.0, 0.0)
        x[5:7] = velocity
        states, _ = _episode(env, 0, np.zeros(2), x)
        speeds[name] = np.linalg.norm(states[10, 5:7])  # after 0.5 s
        assert np.linalg.norm(states[-1, 5:7]) < np.linalg.norm(states[0, 5:7])
    assert speeds["sideways"] < 0.5 * speeds["lengthwise"], speeds


def test_euler_is_close_to_a_fine_rk4_reference(env):
    """The integration the env uses (Euler, 2.5 ms) against RK4 at 0.5 ms, for an open-loop swimming gait."""
    u = env.unwrapped
    wave = _travelling_wave()
    ends = []
    for integrator, timestep in ((mujoco.mjtIntegrator.mjINT_EULER, u.model.opt.timestep),
                                 (mujoco.mjtIntegrator.mjINT_RK4, 0.0005)):
        m = mujoco.MjModel.from_xml_string(swimmer_xml())
        m.opt.integrator, m.opt.timestep = integrator, timestep
        d = mujoco.MjData(m)
        for t in range(u.horizon):
            d.ctrl[:] = wave(t)
            mujoco.mj_step(m, d, nstep=round(u.dt / timestep))
        ends.append(d.qpos[:2].copy())
    euler, reference = ends
    assert np.linalg.norm(reference) > u.body_length  # the gait swims ...
    assert np.linalg.norm(euler - reference) < 0.25 * np.linalg.norm(reference)  # ... and Euler tracks it


def test_zero_torque_stays_put_and_fails(env):
    u = env.unwrapped
    for c in _conditions(u):
        x0 = u.initial_state(c)
        states, info = _episode(env, c, np.zeros(2))
        np.testing.assert_allclose(states, np.broadcast_to(x0, states.shape), atol=1e-12)
        assert info["is_success"] is False
        assert u.nose_distance(states[-1]) > 1.5


def test_undulation_swims_and_a_held_shape_does_not(env):
    """Underactuated: only changing the shape moves the body; a bent shape held still stays where it is."""
    u = env.unwrapped
    states, _ = _episode(env, 0, _travelling_wave())
    assert np.linalg.norm(states[-1, :2] - states[0, :2]) > 0.8 * u.body_length
    assert np.abs(states[:, 3:5]).max() < 1.5  # the spring keeps the bends moderate (no coiling)
    bent = _at_rest(u, 0.0, 0.0, 0.5)
    bent[3:5] = 0.8, -0.8  # the static bend of full torque: τ/k = 80/100 rad
    states, _ = _episode(env, 0, np.array([1.0, -1.0]), bent)
    np.testing.assert_allclose(states, np.broadcast_to(bent, states.shape), atol=1e-9)


# --------------------------------------------------------------------------------------------- conditions
def test_conditions_rotate_the_start_heading(env):
    u = env.unwrapped
    headings = []
    for c in _conditions(u):
        x0 = u.initial_state(c)
        np.testing.assert_array_equal(np.delete(x0, 2), 0.0)  # at rest, straight, nose at the origin
        headings.append(x0[2])
        np.testing.assert_array_equal(u.target, [1.8, 0.0])  # one fixed target
    np.testing.assert_array_equal(headings, [*u.train_headings, *u.test_headings])
    assert len(set(headings)) == len(headings) and 0.0 not in headings
    train = np.abs(u.train_headings)
    test = np.abs(u.test_headings)
    assert np.any(test < train.min()) and np.any((test > train.min()) & (test < train.max())) and np.any(test > train.max())


# --------------------------------------------------------------------------------------------- success
def test_success_rule(env):
    u = env.unwrapped
    u.initial_state(2)
    for offset, expected in ((0.0, True), (0.14, True), (0.16, False), (1.0, False)):
        for angle in (0.0, 2.0, -2.5):
            p = u.target + offset * np.array([np.cos(angle), np.sin(angle)])
            assert u._success(_at_rest(u, *p, heading=angle)) is expected, (offset, angle)
    # through whole episodes at rest: at the target → success, 0.2 m short → failure
    for offset, expected in ((0.05, True), (0.2, False)):
        _, info = _episode(env, 1, np.zeros(2), _at_rest(u, u.target[0] - offset, 0.0))
        assert info["is_success"] is expected


# --------------------------------------------------------------------------------------------- cost
def test_cost_is_smallest_at_the_target(env):
    u = env.unwrapped
    T = u.horizon
    u.initial_state(0)
    distances = np.array([2.0, 1.0, 0.5, 0.15, 0.05, 0.01, 0.0])
    X = np.array([_at_rest(u, u.target[0] - d, 0.0) for d in distances])
    U = np.zeros((len(X), T, 2))
    l = u.cost_value(np.repeat(X[:, None], T, 1), U)
    assert np.all(np.diff(l, axis=0) < 0), "the cost does not fall towards the target"
    np.testing.assert_allclose(l[:, T - 1], 10 * T * l[:, 0])  # linear ramp (t+1)/T, ×10 at T−1
    np.testing.assert_allclose(l[:, T // 2 - 1], 0.5 * T * l[:, 0])
    terms = u.cost(np.repeat(X[-1][None], T, 0), np.zeros((T, 2)))
    np.testing.assert_allclose(terms.lx, 0.0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(terms.lxx[T - 1][:2, :2]) > 0)
    assert not np.any(terms.lxx[:, 2:, :]) and not np.any(terms.lx[:, 2:])  # only the nose position is costed
    rng = np.random.default_rng(1)
    moved = np.repeat(X[-1][None], 100, 0)
    moved[:, :2] += rng.normal(scale=0.01, size=(100, 2))
    assert np.all(u.cost_value(moved[:, None].repeat(T, 1), np.zeros((100, T, 2))) > terms.l[None])
    # the torque cost: ½ wu Σ u²
    c = u.cost(np.repeat(X[-1][None], T, 0), np.full((T, 2), 0.5))
    np.testing.assert_allclose(c.l - terms.l, 0.5 * 0.01 * 0.5)


# --------------------------------------------------------------------------------------------- observation
def test_blind_observation_drops_the_nose_position():
    blind = gym.make(ENV_ID, observation="blind")
    assert blind.observation_space.shape == (8,)
    rng = np.random.default_rng(2)
    obs, info = blind.reset(options={"condition": 3})
    np.testing.assert_array_equal(obs, info["state"][2:])
    for _ in range(5):
        obs, _, _, _, info = blind.step(blind.action_space.sample() * rng.uniform())
        np.testing.assert_array_equal(obs, info["state"][2:])
    with pytest.raises(ValueError, match="observation"):
        gym.make(ENV_ID, observation="pixels")


# --------------------------------------------------------------------------------------------- stability
def test_bang_bang_torques_stay_finite(env):
    u = env.unwrapped
    rng = np.random.default_rng(3)
    for c in (0, "test:5"):
        env.reset(options={"condition": c})
        for t in range(u.horizon):
            if t % 3 == 0:
                a = rng.choice([-1.0, 1.0], size=2).astype(np.float32)
            _, r, _, _, info = env.step(a)
            assert np.all(np.isfinite(info["state"])) and np.isfinite(r) and not info["unstable"]
            assert np.abs(info["state"][3:5]).max() < 2.5 and np.abs(info["state"][5:]).max() < 30
