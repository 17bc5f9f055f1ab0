"""The power-plug env (``gps/Plug-v0``): model and outlet geometry, conditions, success rule, cost, blind
observation, and the stability of the tight plug–outlet contacts under full torque.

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
from env_helpers import rest_episode as _rest_episode

import envs  # noqa: F401  (registers gps/*)
from envs.plug.model import HOLE_DEPTH, PIN_LENGTH, PIN_RADIUS, PIN_SPACING, WALL_X

ENV_ID = "gps/Plug-v0"


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID)
    yield e
    e.close()






def _tips_rel(u, x):
    """Pin tips relative to their hole mouths, (2, 3): depth along x, then the lateral (y, z) offsets."""
    return u.site_positions(x)[:2] - u.hole_mouths


# --------------------------------------------------------------------------------------------- model
def test_dimensions_timing_and_outlet_geometry(env):
    u = env.unwrapped
    m = u.model
    assert m.nv == 7 and m.nu == 7 and u.state_space.shape == (32,) and env.observation_space.shape == (32,)
    np.testing.assert_array_equal(env.action_space.low, -env.action_space.high)
    assert u.horizon == 100 and u.frame_skip == 5 and m.opt.timestep == 0.01 and u.dt == pytest.approx(0.05)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    np.testing.assert_array_equal(m.opt.gravity, 0.0)
    assert np.all(m.dof_damping > 0) and np.all(m.dof_armature > 0)
    # the holes: 2 (r + c) across, between the face boxes, 19 mm apart
    assert u.clearance == pytest.approx(0.00025) and u.hole_half_width == pytest.approx(PIN_RADIUS + 0.00025)
    g = {name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name) for name in
         ("face_top", "face_bottom", "face_left", "face_divider", "pin_left")}
    pos, size = m.geom_pos, m.geom_size
    half = u.hole_half_width
    assert pos[g["face_top"]][2] - size[g["face_top"]][2] == pytest.approx(u.hole_mouths[0, 2] + half)
    assert pos[g["face_bottom"]][2] + size[g["face_bottom"]][2] == pytest.approx(u.hole_mouths[0, 2] - half)
    assert size[g["face_divider"]][1] == pytest.approx(PIN_SPACING / 2 - half)
    assert pos[g["face_left"]][1] - size[g["face_left"]][1] == pytest.approx(PIN_SPACING / 2 + half)
    assert 2 * size[g["face_top"]][0] == pytest.approx(HOLE_DEPTH) and HOLE_DEPTH > PIN_LENGTH
    assert size[g["pin_left"]][0] == PIN_RADIUS
    assert m.geom_solimp[g["pin_left"]][2] == pytest.approx(0.001)  # the 1 mm impedance ramp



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
    u = blind.unwrapped
    first = u._observation(u.initial_state(0))
    for c in _conditions(u):
        np.testing.assert_array_equal(u._observation(u.initial_state(c)), first)
    with pytest.raises(ValueError, match="observation"):
        gym.make(ENV_ID, observation="pixels")


def test_conditions_move_the_base_parallel_to_the_wall(env):
    u = env.unwrapped
    static = [g for g in range(u.model.ngeom) if u.model.geom_bodyid[g] == 0]
    x0s, bases, world = [], [], None
    for c in _conditions(u):
        x0s.append(u.initial_state(c))
        bases.append(u.model.body_pos[u.base_body_id].copy())
        data = mujoco.MjData(u.model)
        mujoco.mj_forward(u.model, data)
        geoms = data.geom_xpos[static].ravel()
        world = geoms if world is None else world
        np.testing.assert_array_equal(geoms, world)  # the wall and the outlet never move
    x0s, bases = np.array(x0s), np.array(bases)
    np.testing.assert_array_equal(x0s[:, :14], np.broadcast_to(x0s[0, :14], x0s[:, :14].shape))
    assert np.all(x0s[:, 23:] == 0)
    pts = x0s[:, 14:23].reshape(-1, 3, 3)
    np.testing.assert_allclose(pts - pts[:1], np.broadcast_to((bases - bases[:1])[:, None], pts.shape), atol=1e-12)
    np.testing.assert_array_equal(bases[:, 0], u.base_position[0])  # parallel to the wall
    np.testing.assert_allclose(np.abs(bases[:4, 1:] - u.base_position[1:]), 0.05)
    d = np.linalg.norm(bases[:, None] - bases[None], axis=-1)
    assert d[~np.eye(len(d), dtype=bool)].min() > 0.02


def test_start_is_in_front_of_the_wall_misaligned_and_doing_nothing_fails(env):
    u = env.unwrapped
    for c in _conditions(u):
        x0 = u.initial_state(c)
        rel = _tips_rel(u, x0)
        assert np.all(rel[:, 0] < -0.07)  # 7–8 cm in front of the wall
        face = u.site_positions(x0)[2]
        axis = (u.site_positions(x0)[:2].mean(0) - face) / np.linalg.norm(u.site_positions(x0)[:2].mean(0) - face)
        assert np.arccos(axis[0]) > 0.15, "the pins start aligned with the holes"
        assert not u.inserted(x0)
    for c in range(u.num_conditions):
        info = _rest_episode(env, c, u.initial_state(c))
        assert info["is_success"] is False


# --------------------------------------------------------------------------------------------- success
def test_success_rule(env):
    u = env.unwrapped
    for c in (0, u.num_conditions - 1, "test:0"):
        u.initial_state(c)
        for depth, expected in ((PIN_LENGTH, True), (0.0155, True), (0.0145, False), (0.005, False), (-0.01, False)):
            x = u.state_at(u.plug_qpos(depth))
            np.testing.assert_allclose(_tips_rel(u, x)[:, 0], depth, atol=1e-9)
            np.testing.assert_allclose(_tips_rel(u, x)[:, 1:], 0.0, atol=1e-9)
            assert bool(u.inserted(x)) is expected, (c, depth)
        # through the env, at rest for a whole episode: inserted → success, in front of the outlet → not
        assert _rest_episode(env, c, u.state_at(u.plug_qpos(0.017)))["is_success"] is True
        assert _rest_episode(env, c, u.state_at(u.plug_qpos(-0.002)))["is_success"] is False
    # the rule on hand-made tip positions: each tip inside its hole, deep enough, not beyond the hole floor
    x = u.initial_state(0)
    half = u.hole_half_width
    for shift, expected in (((0.016, 0.0, 0.0), True), ((0.016, 0.9 * half, -0.9 * half), True),
                            ((0.016, 1.1 * half, 0.0), False), ((0.016, 0.0, -1.1 * half), False),
                            ((0.014, 0.0, 0.0), False), ((0.03, 0.0, 0.0), False)):
        y = x.copy()
        y[14:20] = (u.hole_mouths + shift).ravel()
        assert bool(u.inserted(y)) is expected, shift
        y[17:20] = u.hole_mouths[1] + [0.0, 0.0, 0.0]  # only the left pin in: never a success
        assert not u.inserted(y)


# --------------------------------------------------------------------------------------------- cost
def test_cost_is_smallest_at_full_insertion(env):
    u = env.unwrapped
    T, nu, A = u.horizon, u.action_space.shape[0], u.approach_steps
    assert A == 40 and u.standoff == 0.005
    u.initial_state(1)
    depths = np.array([-0.06, -0.02, -0.005, 0.0, 0.005, 0.01, 0.015, 0.018, PIN_LENGTH])
    X = np.array([u.state_at(u.plug_qpos(d)) for d in depths])
    l = u.cost_value(np.repeat(X[:, None], T, 1), np.zeros((len(X), T, nu)))
    for t in (A, 70, T - 1):  # after the approach: the cost falls all along the insertion
        assert np.all(np.diff(l[:, t]) < 0), f"cost does not fall along the insertion at t={t}: {l[:, t]}"
    for t in (0, A - 1):  # during the approach: the waypoint, 5 mm in front of the wall, is best
        assert np.argmin(l[:, t]) == 2 and np.all(np.diff(l[:3, t]) < 0) and np.all(np.diff(l[2:, t]) > 0)
    full = X[-1]
    terms = u.cost(np.repeat(full[None], T, 0), np.zeros((T, nu)))
    np.testing.assert_allclose(terms.lx[A:], 0.0, atol=1e-4)
    assert np.all(np.linalg.eigvalsh(terms.lxx[T - 1][14:23, 14:23]) > 0)
    rng = np.random.default_rng(4)
    moved = np.repeat(full[None], 200, 0)
    moved[:, 14:23] += rng.normal(scale=0.002, size=(200, 9))
    l_moved = u.cost_value(moved[:, None].repeat(T, 1), np.zeros((200, T, nu)))
    assert np.all(l_moved[:, A:] > terms.l[None, A:])
    assert terms.l[T - 1] == pytest.approx(10 * terms.l[A])  # final-step multiplier, zero torque
    waypoint = u.cost(np.repeat(X[2][None], T, 0), np.zeros((T, nu)))
    np.testing.assert_allclose(waypoint.lx[:A], 0.0, atol=1e-4)
    # a laterally misaligned plug (the tips on the face beside the holes) costs more than one just inserted
    beside = u.state_at(u.plug_qpos(0.0, (0.004, 0.0)))
    assert u.cost_value(beside[None, None].repeat(T, 1), np.zeros((1, T, nu)))[0, T - 1] > l[4, T - 1]
    # each step gets its own targets for any time indices (what a planner's sub-horizon asks for)
    t = np.array([A + 3, 1, A - 1, T - 1])
    Xr, Ur = rng.normal(scale=0.01, size=(2, 4, 32)) + full, rng.normal(size=(2, 4, nu))
    split = u._cost_terms(Xr, Ur, t, True)
    for j in range(len(t)):
        one = u._cost_terms(Xr[:, j:j + 1], Ur[:, j:j + 1], t[j:j + 1], True)
        for a, b in zip(split, one, strict=True):
            np.testing.assert_array_equal(a[:, j], b[:, 0])
    np.testing.assert_array_equal(u._cost_terms(Xr, Ur, t, False), split.l)


@pytest.mark.parametrize("penalty,insertion_steps", [("log", 0), ("sqrt", 0), ("log", 20)])
def test_one_step_cost_matches_the_vectorised_one(penalty, insertion_steps):
    """env.step's plain-float cost path gives the vectorised cost at every step (every phase), either penalty."""
    u = gym.make(ENV_ID, penalty=penalty, face_weight=0.5, insertion_steps=insertion_steps).unwrapped
    rng = np.random.default_rng(6)
    x0 = u.initial_state(1)
    X, U = x0 + rng.normal(scale=0.02, size=(u.horizon, 32)), rng.normal(size=(u.horizon, 7))
    full = u.cost_value(X, U)
    one = [u._cost_terms(X[None, t:t + 1], U[None, t:t + 1], np.array([t]), False)[0, 0] for t in range(u.horizon)]
    np.testing.assert_allclose(one, full, rtol=1e-13, atol=0)
    np.testing.assert_allclose(u.cost(X, U).l, full, rtol=1e-13, atol=0)  # and the path with derivatives


def test_insertion_ramp_moves_the_targets_in_equal_steps_from_the_waypoint_to_full_insertion(env):
    u = env.unwrapped
    A = u.approach_steps
    ramped = gym.make(ENV_ID, insertion_steps=20).unwrapped
    assert u.insertion_steps == 0
    path = ramped._targets_t - ramped.approach_targets  # (T, 3 points, 3)
    travel = u.targets - u.approach_targets
    np.testing.assert_array_equal(path[:A], 0.0)  # the approach is unchanged
    for j in range(20):  # then 1/20, 2/20, ..., 1 of the way, along the insertion axis only
        np.testing.assert_allclose(path[A + j], (j + 1) / 20 * travel, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(ramped._targets_t[A + 19:], np.broadcast_to(u.targets, (u.horizon - A - 19, 3, 3)))
    np.testing.assert_array_equal(travel[:, 1:], 0.0)
    # without the ramp the targets jump to full insertion at the end of the approach
    np.testing.assert_array_equal(u._targets_t[A:], np.broadcast_to(u.targets, (u.horizon - A, 3, 3)))
    # the cost along the ramp is smallest where the target is: the waypoint before, 7 mm deep half-way, full insertion
    # at the end (without the ramp the 19 mm candidate would win from t = A on)
    depths = np.array([-0.005, 0.0, 0.0070, 0.012, PIN_LENGTH])
    ramped.initial_state(1)
    X = np.array([ramped.state_at(ramped.plug_qpos(d)) for d in depths])
    l = ramped.cost_value(np.repeat(X[:, None], u.horizon, 1), np.zeros((len(X), u.horizon, 7)))
    assert np.argmin(l[:, A - 1]) == 0 and np.argmin(l[:, A + 9]) == 2 and np.argmin(l[:, A + 19]) == 4
    assert np.argmin(l[:, A + 14]) == 3  # 15/20 of the way: 13 mm deep, nearest the 12 mm candidate
    for bad in (-1, 2.5):
        with pytest.raises(ValueError, match="insertion_steps"):
            gym.make(ENV_ID, insertion_steps=bad)


# --------------------------------------------------------------------------------------------- contacts
def _push(env, condition, depth, lateral, force):
    """Start square to the wall with the tips ``depth`` deep (negative: in front) at ``lateral`` from the
    holes' axes and push along ``force`` (or twist) with saturated torques for a whole episode. Returns the
    worst contact penetration, the largest lateral offset of a tip from its hole's axis and the deepest tip."""
    u = env.unwrapped
    m = u.model
    u.initial_state(condition)
    x = u.state_at(u.plug_qpos(depth, lateral))
    np.testing.assert_allclose(_tips_rel(u, x)[:, 0], depth, atol=1e-9)
    env.reset(options={"condition": condition, "state": x})
    limit = env.action_space.high.astype(np.float64)
    data = mujoco.MjData(m)
    pen, lateral_max, deepest = 0.0, 0.0, -np.inf
    for _ in range(u.horizon):
        data.qpos[:] = u.state[:m.nv]
        _, jacs = u._site_kinematics(m, data)
        if force == "twist":  # opposite vertical forces on the two tips: a torque about the insertion axis
            tau = (jacs[0] - jacs[1]).T @ np.array([0.0, 0.0, 1.0])
        else:
            tau = jacs.sum(0).T @ np.asarray(force, dtype=np.float64)
        tau = tau * np.min(limit / np.maximum(np.abs(tau), 1e-12))
        _, r, _, _, info = env.step(tau.astype(np.float32))
        xs = info["state"]
        assert np.all(np.isfinite(xs)) and np.isfinite(r) and not info["unstable"]
        assert np.abs(xs[7:14]).max() < 10
        pen = max(pen, -min([0.0] + [u.data.contact[i].dist for i in range(u.data.ncon)]))
        rel = _tips_rel(u, xs)
        lateral_max = max(lateral_max, np.abs(rel[:, 1:]).max())
        deepest = max(deepest, rel[:, 0].max())
    return pen, lateral_max, deepest, _tips_rel(u, u.state)


SIDE_CASES = [("+y", (0.2, 1.0, 0.0)), ("-y", (0.2, -1.0, 0.0)), ("+z", (0.2, 0.0, 1.0)), ("-z", (0.2, 0.0, -1.0)),
              ("twist", "twist")]


@pytest.mark.parametrize("case", SIDE_CASES, ids=[c[0] for c in SIDE_CASES])
def test_inserted_pins_pushed_sideways_stay_in_their_holes(env, case):
    """Inserted 12 mm and pushed sideways (or twisted) at full torque: the pins press into the hole walls
    by about a millimetre at most and no pin leaves its hole (tunnelling would move it by ≥ 2 mm)."""
    u = env.unwrapped
    for c in (0, u.num_conditions - 1):
        pen, lateral, _, final = _push(env, c, 0.012, (0.0, 0.0), case[1])
        assert pen < 0.0012, f"penetration {pen * 1000:.2f} mm"
        assert lateral < u.clearance + 0.0012, f"a tip moved {lateral * 1000:.2f} mm off its hole's axis"
        assert np.all(final[:, 0] > 0.01)


FACE_CASES = [  # name, depth, lateral offset, push
    ("beside the holes", -0.002, (0.012, 0.0), (1.0, 0.0, 0.0)),
    ("on the divider", -0.002, (PIN_SPACING / 2, 0.0), (1.0, 0.0, 0.0)),
    ("on the rim", -0.001, (PIN_RADIUS + 0.0015, 0.0), (1.0, 0.0, 0.0)),
    ("on the rim, from above", -0.001, (0.0, PIN_RADIUS + 0.0015), (1.0, 0.0, -0.3)),
]


@pytest.mark.parametrize("case", FACE_CASES, ids=[c[0] for c in FACE_CASES])
def test_misaligned_pins_cannot_be_forced_in(env, case):
    """Pins pushed at full torque onto the face, the divider between the holes or a hole's rim stay outside:
    at most about 2 mm of penetration (the pins' radius; the face is 25 mm thick), no pin goes in."""
    _, depth, lateral, force = case
    u = env.unwrapped
    for c in (0, u.num_conditions - 1):
        pen, _, deepest, _ = _push(env, c, depth, lateral, force)
        assert pen < 0.0025, f"penetration {pen * 1000:.2f} mm"
        assert deepest < 0.0025, f"a pin went {deepest * 1000:.1f} mm into the wall"


def test_aligned_plug_pushed_home_stops_at_the_housing(env):
    u = env.unwrapped
    for c in (0, u.num_conditions - 1):
        pen, lateral, deepest, final = _push(env, c, 0.002, (0.0, 0.0), (1.0, 0.0, 0.0))
        assert np.all(final[:, 0] > PIN_LENGTH - 0.001) and deepest < PIN_LENGTH + 0.0025  # home, not through
        assert pen < 0.0025 and lateral < u.clearance + 0.0012
        x = u.state
        assert u.inserted(x) and u.site_positions(x)[2, 0] < WALL_X + 0.0025


# --------------------------------------------------------------------------------------------- chamfer
@pytest.fixture(scope="module")
def chamfered():
    e = gym.make(ENV_ID, chamfer=0.001)
    yield e
    e.close()


def _ray_depth(u, y, z):
    """How deep past the wall face a ray along +x at (y, z) first meets the outlet [m]."""
    data = mujoco.MjData(u.model)
    mujoco.mj_forward(u.model, data)
    geom = np.array([-1], dtype=np.int32)
    start = WALL_X - 0.01
    dist = mujoco.mj_ray(u.model, data, np.array([start, y, z]), np.array([1.0, 0.0, 0.0]), None, 1, -1, geom)
    return start + dist - WALL_X


@pytest.mark.parametrize("direction", [(0, 1), (0, -1), (1, 0), (-1, 0)], ids=["+z", "-z", "+y", "-y"])
def test_chamfer_bevels_each_hole_mouth_at_45_degrees(env, chamfered, direction):
    """Off a hole's axis by half + e (0 < e < c), the outlet starts c − e deep: a 45° bevel from the mouth, c wider
    than the hole, to the hole's side at c deep; beyond the bevel the face is at the wall, inside the hole a ray
    passes to the back wall. Without the chamfer the face is square at the hole's side."""
    u, c = chamfered.unwrapped, chamfered.unwrapped.chamfer
    half = u.hole_half_width
    for mouth in u.hole_mouths:
        def depth(env_, off, mouth=mouth):
            return _ray_depth(env_.unwrapped, mouth[1] + direction[0] * off, mouth[2] + direction[1] * off)
        for e in np.linspace(0.1, 0.9, 5) * c:
            assert depth(chamfered, half + e) == pytest.approx(c - e, abs=1e-9)
            assert depth(env, half + e) == pytest.approx(0.0, abs=1e-9)
        assert depth(chamfered, half + 1.2 * c) == pytest.approx(0.0, abs=1e-9)
        assert depth(chamfered, half - 1e-4) > HOLE_DEPTH and depth(env, half - 1e-4) > HOLE_DEPTH


def test_chamfer_is_off_by_default_and_bounded(env):
    m = env.unwrapped.model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(m.ngeom)]
    assert not any(n and n.startswith(("chamfer", "mouth")) for n in names)
    with pytest.raises(ValueError, match="chamfer"):
        gym.make(ENV_ID, chamfer=-0.001)
    with pytest.raises(ValueError, match="chamfer"):
        gym.make(ENV_ID, chamfer=0.006)
    with pytest.raises(ValueError, match="divider"):  # wide holes leave a thin divider
        gym.make(ENV_ID, clearance=0.003, chamfer=0.005)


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
            worst = min([worst] + [u.data.contact[i].dist for i in range(u.data.ncon)])
        assert -worst < 0.01
