"""The MuJoCo known model: transitions, mjd_transitionFD Jacobians through the GPS state map, planning."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
from mujoco_arm import ArmReachEnv

from gps_agents import ILQG
from gps_agents.known_model.mujoco_model import MujocoModel


@pytest.fixture(scope="module")
def arm():
    return ArmReachEnv()


def test_model_step_equals_env_transition(arm):
    model = MujocoModel(ArmReachEnv())
    _, info = arm.reset(options={"condition": 1})
    x = info["state"]
    for u in ([0.5, -0.2], [-1.0, 1.0], [0.1, 0.0]):
        _, _, _, _, info = arm.step(np.array(u))
        model.set_condition(1)
        np.testing.assert_allclose(model.step(x[None], np.array([u]))[0], info["state"], atol=1e-12)
        x = info["state"]


def _state_at(arm, physics):
    arm.data.qpos[:], arm.data.qvel[:] = physics[:2], physics[2:]
    return arm.state_from_data(arm.model, arm.data)


def test_jacobians_match_finite_differences_of_the_model_step(arm):
    """fx maps a change of x (through its physical coordinates [qpos, qvel]) to the change of x'."""
    model = MujocoModel(ArmReachEnv(), centered=True)
    rng = np.random.default_rng(0)
    eps = 1e-6
    for _ in range(3):
        physics, u = rng.uniform(-1, 1, 4), rng.uniform(-1, 1, 2)
        x = _state_at(arm, physics)
        fx, fu = model.derivatives(x[None], u[None])
        for i in range(4):
            h = np.zeros(4)
            h[i] = eps
            xp, xm = _state_at(arm, physics + h), _state_at(arm, physics - h)
            fd = (model.step(xp[None], u[None])[0] - model.step(xm[None], u[None])[0]) / (2 * eps)
            np.testing.assert_allclose(fx[0] @ (xp - xm) / (2 * eps), fd, rtol=1e-4, atol=1e-6)
        for j in range(2):
            du = np.zeros(2)
            du[j] = eps
            fd = (model.step(x[None], (u + du)[None])[0] - model.step(x[None], (u - du)[None])[0]) / (2 * eps)
            np.testing.assert_allclose(fu[0][:, j], fd, rtol=1e-4, atol=1e-6)


def test_state_jacobian_matches_finite_differences(arm):
    rng = np.random.default_rng(1)
    arm.data.qpos[:], arm.data.qvel[:] = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
    G = arm.state_jacobian(arm.model, arm.data)
    base = np.concatenate([arm.data.qpos, arm.data.qvel])
    for i in range(4):
        h = np.zeros(4)
        h[i] = 1e-6
        arm.data.qpos[:], arm.data.qvel[:] = (base + h)[:2], (base + h)[2:]
        xp = arm.state_from_data(arm.model, arm.data)
        arm.data.qpos[:], arm.data.qvel[:] = (base - h)[:2], (base - h)[2:]
        xm = arm.state_from_data(arm.model, arm.data)
        np.testing.assert_allclose(G[:, i], (xp - xm) / 2e-6, rtol=1e-5, atol=1e-7)


def test_ilqg_plans_through_mujoco_and_reaches_every_target():
    agent = ILQG(env=ArmReachEnv(), seed=0, max_iter=60)
    agent.learn(2 * 2 * 40)
    assert agent.model_steps > 0
    samples = agent.last_samples
    assert np.all(samples.success == 1.0), samples.success


def test_rk4_models_are_refused_with_a_clear_message():
    with pytest.raises(ValueError, match="RK4"):
        ArmReachEnv(integrator="RK4")


def test_a_diverging_mujoco_step_is_flagged_unstable(arm):
    _, info = arm.reset(options={"condition": 0})
    huge = info["state"].copy()
    huge[2:4] = 1e12  # joint velocities past MuJoCo's "huge value" check: it resets and warns
    arm.reset(options={"condition": 0, "state": huge})
    _, _, _, _, info = arm.step(np.zeros(2))
    assert info["unstable"] and np.all(np.isfinite(info["state"]))
    _, _, _, _, info = arm.step(np.zeros(2))
    assert not info["unstable"]
