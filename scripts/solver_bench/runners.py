"""A benchmark row, the runner interface (warm-up, interleaved timed solves, row) and our iLQR/DDP runner."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from gps_agents.known_model.ilqr import ILQROptions, ilqr
from solver_bench.metrics import basin_signature, iters_to, stats, success
from solver_bench.models import Problem
from solver_bench.settings import ILQR_MAX_ITER, ILQR_TOL_REL_COST


@dataclass
class Row:
    problem: str
    solver: str
    variant: str = ""
    iterations: int | None = None
    stop: str = ""
    ms_per_iter: tuple | None = None
    solve_ms: tuple | None = None
    repeats: int = 0
    final_cost: float | None = None
    history: list | None = None
    X: np.ndarray | None = None
    U: np.ndarray | None = None
    success: bool | None = None
    basin: str = ""
    optimum: float | None = None  #: IPOPT optimum of this row's basin
    optimum_du: float | None = None  #: max |U − U_ipopt|
    notes: list = field(default_factory=list)
    samples: list | None = None  #: ms/iter of every timed solve, in the interleaved order
    cpu_ms_per_iter: tuple | None = None  #: process CPU time per iteration (median, min, max)

    @property
    def rel_gap(self):
        if self.optimum is None or self.final_cost is None:
            return None
        return (self.final_cost - self.optimum) / abs(self.optimum)

    def to(self, rel, ref):
        if self.history is None or ref is None:
            return None
        return iters_to(self.history, ref, rel)


# ============================================================================ 1. our solver
class Runner:
    """One solver on one problem: ``warmup()`` once, ``run()`` per timed solve (returns the wall seconds),
    ``finish()`` builds the row. Timed solves of all runners of a problem are interleaved (see ``main``)."""

    def __init__(self, p: Problem):
        self.p = p
        self.walls: list[float] = []
        self.cpus: list[float] = []

    def warmup(self) -> None:
        self.run()
        self.walls.clear()
        self.cpus.clear()

    def _timed(self, fn):
        """Run fn, recording wall-clock and process CPU time (the latter is robust to being descheduled)."""
        c = time.process_time()
        t = time.perf_counter()
        out = fn()
        self.walls.append(time.perf_counter() - t)
        self.cpus.append(time.process_time() - c)
        return out

    def run(self) -> None:
        raise NotImplementedError

    def finish(self) -> Row:
        raise NotImplementedError


class OursRunner(Runner):
    def __init__(self, p: Problem, method: str):
        super().__init__(p)
        self.method = method
        self.opt = ILQROptions(method=method, tol_rel_cost=ILQR_TOL_REL_COST, max_iter=ILQR_MAX_ITER)
        self.U0 = np.zeros((p.T, p.dU))
        self.inner: list[float] = []
        self.res = None

    def run(self) -> None:
        self.res = self._timed(lambda: ilqr(self.p.model, self.p.x0, self.U0, self.opt))
        self.inner.append(self.res.time_per_iteration_s)

    def finish(self) -> Row:
        p, res = self.p, self.res
        walls = np.array(self.walls) * 1e3
        it = max(res.iterations, 1)
        row = Row(p.label, "ours", self.method, res.iterations, res.reason, stats(walls / it), stats(walls),
                  len(walls), res.cost, list(res.cost_history), res.X, res.U)
        row.samples = list(walls / it)
        row.cpu_ms_per_iter = stats(np.array(self.cpus) * 1e3 / it)
        J_check, _, _ = p.cost(res.U)
        row.notes.append(f"solver-internal time/iter (no initial rollout) median {np.median(self.inner) * 1e3:.3f} "
                         "ms; "
                         f"final μ {res.reg:.3g}; iterations without a cost decrease (the final gradient-test one included) "
                         f"{int(np.sum(np.diff(res.cost_history) == 0))} of {res.iterations}")
        row.notes.append(phase_breakdown(p, self.opt, self.U0))
        if abs(J_check - res.cost) > 1e-9 * abs(res.cost):
            row.notes.append(f"MISMATCH: reported cost {res.cost:.12g} ≠ re-evaluated {J_check:.12g}")
        row.success = success(p, res.X)
        row.basin = basin_signature(p, res.X)
        return row


MODEL_PHASES = (("derivatives", "dynamics Jacobians"), ("hessians", "dynamics Hessians"), ("cost", "cost derivatives"),
                ("cost_value", "trajectory costs"))


def phase_breakdown(p: Problem, opt: ILQROptions, U0: np.ndarray, repeats: int = 3) -> str:
    """Where an iteration's process CPU time goes: the model's queries (timed by wrapping the model's methods
    for a few extra, untimed-in-the-table solves) and the solver's own rest (compiled backward pass, compiled
    line-search rollouts through the env's ``jit_step``, Python)."""
    model = p.model
    spent = {name: 0.0 for name, _ in MODEL_PHASES}

    def timed(name, fn):
        def call(*args):
            c = time.process_time()
            out = fn(*args)
            spent[name] += time.process_time() - c
            return out
        return call

    for name, _ in MODEL_PHASES:
        setattr(model, name, timed(name, getattr(model, name)))
    try:
        c = time.process_time()
        iterations = sum(ilqr(model, p.x0, U0, opt).iterations for _ in range(repeats))
        total = time.process_time() - c
    finally:
        for name, _ in MODEL_PHASES:
            delattr(model, name)  # back to the class's methods
    us = {name: spent[name] / iterations * 1e6 for name in spent}
    parts = ", ".join(f"{label} {us[name]:.0f}" for name, label in MODEL_PHASES if spent[name] > 0)
    rest = (total - sum(spent.values())) / iterations * 1e6
    return (f"CPU µs per iteration ({repeats} extra solves): model queries: {parts}; solver's own (backward pass, "
            f"rollouts, Python) {rest:.0f}; total {total / iterations * 1e6:.0f}")
