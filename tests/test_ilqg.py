"""ILQG on the classic systems: swing-ups, limits respected in the plan, convergence, MPC, DDP/iLQG."""

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers gps/*)
from gps_agents import ILQG
from gps_agents.known_model.ilqr import ILQROptions, ilqr
from gps_agents.known_model.model import AnalyticModel


def wrapped_angle(phi):
    return (phi + np.pi) % (2 * np.pi) - np.pi


def iterations_to(history, rel=1e-3):
    h = np.asarray(history)
    return int(np.argmax(h <= h[-1] * (1 + rel)))


def test_torque_limited_pendulum_pumps_up_and_holds_upright():
    env = gym.make("gps/Pendulum-v0")
    limit = env.unwrapped.max_torque
    assert limit < env.unwrapped.mass * env.unwrapped.gravity * env.unwrapped.length  # cannot lift directly
    agent = ILQG(env=env, seed=0)
    agent.learn(2 * 4 * 100)  # two iterations: execute the initial plan, plan, execute the plan
    samples = agent.last_samples
    X, U = samples.X[0, 0], samples.U[0, 0]  # condition 0: hanging at rest, as executed on the env
    assert np.allclose(X[0], [np.pi, 0.0])
    assert abs(wrapped_angle(X[-1, 0])) < 0.05 and abs(X[-1, 1]) < 0.1
    assert np.all(np.abs(agent.U_nominal) <= limit + 1e-12)  # the plan itself respects the limit
    assert np.isclose(np.abs(U).max(), limit)  # ... and needs all of it
    assert np.count_nonzero(np.diff(np.sign(X[:, 1])) != 0) >= 2  # it swings back and forth (pumps)
    assert np.all(samples.success == 1.0)


def test_unlimited_pendulum_converges_to_1e3_within_10_iterations():
    model = AnalyticModel(gym.make("gps/Pendulum-v0", max_torque=None).unwrapped)
    for condition in range(model.env.num_conditions):
        x0 = model.set_condition(condition)
        res = ilqr(model, x0, np.zeros((100, 1)), ILQROptions(max_iter=300, tol_rel_cost=1e-10))
        assert res.converged
        assert iterations_to(res.cost_history) <= 10, (condition, res.cost_history[:15])


def test_cartpole_swings_up_to_the_target_within_150_iterations():
    env = gym.make("gps/CartPole-v0")
    agent = ILQG(env=env, seed=0, max_iter=150)
    agent.learn(2 * env.unwrapped.num_conditions * 100)
    X = agent.last_samples.X[:, 0, -1]  # final state x_{T-1} of each condition, executed on the env
    assert np.all(np.abs(wrapped_angle(X[:, 1])) < 0.05)
    assert np.all(np.abs(X[:, 0]) < 0.05)  # the cart reached the target, the origin


@pytest.mark.parametrize("method", ["ilqr", "ilqg", "ddp"])
def test_every_method_solves_the_unlimited_swing_up(method):
    model = AnalyticModel(gym.make("gps/Pendulum-v0", max_torque=None).unwrapped)
    x0 = model.set_condition(0)
    res = ilqr(model, x0, np.zeros((100, 1)), ILQROptions(method=method, max_iter=300))
    assert res.converged and model.env._success(res.X[-1])


def test_ddp_uses_second_order_terms_and_ilqg_the_control_noise():
    model = AnalyticModel(gym.make("gps/Pendulum-v0", max_torque=None).unwrapped)
    x0 = model.set_condition(0)
    runs = {m: ilqr(model, x0, np.zeros((100, 1)), ILQROptions(method=m, max_iter=3, tol_rel_cost=0))
            for m in ("ilqr", "ilqg", "ddp")}
    assert runs["ddp"].cost_history[-1] != runs["ilqr"].cost_history[-1]
    # multiplicative control noise makes large actions costlier: iLQG's plan uses less torque
    noisy = ilqr(model, x0, np.zeros((100, 1)), ILQROptions(method="ilqg", control_noise=0.5, max_iter=100))
    plain = ilqr(model, x0, np.zeros((100, 1)), ILQROptions(method="ilqr", max_iter=100))
    assert np.sum(noisy.U ** 2) < np.sum(plain.U ** 2)


class Kick(gym.Wrapper):
    """Knocks the pendulum with an angular-velocity kick mid-episode (a disturbance the plan does not know)."""

    def __init__(self, env, t_kick=40, kick=8.0):
        super().__init__(env)
        self.t_kick, self.kick = t_kick, kick

    def step(self, action):
        if self.env.unwrapped._t == self.t_kick:
            self.env.unwrapped._state[1] += self.kick
        return self.env.step(action)


def test_mpc_replanning_recovers_from_a_kick_that_defeats_the_feedback_plan():
    final = {}
    for replan in (None, 5):
        agent = ILQG(env=Kick(gym.make("gps/Pendulum-v0")), mpc_replan_every=replan, mpc_iterations=20, seed=0,
                     conditions=[0])
        agent.learn(2 * 100)
        final[replan] = agent.last_samples
    x_open, x_mpc = final[None].X[0, 0, -1], final[5].X[0, 0, -1]
    assert abs(wrapped_angle(x_open[0])) > 0.5  # the TVLG plan alone falls over
    assert abs(wrapped_angle(x_mpc[0])) < 0.05 and abs(x_mpc[1]) < 0.1
    assert final[5].success[0, 0] == 1.0


def test_plan_costs_are_what_the_env_charges():
    env = gym.make("gps/DoubleIntegrator-v0")
    agent = ILQG(env=env, seed=0)
    agent.learn(2 * 4 * 100)
    np.testing.assert_allclose(agent.last_samples.total_cost()[:, 0], agent.plan_cost, rtol=1e-9)


def test_ddp_reaches_the_torque_limited_optimum():
    # DDP's second-order terms make Q_uu indefinite at some steps whose torque is held at its limit; the
    # box QP needs no curvature there. Asking Q_uu + μI to be positive definite anyway forced μ up and
    # left DDP 0.45 % above the optimum after 959 iterations (results/solvers.md before the fix).
    model = AnalyticModel(gym.make("gps/Pendulum-v0").unwrapped)
    x0 = model.set_condition(0)
    zeros = np.zeros((100, 1))
    ref = ilqr(model, x0, zeros, ILQROptions(method="ilqr", tol_rel_cost=1e-10, max_iter=200))
    res = ilqr(model, x0, zeros, ILQROptions(method="ddp", tol_rel_cost=1e-10, max_iter=150))
    assert ref.converged and res.converged, (ref.reason, res.reason)
    assert abs(res.cost - ref.cost) <= 1e-4 * ref.cost, (res.cost, ref.cost)
    assert np.all(np.abs(res.U) <= model.env.max_torque + 1e-12)
    assert np.linalg.eigvalsh(res.Quu).min() > 0  # a valid controller precision at every step


def _random_problem(rng, T, dX, dU):
    n = dX + dU
    F = np.zeros((T, dX, n))
    F[:-1, :, :dX] = np.eye(dX) + 0.1 * rng.normal(size=(T - 1, dX, dX))
    F[:-1, :, dX:] = 0.3 * rng.normal(size=(T - 1, dX, dU))
    A = rng.normal(size=(T, n, n))
    C = np.einsum("tij,tkj->tik", A, A) / n + 0.1 * np.eye(n)
    c = rng.normal(size=(T, n))
    H = np.zeros((T, dX, n, n))
    S = 0.005 * rng.normal(size=(T - 1, dX, n, n))
    H[:-1] = S + np.swapaxes(S, -1, -2)
    return F, C, c, H


def _plan_backward(F, C, c, H, reg, lower, upper, noise, u_nom, k_init):
    from gps_agents.known_model.backward import plan_backward

    T, dX, n = F.shape
    dU = n - dX
    K, k, Quu, dV = np.zeros((T, dU, dX)), k_init.copy(), np.empty((T, dU, dU)), np.empty(2)
    empty = np.zeros((0, 0, 0, 0))
    hess = (H[:-1, :, :dX, :dX].copy(), H[:-1, :, dX:, :dX].copy(), H[:-1, :, dX:, dX:].copy()) if H is not None else (
        empty, empty, empty)
    status = plan_backward(F[:-1, :, :dX].copy(), F[:-1, :, dX:].copy(), c[:, :dX].copy(), c[:, dX:].copy(),
                           C[:, :dX, :dX].copy(), C[:, dX:, dX:].copy(), C[:, dX:, :dX].copy(), *hess, H is not None,
                           noise, u_nom, lower, upper, True, reg, K, k, Quu, dV)
    return status, K, k, Quu, dV


@pytest.mark.parametrize("hessians", [False, True])
def test_planner_backward_pass_equals_the_lqr_backward_pass(hessians):
    # The planner's kernel reads the model's blocks directly; wherever Q_uu + μI is positive definite it
    # must give exactly what gps_agents.lqr.backward_pass gives on the stacked arrays (box and noise included).
    from gps_agents.lqr import backward_pass

    rng = np.random.default_rng(3)
    T, dX, dU = 30, 4, 2
    F, C, c, H = _random_problem(rng, T, dX, dU)
    H = H if hessians else None
    lower, upper = np.full((T, dU), -0.4), np.full((T, dU), 0.5)
    noise, u_nom, k0 = np.array([0.01, 0.02]), rng.normal(size=(T, dU)), 0.1 * rng.normal(size=(T, dU))
    ref = backward_pass(F, np.zeros((T, dX)), C, c, reg=0.3, u_lower=lower, u_upper=upper, k_init=k0,
                        dynamics_hessians=H, control_noise=noise, u_nominal=u_nom)
    assert ref.ok
    assert np.any(np.isclose(np.abs(ref.k), 0.4) | np.isclose(ref.k, 0.5))  # some limits are active
    status, K, k, Quu, dV = _plan_backward(F, C, c, H, 0.3, lower, upper, noise, u_nom, k0)
    assert status == -1
    np.testing.assert_array_equal(K, ref.K)
    np.testing.assert_array_equal(k, ref.k)
    np.testing.assert_array_equal(Quu, ref.Quu)
    np.testing.assert_array_equal(dV, ref.expected_reduction)


def test_planner_backward_pass_accepts_an_indefinite_q_uu_when_the_action_is_clamped():
    # x' = x + u with a concave terminal cost −x²: Q_uu at t = 0 is 0.5 − 1 < 0, but u_0 sits at its upper
    # limit and the gradient pushes it further up, so the box QP's answer (stay at the limit, no feedback)
    # needs no curvature (Tassa et al. 2014). Without limits the same problem has no minimiser.
    from gps_agents.lqr import backward_pass

    F = np.zeros((2, 1, 2))
    F[0] = [[1.0, 1.0]]
    C = np.array([[[0.0, 0.0], [0.0, 0.5]], [[-1.0, 0.0], [0.0, 1.0]]])
    c = np.array([[0.0, -1.0], [0.0, 0.0]])
    lower, upper = np.array([[-2.0], [-1.0]]), np.array([[0.0], [1.0]])
    status, K, k, Quu, _ = _plan_backward(F, C, c, None, 0.0, lower, upper, np.zeros(1), np.zeros((2, 1)),
                                          np.zeros((2, 1)))
    assert status == -1 and k[0, 0] == 0.0 and np.all(K[0] == 0.0)
    assert Quu[0, 0, 0] == -0.5
    status, *_ = _plan_backward(F, C, c, None, 0.0, np.full((2, 1), -np.inf), np.full((2, 1), np.inf), np.zeros(1),
                                np.zeros((2, 1)), np.zeros((2, 1)))
    assert status == 0
    assert not backward_pass(F, np.zeros((2, 1)), C, c, u_lower=lower, u_upper=upper).ok  # the shared kernel's check
