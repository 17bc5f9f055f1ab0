"""LQR backward-pass micro-benchmark: ``gps_agents.lqr.backward_pass`` (one problem, a batch of 16) and
crocoddyl's C++ ``SolverDDP.backwardPass`` for reference."""

from __future__ import annotations

import time

import numba as nb
import numpy as np

from gps_agents.lqr import backward_pass
from solver_bench.metrics import stats
from solver_bench.optional import CROCODDYL_MISSING, crocoddyl


# ============================================================================ 4. backward pass
def lqr_problem(rng, B: int, T=100, dX=20, dU=7):
    n = dX + dU
    A = np.eye(dX) + 0.05 * rng.standard_normal((B, T, dX, dX))
    Bm = 0.1 * rng.standard_normal((B, T, dX, dU))
    F = np.concatenate([A, Bm], -1)
    C = np.ascontiguousarray(np.broadcast_to(np.eye(n), (B, T, n, n)))
    c = rng.standard_normal((B, T, n))
    return F, np.zeros((B, T, dX)), C, c


def time_interleaved(fns: dict, calls: int) -> dict:
    """(median, min, max) wall ms and median process-CPU ms per call of each function: after two warm-up calls,
    blocks of 10 consecutive calls (plus one untimed call that re-warms the cache) go round-robin over the
    functions, so that all of them share the machine's noise."""
    for fn in fns.values():
        fn()
        fn()
    ts = {k: [] for k in fns}
    cs = {k: [] for k in fns}
    keys = list(fns)
    block = min(10, calls)
    for i in range(-(-calls // block)):
        for j in range(len(keys)):
            k = keys[(i + j) % len(keys)]
            fns[k]()  # untimed: brings this variant's data back into the cache
            for _ in range(block):
                c = time.process_time()
                t = time.perf_counter()
                fns[k]()
                ts[k].append(time.perf_counter() - t)
                cs[k].append(time.process_time() - c)
    return {k: (*stats(np.array(v) * 1e3), float(np.median(cs[k])) * 1e3) for k, v in ts.items()}


def bench_backward(calls: int, rng) -> tuple[list[dict], list[str]]:
    notes: list[str] = []
    T, dX, dU = 100, 20, 7
    reg = 1e-6
    F1, f1, C1, c1 = (a[0] for a in lqr_problem(rng, 1))
    F16, f16, C16, c16 = lqr_problem(rng, 16)
    assert backward_pass(F1, f1, C1, c1, reg=reg).ok and backward_pass(F16, f16, C16, c16, reg=reg).ok
    fns = {"single": lambda: backward_pass(F1, f1, C1, c1, reg=reg),
           "batch": lambda: backward_pass(F16, f16, C16, c16, reg=reg)}
    solver = None
    if crocoddyl is None:
        notes.append(f"crocoddyl backward pass skipped: {CROCODDYL_MISSING}")
    else:
        A, Bm = F1[:, :, :dX], F1[:, :, dX:]
        models = [crocoddyl.ActionModelLQR(A[t].copy(), Bm[t].copy(), np.eye(dX), np.eye(dU), np.zeros((dX, dU)),
                                           np.zeros(dX), c1[t, :dX].copy(), c1[t, dX:].copy()) for t in range(T)]
        term = crocoddyl.ActionModelLQR(np.eye(dX), np.zeros((dX, dU)), np.zeros((dX, dX)), np.eye(dU),
                                        np.zeros((dX, dU)), np.zeros(dX), np.zeros(dX), np.zeros(dU))  # V_T = 0
        solver = crocoddyl.SolverDDP(crocoddyl.ShootingProblem(np.zeros(dX), models, term))
        solver.setCandidate([np.zeros(dX)] * (T + 1), [np.zeros(dU)] * T, True)
        solver.calcDiff()
        solver.preg = solver.dreg = 0.0
        solver.backwardPass()
        ref = backward_pass(F1, f1, C1, c1, reg=0.0)
        dK = float(np.abs(ref.K + np.array(solver.K)).max())  # crocoddyl: u = ū − k − K δx
        dk = float(np.abs(ref.k + np.array(solver.k)).max())
        notes.append(f"same problem: at reg 0 our gains equal crocoddyl's, max |ΔK| {dK:.1e}, max |Δk| {dk:.1e}")
        solver.preg = solver.dreg = reg  # crocoddyl adds its reg to Quu and Vxx, ours to Quu only
        fns["crocoddyl"] = solver.backwardPass
    t = time_interleaved(fns, calls)
    rows = [{"implementation": "gps_agents.lqr.backward_pass", "problems": 1, "threads": 1, "median_ms": t["single"][0],
             "min_ms": t["single"][1], "max_ms": t["single"][2], "ms_per_problem": t["single"][0],
             "cpu_ms": t["single"][3], "calls": calls,
             "note": "one problem (the B = 1 path)"}]
    s = t["batch"]
    rows.append({"implementation": "gps_agents.lqr.backward_pass (batch)", "problems": 16,
                 "threads": f"{s[3] / s[0]:.2f} cores used", "median_ms": s[0], "min_ms": s[1],
                 "max_ms": s[2], "ms_per_problem": s[0] / 16, "cpu_ms": s[3], "calls": calls,
                 "note": "16 problems stacked on a leading axis, one call"})
    if solver is not None:
        s = t["crocoddyl"]
        rows.append({"implementation": "crocoddyl SolverDDP.backwardPass (C++, ActionModelLQR)", "problems": 1,
                     "threads": 1, "median_ms": s[0], "min_ms": s[1], "max_ms": s[2], "ms_per_problem": s[0],
                     "cpu_ms": s[3], "calls": calls, "note": "setCandidate + calcDiff once, then backwardPass() timed"})
    notes.append("timing: blocks of 10 consecutive calls (after one untimed call that re-warms the cache), the "
                 "blocks of all variants interleaved round-robin so that they share the machine's noise; the CPU "
                 "column is the process's CPU time over all its threads")
    notes.append(f"the batched call used ≈ {t['batch'][3] / t['batch'][0]:.2f} cores on average (process CPU / wall; "
                 f"numba has {nb.get_num_threads()} threads available)")
    return rows, notes
