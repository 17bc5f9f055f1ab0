"""The door-opening env (``gps/Door-v0``): model, conditions, success rule, cost, blind observation, and the
physics that makes the task honest (only the hook on the handle opens the door; contacts stay stable).

The generic protocol tests (check_env, conditions, horizon, cost derivatives, rewards, rendering,
determinism) run on this env through ``tests/test_envs.py``; this file checks what is specific to it.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from env_helpers import all_conditions as _conditions

import envs  # noqa: F401  (registers gps/*)
from envs.door.door import GRIP_SEED
from envs.door.model import HOOK_DROP, HOOK_RADIUS, SITES, START_QPOS

ENV_ID = "gps/Door-v0"
HINGE = 6  # index of the door hinge in q
#: the arm pointing straight up: clear of the door at any angle down to −1 rad in every condition
ARM_UP = (0.0, -1.4, 0.0, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID)
    yield e
    e.close()




def _grip_path(u, angles):
    """Grip postures along the door angles, by continuation from the closed door."""
    q, out = None, []
    for th in angles:
        q = u.grip_qpos(th, None if q is None else q[:6])
        out.append(q)
    return out


def _episode(env, condition, x, policy=None):
    """Start at state x and run a whole episode (zero torque, or ``policy(u, state)``); return the states
    and the last info."""
    u = env.unwrapped
    env.reset(options={"condition": condition, "state": x})
    states, info = [x], None
    for _ in range(u.horizon):
        a = np.zeros(u.action_space.shape) if policy is None else policy(u, u.state)
        _, _, _, _, info = env.step(np.asarray(a, dtype=np.float32))
        states.append(info["state"])
    return np.array(states), info


def _push(direction, sites=(0, 1)):
    """A policy that pushes the given EE sites along ``direction`` with saturated torques (J^T F scaled)."""
    data = {}

    def policy(u, x):
        d = data.setdefault("d", mujoco.MjData(u.model))
        d.qpos[:] = x[:u.model.nv]
        _, jacs = u._site_kinematics(u.model, d)
        tau = sum(jacs[s, :, :6] for s in sites).T @ np.asarray(direction, dtype=np.float64)
        high = u.action_space.high.astype(np.float64)
        return tau * np.min(high / np.maximum(np.abs(tau), 1e-12))

    return policy


def _hook_state(u, tip, hinge=0.0):
    """A state at rest with the hook upright at ``tip``, the arm clear of everything (up to 1 mm), from the
    first of a few (fixed) IK seeds that gives one."""
    rng = np.random.default_rng(0)
    seeds = [GRIP_SEED, START_QPOS, (0.0, 0.8, 0.0, -1.4, 0.6, 0.0)]
    for seed in seeds + [np.asarray(seeds[2]) + rng.normal(scale=0.5, size=6) for _ in range(30)]:
        q = u.hook_qpos(tip, hinge, seed)
        x = u.state_at(q)
        if np.abs(u.site_positions(x)[1] - tip).max() > 1e-8 or np.abs(q[:6]).max() > 2 * np.pi:
            continue
        data = mujoco.MjData(u.model)
        data.qpos[:] = q
        mujoco.mj_forward(u.model, data)
        deep = [k for k in data.contact[:data.ncon] if k.dist < -0.001
                and {u.model.geom(k.geom1).name, u.model.geom(k.geom2).name} != {"hook_drop", "bar"}]
        if not deep:
            return x
    raise AssertionError(f"no clear hook posture at {tip}")


def _worst_penetration(u):
    return -min([0.0] + [u.data.contact[i].dist for i in range(u.data.ncon)])


# --------------------------------------------------------------------------------------------- model
def test_dimensions_timing_and_model(env):
    u = env.unwrapped
    m = u.model
    assert m.nv == 7 and m.nu == 6 and u.state_space.shape == (44,) and env.observation_space.shape == (44,)
    np.testing.assert_array_equal(env.action_space.low, -env.action_space.high)
    np.testing.assert_allclose(env.action_space.high, 10 * np.array([3.09, 1.08, 0.393, 0.674, 0.152, 0.098]),
                               rtol=1e-6)
    assert u.horizon == 100 and u.frame_skip == 5 and m.opt.timestep == 0.01 and u.dt == pytest.approx(0.05)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    np.testing.assert_array_equal(m.opt.gravity, 0.0)
    hinge = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "door_hinge")
    assert hinge == HINGE and m.jnt_limited[hinge] and tuple(m.jnt_range[hinge]) == (-2.0, 0.0)
    assert m.dof_damping[HINGE] == 5.0 and np.all(m.dof_damping[:6] > 0) and np.all(m.dof_armature[:6] > 0)
    door = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "door")
    np.testing.assert_allclose(2 * m.geom_size[door], [0.04, 1.0, 1.2])
    assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) for i in u.ee_site_ids] == list(SITES)



def test_blind_observation_is_joints_only():
    blind = gym.make(ENV_ID, observation="blind")
    assert blind.observation_space.shape == (14,)
    rng = np.random.default_rng(0)
    for c in (0, "test:1"):
        obs, info = blind.reset(options={"condition": c})
        np.testing.assert_array_equal(obs, info["state"][:14])
        for _ in range(3):
            obs, _, _, _, info = blind.step(blind.action_space.sample() * rng.uniform())
            np.testing.assert_array_equal(obs, info["state"][:14])
    u = blind.unwrapped  # the blind x_0 (the hinge angle included) is the same in every condition
    first = u._observation(u.initial_state(0))
    for c in _conditions(u):
        np.testing.assert_array_equal(u._observation(u.initial_state(c)), first)
    with pytest.raises(ValueError, match="observation"):
        gym.make(ENV_ID, observation="pixels")
    with pytest.raises(ValueError, match="penalty"):
        gym.make(ENV_ID, penalty="huber")


def test_conditions_move_the_base_and_not_the_door(env):
    u = env.unwrapped
    x0s, bases = [], []
    for c in _conditions(u):
        x0 = u.initial_state(c)
        x0s.append(x0)
        bases.append(u.model.body_pos[u.base_body_id].copy())
    x0s, bases = np.array(x0s), np.array(bases)
    np.testing.assert_array_equal(x0s[:, :14], np.broadcast_to(x0s[0, :14], x0s[:, :14].shape))  # same q, at rest
    assert x0s[0, HINGE] == 0.0 and np.all(x0s[:, 29:] == 0)  # door closed, everything at rest
    pts = x0s[:, 14:29].reshape(-1, 5, 3)
    np.testing.assert_allclose(pts[:, :2] - pts[:1, :2], np.broadcast_to((bases - bases[:1])[:, None], (len(bases), 2, 3)),
                               atol=1e-12)  # the hook moves with the base ...
    np.testing.assert_array_equal(pts[:, 2:], np.broadcast_to(pts[:1, 2:], pts[:, 2:].shape))  # ... the door does not
    np.testing.assert_allclose(bases[:4, :2] - u.base_position[:2], [[0, 0], [0, 0.1], [0.1, 0], [0.1, 0.1]])
    d = np.linalg.norm(bases[:, None] - bases[None], axis=-1)
    assert d[~np.eye(len(d), dtype=bool)].min() > 0.04, "two conditions share a base position"


def test_start_is_clear_of_the_door_and_doing_nothing_fails(env):
    u = env.unwrapped
    for c in _conditions(u):
        u.initial_state(c)
        data = mujoco.MjData(u.model)
        data.qpos[:] = u.start_qpos
        mujoco.mj_forward(u.model, data)
        assert data.ncon == 0
        above = u.site_positions(u.initial_state(c))
        assert np.linalg.norm(above[1] - above[2]) > 0.3  # the hook starts well away from its approach point
    for c in range(u.num_conditions):
        states, info = _episode(env, c, u.initial_state(c))
        assert info["is_success"] is False and np.all(states[:, HINGE] == 0.0)


# --------------------------------------------------------------------------------------------- success
def test_success_rule(env):
    u = env.unwrapped
    x = u.initial_state(0)
    for hinge, expected in ((0.0, False), (-0.5, False), (-0.99, False), (-1.01, True), (-1.5, True)):
        y = x.copy()
        y[HINGE] = hinge
        assert bool(u.door_open(y)) is expected
    for c in (0, u.num_conditions - 1, "test:0"):
        u.initial_state(c)
        for hinge, expected in ((-1.05, True), (-0.95, False)):
            start = u.state_at([*ARM_UP, hinge])
            states, info = _episode(env, c, start)  # at rest, arm out of the way: the door stays where it is
            assert info["is_success"] is expected, (c, hinge)
            np.testing.assert_allclose(states[:, HINGE], hinge, atol=1e-9)


# --------------------------------------------------------------------------------------------- cost
def test_cost_is_smallest_with_the_door_open_and_the_hook_on_the_handle(env):
    u = env.unwrapped
    T, nu = u.horizon, u.action_space.shape[0]
    u.initial_state(1)
    angles = np.linspace(0.0, u.hinge_target, 13)
    X = np.array([u.state_at(q) for q in _grip_path(u, angles)])
    P = u.site_positions(X)
    np.testing.assert_allclose(P[:, 0], P[:, 3], atol=1e-8)
    np.testing.assert_allclose(P[:, 1], P[:, 4], atol=1e-8)
    zeros = np.zeros((T, nu))
    l = u.cost_value(np.repeat(X[:, None], T, 1), np.zeros((len(X), T, nu)))
    for t in (u.approach_steps, 60, T - 1):  # the grip phase: the cost falls as the door opens toward θ*
        assert np.all(np.diff(l[:, t]) < 0), (t, l[:, t])
    full = X[-1]
    terms = u.cost(np.repeat(full[None], T, 0), zeros)
    np.testing.assert_allclose(terms.lx[u.approach_steps:], 0.0, atol=1e-6)  # a stationary point of the grip ...
    rng = np.random.default_rng(4)
    moved = np.repeat(full[None], 100, 0)
    moved[:, 14:29] += rng.normal(scale=0.01, size=(100, 15))
    moved[:, HINGE] += rng.normal(scale=0.05, size=100)
    l_moved = u.cost_value(moved[:, None].repeat(T, 1), np.zeros((100, T, nu)))
    assert np.all(l_moved[:, u.approach_steps:] > terms.l[None, u.approach_steps:])  # ... and its minimum
    # the approach phase: the hook upright in the gap's plane above the bar is best, not the grip
    above = u.door_sites(0.0)[0]
    approach = _hook_state(u, above)
    l_app = u.cost_value(np.stack([np.repeat(approach[None], T, 0), np.repeat(X[0][None], T, 0)]),
                         np.zeros((2, T, nu)))
    assert np.all(l_app[0, :u.approach_steps] < l_app[1, :u.approach_steps])
    assert np.all(l_app[0, u.approach_steps:] > l_app[1, u.approach_steps:])
    with_log = gym.make(ENV_ID, penalty="log").unwrapped
    with_log.initial_state(1)
    assert np.all(np.isfinite(with_log.cost(np.repeat(full[None], T, 0), zeros).lxx))


def test_cost_terms_and_weights(env):
    """l_t = torque + door ramp + waypoints, with the phase switch at T/4, checked term by term."""
    u = env.unwrapped
    T = u.horizon
    u.initial_state(0)
    rng = np.random.default_rng(5)
    x = u.initial_state(0) + rng.normal(scale=0.05, size=44)
    X, U = np.repeat(x[None], T, 0), rng.normal(size=(T, 6))
    l = u.cost_value(X, U)
    P = u.site_positions(x)
    phi = lambda d: 0.5 * u.l2 * d @ d + u.l1 * np.sqrt(u.alpha + d @ d)  # noqa: E731
    approach = phi(P[1] - P[2]) + phi(P[0] - P[2] - [0, 0, HOOK_DROP])
    grip = phi(P[0] - P[3]) + phi(P[1] - P[4])
    torque = 0.5 * np.sum(u.action_weights * U * U, axis=1)
    ramp = 5.0 * ((np.arange(T) + 1) / T) ** 2 * 0.5 * (x[HINGE] + 1.2) ** 2
    ee = np.where(np.arange(T) < 25, approach, grip)
    ee[24] = 10 * approach
    np.testing.assert_allclose(l, torque + ramp + ee, rtol=1e-12)
    np.testing.assert_allclose(u.action_weights, 5e-6 / np.array([3.09, 1.08, 0.393, 0.674, 0.152, 0.098]))


@pytest.mark.parametrize("penalty", ["sqrt", "log"])
def test_one_step_cost_matches_the_vectorised_one(penalty):
    """env.step's plain-float cost path gives the vectorised cost at every step, with either penalty."""
    u = gym.make(ENV_ID, penalty=penalty).unwrapped
    rng = np.random.default_rng(6)
    x0 = u.initial_state(1)
    X, U = x0 + rng.normal(scale=0.05, size=(u.horizon, 44)), rng.normal(size=(u.horizon, 6))
    full = u.cost_value(X, U)
    one = [u._cost_terms(X[None, t:t + 1], U[None, t:t + 1], np.array([t]), False)[0, 0] for t in range(u.horizon)]
    np.testing.assert_allclose(one, full, rtol=1e-13, atol=0)


# --------------------------------------------------------------------------------------------- physics
def _hook_touches_handle(u):
    names = {"bar", "standoff_free", "standoff_hinge"}
    for i in range(u.data.ncon):
        g = {u.model.geom(u.data.contact[i].geom1).name, u.model.geom(u.data.contact[i].geom2).name}
        if g & names and g & {"hook_drop", "hook_reach"}:
            return True
    return False


def test_pulling_the_hooked_handle_opens_the_door(env):
    """The hook on the grip targets, pulled toward the arm at full torque: the door follows it, the hook
    touching the handle all the while."""
    u = env.unwrapped
    for c in (0, u.num_conditions - 1):
        u.initial_state(c)
        x = _hook_state(u, u.door_sites(0.0)[2])
        env.reset(options={"condition": c, "state": x})
        policy, touching, hinge = _push((-1.0, 0.0, 0.0)), [], []
        for _ in range(40):
            _, _, _, _, info = env.step(np.asarray(policy(u, u.state), dtype=np.float32))
            assert np.all(np.isfinite(info["state"]))
            touching.append(_hook_touches_handle(u))
            hinge.append(info["state"][HINGE])
        assert hinge[-1] < -0.3, hinge[::5]
        assert np.mean(touching) > 0.9


@pytest.mark.parametrize("case", ["face", "hinge edge", "bar from the front", "unhooked pull"])
def test_nothing_but_the_hook_behind_the_bar_opens_the_door(env, case):
    """Pushing the face or the hinge-side edge of the door, pushing the bar door-ward, or pulling with the
    hook above the bar (not behind it) never opens the door, whatever the torque. (The free edge, 1.0 m
    from the hinge, is out of the arm's reach.)"""
    u = env.unwrapped
    for c in (0, u.num_conditions - 1):
        u.initial_state(c)
        above, _, bottom = u.door_sites(0.0)
        hinge = u.model.body_pos[u.model.body("door").id]
        face_x = hinge[0] - 0.02 - HOOK_RADIUS - 0.001  # the hook's axis 1 mm from touching the door's face
        if case == "face":  # the hook at the face between the hinge and the handle, pushed into it
            tip, force = np.array([face_x, hinge[1] - 0.45, 0.8]), (1.0, 0.0, 0.0)
        elif case == "hinge edge":  # at the 5 mm gap between the door's hinge edge and the wall, pushed in
            tip, force = np.array([face_x, hinge[1] + 0.0025, 0.8]), (1.0, -0.3, 0.0)
        elif case == "bar from the front":
            tip, force = bottom + np.array([-0.05, 0.0, 0.06]), (1.0, 0.0, 0.0)
        else:  # hook above the bar in the gap's plane, pulled toward the arm: it rides over the bar
            tip, force = above + np.array([0.0, 0.0, 0.02]), (-1.0, 0.0, 0.0)
        states, _ = _episode(env, c, _hook_state(u, tip), _push(force))
        assert np.all(np.isfinite(states))
        assert states[:, HINGE].min() > -0.01, (case, c, states[:, HINGE].min())


CASES = [  # name, tip offset from handle_bottom (closed door), push direction
    ("into the door face", (0.031, 0.2, 0.0), (1.0, 0.0, 0.0)),
    ("into the bar's back (pull)", (0.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),
    ("down onto the bar", (0.0, 0.0, 0.17), (0.0, 0.0, -1.0)),
    ("into a standoff", (0.0, 0.08, 0.0), (0.0, -1.0, 0.0)),
    ("into the wall", (0.031, 0.8, 0.0), (1.0, 0.2, 0.0)),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_contacts_are_stable_under_full_torque(env, case):
    _, offset, force = case
    u = env.unwrapped
    for c in (0, u.num_conditions - 1):
        u.initial_state(c)
        x = _hook_state(u, u.door_sites(0.0)[2] + np.asarray(offset))
        policy, worst = _push(force), 0.0
        env.reset(options={"condition": c, "state": x})
        for _ in range(u.horizon):
            _, r, _, _, info = env.step(np.asarray(policy(u, u.state), dtype=np.float32))
            assert np.all(np.isfinite(info["state"])) and np.isfinite(r) and not info["unstable"]
            assert np.abs(info["state"][7:14]).max() < 20
            worst = max(worst, _worst_penetration(u))
        assert worst < 0.01, f"penetration {worst:.4f} m"
        assert -2.0 - 1e-3 < info["state"][HINGE] < 1e-3


def test_bang_bang_torques_stay_finite(env):
    u = env.unwrapped
    rng = np.random.default_rng(7)
    high = env.action_space.high
    for c in (0, "test:8"):
        env.reset(options={"condition": c})
        worst = 0.0
        for t in range(u.horizon):
            if t % 10 == 0:
                a = (rng.choice([-1.0, 1.0], size=high.shape) * high).astype(np.float32)
            _, r, _, _, info = env.step(a)
            assert np.all(np.isfinite(info["state"])) and np.isfinite(r)
            worst = max(worst, _worst_penetration(u))
        assert worst < 0.02
