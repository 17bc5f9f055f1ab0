"""Solver benchmark: our iLQR/DDP against crocoddyl (Python action models) and CasADi + IPOPT, plus the
LQR backward-pass micro-benchmark.

One run measures everything on the same machine state and writes ``solvers.md`` (readable tables, the
command, the machine), ``solvers.csv`` (one row per solver and problem) and ``solvers_backward.csv``::

    .venv/bin/python scripts/bench_solvers.py --out results/
    .venv/bin/python scripts/bench_solvers.py --quick --out /tmp/bench   # smoke test, few repeats

What is measured (see ``reference/trajopt_anchors.md`` §4–§5 for how the anchors were built):

1. ``gps_agents.known_model.ilqr`` ("ilqr" and "ddp") on gps/Pendulum-v0 (``max_torque=None``) and
   gps/CartPole-v0 (``max_force=None``), condition 0, T = 100, from U = 0, with ``tol_rel_cost=1e-10`` and
   ``max_iter=1000`` (``tol_grad`` at its default). One warm-up solve first (numba compilation excluded),
   then ``--repeats`` timed full solves, interleaved round-robin with the other solvers of the same problem
   (wall clock and process CPU time). The default, torque-limited envs are solved for the record.
2. crocoddyl's C++ ``SolverDDP`` / ``SolverFDDP`` on the same problem through Python
   ``crocoddyl.ActionModelAbstract`` subclasses: one running model per step t (the env's cost l_t, with the
   terminal weights at t = T-1), a terminal model with zero cost (V_T = 0, GPS convention).
3. CasADi + IPOPT multiple shooting (exact Hessian, tol 1e-10): cold from the U = 0 rollout, and warm
   started from every solver's (X, U) to find the optimum of that solver's basin.
4. ``gps_agents.lqr.backward_pass`` at dX=20, dU=7, T=100 (one problem and a batch of 16), and crocoddyl's
   C++ ``SolverDDP.backwardPass`` on ``ActionModelLQR`` for reference.

crocoddyl and casadi come from the optional ``bench`` extra; without them their rows are skipped with a note.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from solver_bench.backward import bench_backward
from solver_bench.crocoddyl_runner import CrocoddylRunner
from solver_bench.ipopt_runner import IpoptColdRunner, IpoptProblem, attach_basin_optimum
from solver_bench.machine import cpu_snapshot, other_load
from solver_bench.models import Problem, make_problem
from solver_bench.optional import CASADI_MISSING, CROCODDYL_MISSING, ca, crocoddyl
from solver_bench.report import write_csv, write_markdown
from solver_bench.runners import OursRunner, Row, Runner
from solver_bench.settings import ILQR_MAX_ITER, ILQR_TOL_REL_COST, IPOPT_TOL, PROBLEMS

from gps_agents.known_model.ilqr import ILQROptions, ilqr


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("\n", " "),
                                 epilog="Writes solvers.md, solvers.csv and solvers_backward.csv into --out.")
    ap.add_argument("--quick", action="store_true", help="few repeats (smoke test; figures not for the record)")
    ap.add_argument("--out", default="results/", help="output folder (default: results/)")
    ap.add_argument("--repeats", type=int, default=None,
                    help="timed solves per solver and problem (default 15; 2 with --quick)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.repeats is not None and args.repeats < 1:
        build_parser().error("--repeats must be at least 1")
    repeats = args.repeats or (2 if args.quick else 15)
    bw_calls = 5 if args.quick else 100
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    started = time.perf_counter()
    load_start = os.getloadavg() if hasattr(os, "getloadavg") else None
    cpu_start = cpu_snapshot()
    notes: list[str] = []
    if CROCODDYL_MISSING:
        notes.append(f"crocoddyl rows skipped: {CROCODDYL_MISSING}")
    if CASADI_MISSING:
        notes.append(f"CasADi/IPOPT rows skipped (no basin optima, no relative gaps): {CASADI_MISSING}")

    results: list[tuple[Problem, list[Row], Row | None]] = []
    for label, env_id, kwargs, benchmark in PROBLEMS:
        print(f"[{time.perf_counter() - started:6.1f}s] {label}", flush=True)
        p = make_problem(label, env_id, kwargs, benchmark, rng)
        runners: list[Runner] = [OursRunner(p, m) for m in ("ilqr", "ddp")]
        if benchmark and crocoddyl is not None:
            runners += [CrocoddylRunner(p, "SolverDDP", "numba", rng), CrocoddylRunner(p, "SolverFDDP", "numba", rng),
                        CrocoddylRunner(p, "SolverDDP", "python", rng)]
        nlp = IpoptProblem(p, IPOPT_TOL) if ca is not None else None
        if nlp is not None:
            runners.append(IpoptColdRunner(p, nlp))
        for r in runners:  # warm-up: numba compilation, caches
            r.warmup()
        for rep in range(repeats):  # interleaved, rotating the order, so every solver sees the same machine noise
            for i in range(len(runners)):
                runners[(i + rep) % len(runners)].run()
        rows = [r.finish() for r in runners]
        cold = rows.pop() if nlp is not None else None
        if nlp is not None:
            for r in rows:
                attach_basin_optimum(p, nlp, r)
        for r in rows:  # a stalled run? restart our iLQR from its controls and see where that goes
            if r.solver == "ours" and r.rel_gap is not None and r.rel_gap > 1e-3:
                again = ilqr(p.model, p.x0, r.U, ILQROptions(tol_rel_cost=ILQR_TOL_REL_COST, max_iter=ILQR_MAX_ITER))
                r.notes.append(f"STALL CHECK: our ilqr restarted from this solution reaches J {again.cost:.12g} in "
                               f"{again.iterations} iterations ({again.reason}), i.e. this end point is not a local "
                               f"minimum" if again.cost < r.final_cost * (1 - 1e-4) else
                               f"STALL CHECK: our ilqr restarted from this solution stays at J {again.cost:.12g}")
        for r in rows:
            gap = "" if r.rel_gap is None else f", gap {r.rel_gap:.2e}"
            print(f"   {r.solver:16s} {r.variant:24s} it {r.iterations:4d} J {r.final_cost:.9g}{gap}  "
                  f"{r.ms_per_iter[0]:.3f} ms/it", flush=True)
            for n in r.notes:
                if "MISMATCH" in n or n.startswith(("J(U=0)", "final J")):
                    print(f"      {n}", flush=True)
        results.append((p, rows, cold))

    print(f"[{time.perf_counter() - started:6.1f}s] backward pass", flush=True)
    bw_rows, bw_notes = bench_backward(bw_calls, rng)
    load_end = os.getloadavg() if hasattr(os, "getloadavg") else None
    notes.append(f"CPU used by other processes during the run: {other_load(cpu_start, cpu_snapshot())}")
    total = time.perf_counter() - started

    write_csv(out, results, bw_rows)
    write_markdown(out, results, bw_rows, bw_notes, notes, repeats, bw_calls, total, load_start, load_end, args.quick)
    print(f"wrote {out / 'solvers.md'}, {out / 'solvers.csv'}, {out / 'solvers_backward.csv'} in {total:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
