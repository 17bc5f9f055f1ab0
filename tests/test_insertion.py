"""The peg-insertion envs: geometry, conditions, success rule, cost, blind observation, contact stability.

The generic protocol tests (check_env, conditions, horizon, cost derivatives, rewards, rendering,
determinism) run on these envs through ``tests/test_envs.py``; this file checks what is specific to them.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from env_helpers import all_conditions as _conditions
from env_helpers import rest_episode as _rest_episode

from envs.costs import ee_point_cost, point_penalty

IDS = ["gps/Insertion2D-v0", "gps/Insertion3D-v0"]
UP = np.array([0.0, 0.0, 1.0])
DIMS = {"gps/Insertion2D-v0": (3, 18), "gps/Insertion3D-v0": (7, 26)}


@pytest.fixture(scope="module", params=IDS)
def env_id(request):
    return request.param


@pytest.fixture(scope="module")
def env(env_id):
    e = gym.make(env_id)
    yield e
    e.close()




def _surface_z(u):
    return u.hole_floor[2] + 0.1  # the table top / surface: 10 cm above the hole floor




# --------------------------------------------------------------------------------------------- model
def test_dimensions_timing_and_bounds(env_id, env):
    u = env.unwrapped
    nv, dX = DIMS[env_id]
    assert u.model.nv == nv and u.state_space.shape == (dX,) and env.observation_space.shape == (dX,)
    assert env.action_space.shape == (nv,) and np.all(env.action_space.high > 0)
    np.testing.assert_array_equal(env.action_space.low, -env.action_space.high)
    assert u.horizon == 100 and u.frame_skip == 5 and u.model.opt.timestep == 0.01 and u.dt == pytest.approx(0.05)
    assert u.model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    np.testing.assert_array_equal(u.model.opt.gravity, 0.0)
    assert np.all(u.model.dof_damping > 0) and np.all(u.model.dof_armature > 0)
    assert u.peg_length > 0.1  # longer than the hole is deep


def test_blind_observation_has_no_end_effector_entries(env_id):
    blind = gym.make(env_id, observation="blind")
    nv = DIMS[env_id][0]
    assert blind.observation_space.shape == (2 * nv,)
    rng = np.random.default_rng(0)
    for c in (0, "test:1"):
        obs, info = blind.reset(options={"condition": c})
        np.testing.assert_array_equal(obs, info["state"][:2 * nv])
        for _ in range(3):
            obs, _, _, _, info = blind.step(blind.action_space.sample() * rng.uniform())
            np.testing.assert_array_equal(obs, info["state"][:2 * nv])
    # the blind observation of x_0 is the same in every condition (only the arm base moves)
    u = blind.unwrapped
    first = u._observation(u.initial_state(0))
    for c in _conditions(u):
        np.testing.assert_array_equal(u._observation(u.initial_state(c)), first)
    with pytest.raises(ValueError, match="observation"):
        gym.make(env_id, observation="pixels")


def test_conditions_move_the_base_and_not_the_hole(env_id, env):
    u = env.unwrapped
    static = [g for g in range(u.model.ngeom) if u.model.geom_bodyid[g] == 0]
    x0s, bases, world = [], [], None
    for c in _conditions(u):
        x0 = u.initial_state(c)
        x0s.append(x0)
        bases.append(u.model.body_pos[u.base_body_id].copy())
        data = mujoco.MjData(u.model)
        mujoco.mj_forward(u.model, data)
        geoms = np.concatenate([data.geom_xpos[static].ravel(), data.geom_xmat[static].ravel()])
        world = geoms if world is None else world
        np.testing.assert_array_equal(geoms, world)  # surface, walls and floor never move
        np.testing.assert_array_equal(u.targets, [u.hole_floor, u.hole_floor + u.peg_length * UP])
    x0s, bases = np.array(x0s), np.array(bases)
    nv = u.model.nv
    np.testing.assert_array_equal(x0s[:, :2 * nv], np.broadcast_to(x0s[0, :2 * nv], x0s[:, :2 * nv].shape))
    assert np.all(x0s[:, 2 * nv + 6:] == 0)  # at rest
    # the EE points move with the base, rigidly: same displacement as the base
    pts = x0s[:, 2 * nv:2 * nv + 6].reshape(-1, 2, 3)
    np.testing.assert_allclose(pts - pts[:1], np.broadcast_to((bases - bases[:1])[:, None], pts.shape), atol=1e-12)
    d = np.linalg.norm(bases[:, None] - bases[None], axis=-1)
    assert d[~np.eye(len(d), dtype=bool)].min() > 0.04, "two conditions share a base position"
    np.testing.assert_allclose(np.abs(bases[:4] - u.base_position).max(1), 0.1)  # training: the ±0.1 m corners


def test_start_is_above_the_surface_and_not_a_success(env_id, env):
    u = env.unwrapped
    for c in _conditions(u):
        x0 = u.initial_state(c)
        tip, base = u.site_positions(x0)
        assert tip[2] > _surface_z(u) + 0.05 and base[2] > tip[2]
        axis = (base - tip) / np.linalg.norm(base - tip)
        assert np.degrees(np.arccos(axis[2])) > 10, "the peg starts aligned with the hole"
        assert not u.tip_in_hole(x0)
    for c in range(u.num_conditions):  # doing nothing fails
        info = _rest_episode(env, c, u.initial_state(c))
        assert info["is_success"] is False


# --------------------------------------------------------------------------------------------- success
def test_success_rule(env_id, env):
    u = env.unwrapped
    for c in (0, u.num_conditions - 1, "test:0"):
        u.initial_state(c)
        for depth, expected in ((0.0, True), (0.03, True), (0.055, True), (0.065, False), (0.15, False)):
            x = u.state_at(u.inserted_qpos(depth))
            np.testing.assert_allclose(u.site_positions(x)[0], u.hole_floor + depth * UP, atol=1e-8)
            assert bool(u.tip_in_hole(x)) is expected, (c, depth)
        # and through the env, at rest for a whole episode: inserted → success, resting just above → not
        assert _rest_episode(env, c, u.state_at(u.inserted_qpos(0.02)))["is_success"] is True
        assert _rest_episode(env, c, u.state_at(u.inserted_qpos(0.07)))["is_success"] is False
    # the rule on hand-made tip positions: inside the opening and ≤ 6 cm above the floor
    x = u.initial_state(0)
    half = u.hole_half_widths[0]
    for offset, expected in (([0, 0, 0.059], True), ([0.9 * half, 0, 0.01], True), ([1.1 * half, 0, 0.01], False),
                             ([0, 0, 0.061], False), ([0, 0, -0.05], False)):
        x = x.copy()
        x[u.point_index:u.point_index + 3] = u.hole_floor + offset
        assert bool(u.tip_in_hole(x)) is expected, offset


# --------------------------------------------------------------------------------------------- cost
def test_cost_is_smallest_at_full_insertion(env_id, env):
    u = env.unwrapped
    T = u.horizon
    u.initial_state(1)
    depths = np.array([0.2, 0.1, 0.06, 0.03, 0.01, 0.003, 0.0])
    X = np.array([u.state_at(u.inserted_qpos(d)) for d in depths])
    U = np.zeros((len(X), u.action_space.shape[0]))
    for t in (0, T - 1):
        l = u.cost_value(np.repeat(X[:, None], T, 1), np.repeat(U[:, None], T, 1))[:, t]
        assert np.all(np.diff(l) < 0), f"cost does not fall along the insertion at t={t}: {l}"
    full = X[-1]
    terms = u.cost(np.repeat(full[None], T, 0), np.zeros((T, U.shape[1])))
    near = u.cost(np.repeat(X[-2][None], T, 0), np.zeros((T, U.shape[1])))  # the tip 3 mm above the floor
    assert np.abs(near.lx[T - 1]).max() > 1.0
    np.testing.assert_allclose(terms.lx, 0.0, atol=1e-4)  # a stationary point (up to the IK's 1e-10 m) ...
    block = terms.lxx[T - 1][u.point_index:u.point_index + 6, u.point_index:u.point_index + 6]
    assert np.all(np.linalg.eigvalsh(block) > 0)  # ... and a minimum of the EE cost
    rng = np.random.default_rng(4)
    moved = np.repeat(full[None], 200, 0)
    moved[:, u.point_index:u.point_index + 6] += rng.normal(scale=0.01, size=(200, 6))
    l_moved = u.cost_value(moved[:, None].repeat(T, 1), np.zeros((200, T, U.shape[1])))
    assert np.all(l_moved > terms.l[None]), "a perturbed EE point costs less than full insertion"
    assert terms.l[T - 1] == pytest.approx(10 * terms.l[0])  # final-step multiplier, zero torque


@pytest.mark.parametrize("penalty", ["log", "sqrt"])
def test_point_penalty_exact_derivatives_near_the_target(penalty):
    """The log term's Hessian is the exact one (the original code's approximation would fail here)."""
    rng = np.random.default_rng(5)
    targets = rng.normal(size=(2, 3))
    w = np.array([[2.0, 2.0, 1.0], [1.0, 1.0, 1.0]])
    for scale in (1e-3, 3e-3, 1e-1):
        P = targets + scale * rng.normal(size=(4, 2, 3))
        _, g, H = point_penalty(P, targets, 0.1, 10.0, 1e-5, w, penalty)
        h = 1e-7 * scale
        for k in range(2):
            for i in range(3):
                E = np.zeros((2, 3))
                E[k, i] = h
                fd_g = (point_penalty(P + E, targets, 0.1, 10.0, 1e-5, w, penalty, False)
                        - point_penalty(P - E, targets, 0.1, 10.0, 1e-5, w, penalty, False)) / (2 * h)
                np.testing.assert_allclose(g[:, k, i], fd_g, rtol=1e-5, atol=1e-9)
                fd_H = (point_penalty(P + E, targets, 0.1, 10.0, 1e-5, w, penalty)[1]
                        - point_penalty(P - E, targets, 0.1, 10.0, 1e-5, w, penalty)[1]) / (2 * h)
                np.testing.assert_allclose(H[:, k, :, i], fd_H[:, k], rtol=1e-5, atol=1e-6 * np.abs(H).max())
    if penalty == "sqrt":  # the convex variant's exact Hessian is positive definite everywhere
        P = targets + rng.normal(scale=0.01, size=(50, 2, 3))
        assert np.all(np.linalg.eigvalsh(point_penalty(P, targets, 0.1, 10.0, 1e-5, w, "sqrt")[2]) > 0)
    with pytest.raises(ValueError, match="penalty"):
        point_penalty(targets, targets, 0.1, 10.0, 1e-5, penalty="huber")


def test_ee_point_cost_layout():
    """The cost acts on the EE entries of the state only, with time weights and a torque term."""
    rng = np.random.default_rng(6)
    X, U = rng.normal(size=(2, 3, 12)), rng.normal(size=(2, 3, 2))
    targets, wt, wu = rng.normal(size=(2, 3)), np.array([1.0, 1.0, 10.0]), np.array([0.1, 0.2])
    c = ee_point_cost(X, U, 4, targets, wt, wu, 0.1, 10.0, 1e-5)
    pen = point_penalty(X[..., 4:10].reshape(2, 3, 2, 3), targets, 0.1, 10.0, 1e-5, derivatives=False)
    np.testing.assert_allclose(c.l, wt * pen + 0.5 * (wu * U * U).sum(-1))
    assert not np.any(c.lx[..., :4]) and not np.any(c.lx[..., 10:])
    assert not np.any(c.lxx[..., :4, :]) and not np.any(c.lxx[..., 10:, :])
    assert not np.any(c.lxx[..., 4:7, 7:10])  # no coupling between the two points
    np.testing.assert_allclose(c.lu, wu * U)


def test_ee_point_cost_with_a_target_per_step_is_each_steps_cost():
    """Targets (K, k, 3) give step t the cost of its own targets, derivatives too (and the one-step path)."""
    rng = np.random.default_rng(7)
    X, U = rng.normal(size=(2, 3, 12)), rng.normal(size=(2, 3, 2))
    targets, wt, wu = rng.normal(size=(3, 2, 3)), np.array([1.0, 1.0, 10.0]), np.array([0.1, 0.2])
    moving = ee_point_cost(X, U, 4, targets, wt, wu, 0.1, 10.0, 1e-5)
    for t in range(3):
        fixed = ee_point_cost(X[:, t:t + 1], U[:, t:t + 1], 4, targets[t], wt[t:t + 1], wu, 0.1, 10.0, 1e-5)
        for a, b in zip(moving, fixed, strict=True):
            np.testing.assert_array_equal(a[:, t:t + 1], b)
        one = ee_point_cost(X[:1, t:t + 1], U[:1, t:t + 1], 4, targets[t:t + 1], wt[t:t + 1], wu, 0.1, 10.0, 1e-5,
                            derivatives=False)
        np.testing.assert_allclose(one, moving.l[:1, t:t + 1], rtol=1e-13)
    for wrong in (targets[:2], targets[..., :2], targets[None]):  # 2 steps for 3, points in 2-D, a 4-D array
        with pytest.raises(ValueError, match="targets must have shape"):
            ee_point_cost(X, U, 4, wrong, wt, wu, 0.1, 10.0, 1e-5)


# --------------------------------------------------------------------------------------------- contacts
def _box_signed_distance(model, data, point):
    """Signed distance from a point to the nearest collidable static box (negative inside)."""
    best = np.inf
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != 0 or model.geom_contype[g] == 0 or model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            continue
        local = data.geom_xmat[g].reshape(3, 3).T @ (point - data.geom_xpos[g])
        q = np.abs(local) - model.geom_size[g]
        best = min(best, np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0))
    return best


def _push(env, condition, tip, force):
    """Start upright with the tip at ``tip`` and push both peg sites along ``force`` with saturated torques
    (J^T F scaled to the torque bounds) for a whole episode. Returns the worst penetrations seen."""
    u = env.unwrapped
    m = u.model
    u.initial_state(condition)
    x = u.state_at(u.upright_qpos(tip))
    np.testing.assert_allclose(u.site_positions(x)[0], tip, atol=1e-6)
    env.reset(options={"condition": condition, "state": x})
    limit = env.action_space.high.astype(np.float64)
    worst_contact, worst_site, below_outside = 0.0, np.inf, np.inf
    data = mujoco.MjData(m)
    for _ in range(u.horizon):
        data.qpos[:] = u.state[:m.nv]
        _, jacs = u._site_kinematics(m, data)
        tau = jacs.sum(0).T @ np.asarray(force, dtype=np.float64)
        tau = tau * np.min(limit / np.maximum(np.abs(tau), 1e-12))
        _, _, _, _, info = env.step(tau.astype(np.float32))
        x = info["state"]
        assert np.all(np.isfinite(x)) and np.abs(x[m.nv:2 * m.nv]).max() < 50
        d = u.data
        worst_contact = min([worst_contact] + [d.contact[i].dist for i in range(d.ncon)])
        for p in u.site_positions(x):
            worst_site = min(worst_site, _box_signed_distance(m, d, p))
            if np.any(np.abs(p[:2] - u.hole_floor[:2]) > u.mouth_half_widths + 0.005):  # outside the mouth
                below_outside = min(below_outside, p[2] - _surface_z(u))
    return -worst_contact, -worst_site, -below_outside


CASES = [  # name, tip offset from the hole floor (x, y, z), push direction
    ("down onto the surface", (0.08, 0.0, 0.11), (0.0, 0.0, -1.0)),
    ("down and sideways onto the surface", (-0.06, 0.0, 0.12), (0.3, 0.0, -1.0)),
    ("onto the rim", (0.02, 0.0, 0.105), (0.0, 0.0, -1.0)),
    ("into the +x wall", (0.0, 0.0, 0.05), (1.0, 0.0, -0.3)),
    ("into the -x wall", (0.0, 0.0, 0.05), (-1.0, 0.0, -0.3)),
    ("into the y walls", (0.0, 0.0, 0.05), (0.5, 1.0, -0.3)),
    ("into the floor", (0.0, 0.0, 0.02), (0.0, 0.0, -1.0)),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_peg_contacts_are_stable_under_full_torque(env_id, env, case):
    _, offset, force = case
    u = env.unwrapped
    for condition in (0, u.num_conditions - 1):
        u.initial_state(condition)
        contact, site, below = _push(env, condition, u.hole_floor + offset, force)
        assert contact < 0.008, f"contact penetration {contact:.4f} m"
        assert site < 0.008, f"a peg end went {site:.4f} m into a wall"  # tunnelling would be ≥ the peg radius
        assert below < 0.008, f"the peg went {below:.4f} m below the surface outside the hole"


def test_bang_bang_torques_stay_finite(env_id, env):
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
            worst = min([worst] + [u.data.contact[i].dist for i in range(u.data.ncon)])
        assert -worst < 0.02
