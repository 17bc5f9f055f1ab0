"""CasADi + IPOPT multiple shooting: the cold-start runner and the optimum of a solver's basin (warm start)."""

from __future__ import annotations

import time

import numpy as np

from gps_agents.known_model.ilqr import trajectory_cost
from solver_bench.metrics import basin_signature, stats, success
from solver_bench.models import Problem
from solver_bench.optional import ca
from solver_bench.runners import Row, Runner
from solver_bench.settings import IPOPT_TOL


# ============================================================================ 3. CasADi + IPOPT
class IpoptProblem:
    """Multiple shooting: variables X (dX × T: x_0..x_{T-1}) and U (dU × T), x_0 = x0 and
    x_{t+1} = f(x_t, u_t) as equality constraints, the env's cost Σ_t l_t(x_t, u_t), exact Hessian."""

    def __init__(self, p: Problem, tol: float):
        self.p = p
        T, nx, nu = p.T, p.dX, p.dU
        Xs, Us = ca.SX.sym("X", nx, T), ca.SX.sym("U", nu, T)
        xs, us = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        f = ca.Function("f", [xs, us], [p.spec.casadi_step(xs, us, p.env.jit_params)])
        g = [Xs[:, 0] - ca.DM(p.x0)]
        for t in range(T - 1):
            g.append(Xs[:, t + 1] - f(Xs[:, t], Us[:, t]))
        Wm, tg, Rm = ca.DM(p.W.T), ca.DM(p.target.T), ca.DM(p.R.T)
        J = 0.5 * ca.sum1(ca.sum2(Wm * (Xs - tg) ** 2)) + 0.5 * ca.sum1(ca.sum2(Rm * Us**2))
        z = ca.vertcat(ca.vec(Xs), ca.vec(Us))
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": tol,
                "ipopt.max_iter": 3000}
        self.solver = ca.nlpsol("ocp", "ipopt", {"x": z, "f": J, "g": ca.vertcat(*g)}, opts)
        self.ng = nx * T
        self.nz = (nx + nu) * T
        lbz, ubz = np.full(self.nz, -np.inf), np.full(self.nz, np.inf)
        if p.limited:  # bounds only where the env limits the action (the unlimited case is unconstrained)
            lbz[nx * T:] = np.tile(p.model.action_low, T)
            ubz[nx * T:] = np.tile(p.model.action_high, T)
        self.lbz, self.ubz = lbz, ubz

    def solve(self, X: np.ndarray, U: np.ndarray) -> dict:
        z0 = np.concatenate([X.reshape(-1), U.reshape(-1)])  # vec is column-major: x_0, x_1, ... / u_0, ...
        c = time.process_time()
        t = time.perf_counter()
        sol = self.solver(x0=z0, lbx=self.lbz, ubx=self.ubz, lbg=np.zeros(self.ng), ubg=np.zeros(self.ng))
        wall = time.perf_counter() - t
        cpu = time.process_time() - c
        st = self.solver.stats()
        z = np.array(sol["x"]).ravel()
        p = self.p
        Xo = z[: p.dX * p.T].reshape(p.T, p.dX)
        Uo = z[p.dX * p.T:].reshape(p.T, p.dU)
        # J*: our cost of IPOPT's own (X, U). Its one-step defects are at the tolerance; an open-loop rollout
        # of U instead would amplify them through the unstable upright phase (reported as a note only).
        J = float(trajectory_cost(p.model, Xo, Uo))
        defect = float(np.abs(p.env.dynamics(Xo[:-1], Uo[:-1]) - Xo[1:]).max())
        J_roll, _, _ = p.cost(Uo)
        return {"wall": wall, "cpu": cpu, "iters": int(st["iter_count"]), "status": st["return_status"],
                "success": bool(st["success"]), "f": float(sol["f"]), "J": J, "J_roll": J_roll, "X": Xo, "U": Uo,
                "defect": defect}


class IpoptColdRunner(Runner):
    """IPOPT from the U = 0 rollout."""

    def __init__(self, p: Problem, nlp: IpoptProblem):
        super().__init__(p)
        self.nlp = nlp
        _, self.X0, self.U0 = p.cost(np.zeros((p.T, p.dU)))
        self.r = None

    def run(self) -> None:
        self.r = self.nlp.solve(self.X0, self.U0)
        self.walls.append(self.r["wall"])
        self.cpus.append(self.r["cpu"])

    def finish(self) -> Row:
        p, r = self.p, self.r
        walls = np.array(self.walls) * 1e3
        row = Row(p.label, "CasADi+IPOPT", f"cold, U=0 rollout, tol {IPOPT_TOL:g}", r["iters"], r["status"],
                  stats(walls / max(r["iters"], 1)), stats(walls), len(walls), r["J"], None, r["X"], r["U"])
        row.cpu_ms_per_iter = stats(np.array(self.cpus) * 1e3 / max(r["iters"], 1))
        row.notes.append(f"IPOPT objective {r['f']:.12g}; our cost of its (X, U) {r['J']:.12g}; max one-step "
                         f"defect {r['defect']:.1e}; open-loop rollout of its U costs {r['J_roll']:.12g}")
        row.success = success(p, r["X"])
        row.basin = basin_signature(p, r["X"])
        row.optimum = r["J"]
        return row


def attach_basin_optimum(p: Problem, nlp: IpoptProblem, row: Row) -> None:
    """Warm-start IPOPT from the row's (X, U): the optimum of that solver's basin."""
    r = nlp.solve(row.X, row.U)
    row.optimum = r["J"]
    row.optimum_du = float(np.abs(r["U"] - row.U).max())
    sig = basin_signature(p, r["X"])
    change = "unchanged" if sig == row.basin else f"CHANGED: {sig}"
    row.notes.append(f"IPOPT warm start: {r['iters']} it, {r['status']}, J* {r['J']:.12g} (defect "
                     f"{r['defect']:.1e}), max |U−U*| {row.optimum_du:.2e}, basin signature {change}")
