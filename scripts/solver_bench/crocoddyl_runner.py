"""crocoddyl's C++ DDP / FDDP on the benchmark problem through Python ``ActionModelAbstract`` subclasses."""

from __future__ import annotations

import numpy as np

from solver_bench.metrics import basin_signature, stats, success
from solver_bench.models import Problem, make_calc_kernel
from solver_bench.optional import crocoddyl
from solver_bench.runners import Row, Runner
from solver_bench.settings import CROC_MAX_ITER


# ============================================================================ 2. crocoddyl
def crocoddyl_models(p: Problem, variant: str):
    """T running models (one per step, the env's l_t) and a zero-cost terminal model (V_T = 0).

    ``numba``: ``calc`` is one call of a numba kernel that runs the env's own ``jit_step`` into
    ``data.xnext`` and returns l_t; ``calcDiff`` is one numba kernel writing Fx, Fu (closed form, from the
    env's formulas), Lx and Lu. ``python``: the same closed forms in plain Python floats. Both keep numpy
    views of the data's Eigen buffers (no allocation, no property look-ups in the loop); the constant Lxx,
    Luu are written once in ``createData`` and Lxu stays zero.
    """
    if p.calc_kernel is None:
        p.calc_kernel = make_calc_kernel(p.env.jit_step)
    calc_kernel, diff_kernel, py_step = p.calc_kernel, p.spec.diff_kernel, p.spec.python_step
    params = np.ascontiguousarray(p.env.jit_params)
    plist = params.tolist()
    nx, nu = p.dX, p.dU

    class Data(crocoddyl.ActionDataAbstract):
        def __init__(self, model):
            crocoddyl.ActionDataAbstract.__init__(self, model)
            self.xn, self.fx, self.lx, self.lu = self.xnext, self.Fx, self.Lx, self.Lu
            self.fu = self.Fu.reshape(nx, nu)  # eigenpy hands an (nx, 1) matrix over as (nx,)
            assert np.shares_memory(self.fu, self.Fu) and np.shares_memory(self.fx, self.Fx)
            self.Lxx[:, :] = np.diag(model.w)
            self.Luu[:, :] = np.diag(model.r)

    class Running(crocoddyl.ActionModelAbstract):
        def __init__(self, t):
            crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(nx), nu, 0)
            self.w = np.ascontiguousarray(p.W[t])
            self.tgt = np.ascontiguousarray(p.target[t])
            self.r = np.ascontiguousarray(p.R[t])
            self.wl, self.tl, self.rl = self.w.tolist(), self.tgt.tolist(), self.r.tolist()

        def createData(self):
            return Data(self)

    class RunningNumba(Running):
        def calc(self, data, x, u=None):
            data.cost = calc_kernel(x, u, params, self.w, self.tgt, self.r, data.xn)

        def calcDiff(self, data, x, u=None):
            diff_kernel(x, u, params, self.w, self.tgt, self.r, data.fx, data.fu, data.lx, data.lu)

    class RunningPython(Running):
        def calc(self, data, x, u=None):
            xl, ul = x.tolist(), u.tolist()
            xn = data.xn
            for i, v in enumerate(py_step(xl, ul, plist, False)):
                xn[i] = v
            s = 0.0
            for xi, ti, wi in zip(xl, self.tl, self.wl, strict=True):
                s += wi * (xi - ti) * (xi - ti)
            for uj, rj in zip(ul, self.rl, strict=True):
                s += rj * uj * uj
            data.cost = 0.5 * s

        def calcDiff(self, data, x, u=None):
            xl, ul = x.tolist(), u.tolist()
            _, fx, fu = py_step(xl, ul, plist, True)
            Fx, Fu, Lx, Lu = data.fx, data.fu, data.lx, data.lu
            for i in range(nx):
                row = fx[i]
                for j in range(nx):
                    Fx[i, j] = row[j]
                Fu[i, 0] = fu[i]
                Lx[i] = self.wl[i] * (xl[i] - self.tl[i])
            for j in range(nu):
                Lu[j] = self.rl[j] * ul[j]

    class Terminal(crocoddyl.ActionModelAbstract):
        def __init__(self):
            crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(nx), nu, 0)

        def calc(self, data, x, u=None):
            data.cost = 0.0

        def calcDiff(self, data, x, u=None):
            pass

    cls = RunningNumba if variant == "numba" else RunningPython
    return [cls(t) for t in range(p.T)], Terminal()


def verify_crocoddyl_models(p: Problem, runs, rng) -> float:
    """Max deviation of the action models' calc/calcDiff from the env (next state, l_t and derivatives)."""
    err = 0.0
    for _ in range(20):
        x, u = rng.normal(size=p.dX) * 2.0, rng.normal(size=p.dU) * 3.0
        X = np.tile(x, (1, p.T, 1))
        Ut = np.tile(u, (1, p.T, 1))
        terms = p.model.cost(X, Ut)
        nxt = p.env.dynamics(x, u)
        fx, fu = p.env.dynamics_derivatives(x, u)
        for t in (0, p.T // 2, p.T - 1):
            m = runs[t]
            d = m.createData()
            m.calc(d, x, u)
            m.calcDiff(d, x, u)
            ref_l = terms.l[0, t]
            err = max(err, np.abs(d.xnext - nxt).max(), abs(d.cost - ref_l) / max(1.0, abs(ref_l)),
                      np.abs(d.Fx - fx).max(), np.abs(d.Fu.reshape(p.dX, p.dU) - fu).max(),
                      np.abs(d.Lx - terms.lx[0, t]).max(), np.abs(d.Lu - terms.lu[0, t]).max(),
                      np.abs(d.Lxx - terms.lxx[0, t]).max(), np.abs(d.Luu - terms.luu[0, t]).max(),
                      np.abs(np.asarray(d.Lxu).reshape(p.dX, p.dU)).max())
    return float(err)


class CrocoddylRunner(Runner):
    def __init__(self, p: Problem, solver_name: str, variant: str, rng):
        super().__init__(p)
        runs, term = crocoddyl_models(p, variant)
        model_err = verify_crocoddyl_models(p, runs, rng)
        self.problem = crocoddyl.ShootingProblem(p.x0, runs, term)
        self.solver = getattr(crocoddyl, solver_name)(self.problem)
        self.us0 = [np.zeros(p.dU) for _ in range(p.T)]
        self.row = Row(p.label, f"crocoddyl {solver_name[6:]}", f"Python model ({variant})")
        # same problem: crocoddyl's rollout cost of U = 0 against ours
        xs0 = self.problem.rollout(self.us0)
        self.J0 = self.problem.calc(xs0, self.us0)
        J0_ours, X0, _ = p.cost(np.zeros((p.T, p.dU)))
        dx0 = float(np.abs(np.array(xs0)[: p.T] - X0).max())
        self.row.notes.append(f"J(U=0): crocoddyl {self.J0:.12g}, ours {J0_ours:.12g}; max |Δx| of the rollouts "
                              f"{dx0:.1e}; models vs env max |Δ| {model_err:.1e}")
        if abs(self.J0 - J0_ours) > 1e-9 * abs(J0_ours) or dx0 > 1e-9 or model_err > 1e-9:
            self.row.notes.append("MISMATCH: crocoddyl's problem differs from ours")
        self.done = False

    def _solve(self) -> bool:
        xs = self.problem.rollout(self.us0)
        return self.solver.solve(xs, self.us0, CROC_MAX_ITER, True)

    def run(self) -> None:
        self.done = self._timed(self._solve)

    def finish(self) -> Row:
        p, solver, row = self.p, self.solver, self.row
        iters = solver.iter + 1 if self.done else solver.iter  # solve() returns on the iteration that met th_stop

        class Recorder(crocoddyl.CallbackAbstract):
            def __init__(self):
                crocoddyl.CallbackAbstract.__init__(self)
                self.costs = []

            def __call__(self, s):
                self.costs.append(s.cost)

        rec = Recorder()
        solver.setCallbacks([rec])
        self._solve()  # untimed, deterministic: the same iterates, with the cost after every iteration
        solver.setCallbacks([])
        if len(rec.costs) != iters:
            row.notes.append(f"callback saw {len(rec.costs)} iterations, solver.iter implies {iters}")
        walls = np.array(self.walls) * 1e3
        row.iterations = iters
        row.stop = "th_stop" if self.done else "maxiter"
        row.history = [self.J0, *rec.costs]
        row.ms_per_iter = stats(walls / max(iters, 1))
        row.samples = list(walls / max(iters, 1))
        row.cpu_ms_per_iter = stats(np.array(self.cpus) * 1e3 / max(iters, 1))
        row.solve_ms = stats(walls)
        row.repeats = len(walls)
        row.final_cost = float(solver.cost)
        U = np.array(solver.us).reshape(p.T, p.dU)
        J_ours, X, _ = p.cost(U)
        row.X, row.U = X, U
        row.notes.append(f"final J: crocoddyl reports {solver.cost:.12g}, our cost of its controls {J_ours:.12g}")
        if abs(J_ours - solver.cost) > 1e-9 * abs(J_ours):
            row.notes.append("MISMATCH: crocoddyl's reported cost differs from our cost of its controls")
        row.success = success(p, X)
        row.basin = basin_signature(p, X)
        return row
