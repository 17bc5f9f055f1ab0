"""The report: formatting helpers, ``solvers.csv`` / ``solvers_backward.csv``, the targets, the basin
summary and ``solvers.md``."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from solver_bench.machine import command_line, machine_info
from solver_bench.metrics import stats
from solver_bench.models import Problem
from solver_bench.optional import CASADI_MISSING, CROCODDYL_MISSING, ca, crocoddyl
from solver_bench.runners import Row
from solver_bench.settings import CROC_MAX_ITER, ILQR_MAX_ITER, ILQR_TOL_REL_COST, IPOPT_TOL, RELS


# ============================================================================ report
def fmt(v, spec=".3f", none="–"):
    if v is None:
        return none
    return format(v, spec)


def fmt_stats(s, spec=".3f"):
    if s is None:
        return "–"
    return f"{s[0]:{spec}} ({s[1]:{spec}}–{s[2]:{spec}})"


def cpu_median(row: Row) -> str:
    """Median process CPU time per iteration (less sensitive to other processes than wall time)."""
    return fmt(row.cpu_ms_per_iter[0] if row.cpu_ms_per_iter is not None else None)


def fmt_to(row: Row, rel: float, ref):
    it = row.to(rel, ref)
    if it is None:
        return "not reached" if row.history is not None and ref is not None else "–"
    if row.ms_per_iter is None:
        return f"{it}"
    return f"{it} / ≈{it * row.ms_per_iter[0]:.1f} ms"



CSV_FIELDS = ["problem", "env_id", "env_kwargs", "solver", "variant", "iterations", "stop", "iters_to_1e-3_own",
              "iters_to_1e-6_own", "iters_to_1e-3_opt", "iters_to_1e-6_opt", "ms_per_iter_median", "ms_per_iter_min",
              "ms_per_iter_max", "cpu_ms_per_iter_median", "solve_ms_median", "solve_ms_min", "solve_ms_max", "repeats",
              "final_cost", "basin_optimum", "rel_gap", "success", "basin", "notes"]


def csv_row(p: Problem, r: Row) -> dict:
    d = {"problem": p.label, "env_id": p.env_id, "env_kwargs": p.kw_text, "solver": r.solver, "variant": r.variant,
         "iterations": r.iterations, "stop": r.stop, "repeats": r.repeats, "success": r.success, "basin": r.basin,
         "final_cost": None if r.final_cost is None else f"{r.final_cost:.12g}",
         "basin_optimum": None if r.optimum is None else f"{r.optimum:.12g}",
         "rel_gap": None if r.rel_gap is None else f"{r.rel_gap:.3e}", "notes": " | ".join(r.notes)}
    own = r.final_cost if r.history is not None else None
    for rel in RELS:
        d[f"iters_to_{rel:.0e}_own".replace("e-0", "e-")] = r.to(rel, own)
        d[f"iters_to_{rel:.0e}_opt".replace("e-0", "e-")] = r.to(rel, r.optimum)
    if r.cpu_ms_per_iter is not None:
        d["cpu_ms_per_iter_median"] = f"{r.cpu_ms_per_iter[0]:.4f}"
    for key, s in (("ms_per_iter", r.ms_per_iter), ("solve_ms", r.solve_ms)):
        if s is not None:
            d[f"{key}_median"], d[f"{key}_min"], d[f"{key}_max"] = (f"{v:.4f}" for v in s)
    return d


def write_csv(out: Path, results, bw_rows) -> None:
    with open(out / "solvers.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        w.writeheader()
        for p, rows, cold in results:
            for r in [*rows, *([cold] if cold else [])]:
                w.writerow(csv_row(p, r))
    with open(out / "solvers_backward.csv", "w", newline="") as fh:
        fields = ["implementation", "problems", "threads", "median_ms", "min_ms", "max_ms", "ms_per_problem",
                  "cpu_ms", "calls", "note"]
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in bw_rows:
            w.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})


def evaluate_targets(results, bw_rows) -> list[tuple[str, str, str]]:
    """(target, met / not met, figures)."""
    out = []
    for p, rows, _ in results:
        if not p.benchmark:
            continue
        crocs = [r for r in rows if r.solver.startswith("crocoddyl")]
        if not crocs:
            out.append((f"{p.label}: ILQG ms/iter ≤ crocoddyl with a Python model", "not measured",
                        CROCODDYL_MISSING))
            continue
        lean = min(crocs, key=lambda r: r.ms_per_iter[0])
        for r in rows:
            if r.solver != "ours":
                continue
            ratio = stats(np.array(r.samples) / np.array(lean.samples))
            ok = ratio[0] <= 1.0  # the paired ratio: robust to the shared machine's drifting load
            others = ", ".join(f"{c.variant.split('(')[1][:-1]} {c.solver[10:]} {c.ms_per_iter[0]:.3f}"
                               for c in crocs)
            out.append((f"{p.label}: ours ({r.variant}) ms/iter ≤ crocoddyl with the leanest Python model",
                        "met" if ok else "not met",
                        f"ours {fmt_stats(r.ms_per_iter)} vs {lean.solver} {lean.variant} "
                        f"{fmt_stats(lean.ms_per_iter)} ms; paired ratio ours/crocoddyl {ratio[0]:.2f} "
                        f"({ratio[1]:.2f}–{ratio[2]:.2f}); CPU time per iteration {r.cpu_ms_per_iter[0]:.3f} vs "
                        f"{lean.cpu_ms_per_iter[0]:.3f} ms; all crocoddyl medians: {others}"))
    for p, rows, _ in results:
        for r in rows:
            if r.rel_gap is None:
                continue
            ok = r.rel_gap <= 1e-3
            out.append((f"{p.label}: {r.solver} {r.variant} final J within 0.1 % of the IPOPT optimum of its basin",
                        "met" if ok else "not met",
                        f"J {r.final_cost:.9g}, J* {r.optimum:.9g}, (J−J*)/J* = {r.rel_gap:.2e}"))
    if ca is None:
        out.append(("final J within 0.1 % of the IPOPT optimum of its basin", "not measured", CASADI_MISSING))
    single = next(r for r in bw_rows if r["implementation"] == "gps_agents.lqr.backward_pass")
    out.append(("backward pass, one problem (dX=20, dU=7, T=100) ≤ 3 ms", "met" if single["median_ms"] <= 3 else
                "not met", f"{single['median_ms']:.3f} ms ({single['min_ms']:.3f}–{single['max_ms']:.3f}); CPU "
                f"{single['cpu_ms']:.3f} ms"))
    for r in bw_rows:
        if r["problems"] == 16:
            out.append(("backward pass, batch of 16 ≤ 1 ms per problem",
                        "met" if r["ms_per_problem"] <= 1 else "not met",
                        f"median {r['ms_per_problem']:.3f} ms per problem ({r['median_ms']:.2f} ms per call, "
                        f"{r['min_ms']:.2f}–{r['max_ms']:.2f}; best call {r['min_ms'] / 16:.3f} ms per problem)"))
    return out


def basin_summary(rows, cold) -> str:
    """Which IPOPT optima (basins) the rows ended in."""
    optima: list[tuple[float, list[str]]] = []
    for r in [*rows, *([cold] if cold else [])]:
        if r.optimum is None:
            continue
        for J, names in optima:
            if abs(J - r.optimum) <= 1e-7 * abs(J):
                names.append(f"{r.solver} {r.variant}")
                break
        else:
            optima.append((r.optimum, [f"{r.solver} {r.variant}"]))
    if not optima:
        return "Basins: no IPOPT optimum (casadi missing)."
    far = [f"{r.solver} {r.variant} ends {r.rel_gap:.2%} above it" for r in rows
           if r.rel_gap is not None and r.rel_gap > 1e-3]
    tail = f" Not converged in its basin: {'; '.join(far)} (see the STALL CHECK note)." if far else ""
    if len(optima) == 1:
        return f"Basins: every solver ends in the same basin, IPOPT optimum J* = {optima[0][0]:.9f}.{tail}"
    return "Basins: " + "; ".join(f"J* = {J:.9f}: {', '.join(n)}" for J, n in optima) + "." + tail


def write_markdown(out: Path, results, bw_rows, bw_notes, notes, repeats, bw_calls, total, load_start, load_end,
                   quick) -> None:
    L = ["# Solver benchmark: our iLQR/DDP vs crocoddyl (Python action models) vs CasADi + IPOPT", ""]
    L += ["Made by `scripts/bench_solvers.py` in one run (same machine state):", "", "```", command_line(), "```", ""]
    if quick:
        L += ["**`--quick` run: few repeats, figures are a smoke test only.**", ""]
    L += ["| machine | |", "|---|---|"]
    L += [f"| {k} | {v} |" for k, v in machine_info()]
    if load_start is not None:
        L.append(f"| load average (1/5/15 min) | start {load_start[0]:.2f}/{load_start[1]:.2f}/{load_start[2]:.2f}, "
                 f"end {load_end[0]:.2f}/{load_end[1]:.2f}/{load_end[2]:.2f} |")
    L.append(f"| wall time of the run | {total:.1f} s |")
    L += ["", "## Method", ""]
    L += [
        "- Problems: condition 0, T = 100 (GPS convention: states x_0..x_99, actions u_0..u_99, terminal weights "
        "on t = 99, V_T = 0), from U = 0. Benchmark cases: gps/Pendulum-v0 with `max_torque=None` and "
        "gps/CartPole-v0 with `max_force=None`; the default torque-limited envs are solved by our solver for "
        "the record.",
        f"- Ours: `ilqr(AnalyticModel(env), x0, zeros, ILQROptions(method=m, tol_rel_cost={ILQR_TOL_REL_COST:g}, "
        f"max_iter={ILQR_MAX_ITER}))`, `tol_grad` at its default 1e-4. One warm-up solve first, so numba "
        f"compilation is excluded; then {repeats} timed full solves (wall clock around the whole `ilqr` call, "
        "initial rollout included).",
        f"- crocoddyl {crocoddyl.__version__ if crocoddyl else '(missing)'} C++ `SolverDDP` / `SolverFDDP` with "
        "default settings, `solve(rollout(U=0), U=0, "
        f"{CROC_MAX_ITER}, is_feasible=True)`, timed around rollout + solve, {repeats} timed solves after a "
        "warm-up. 100 Python running models (`crocoddyl.ActionModelAbstract` subclasses over `StateVector`), "
        "one per step t with that step's cost l_t(x, u) = ½Σw_t,i(x_i−x*_i)² + ½r u² (the terminal "
        "weights on t = 99), plus a terminal model with zero cost. *numba* variant: `calc` is one call of a "
        "numba kernel that advances the state with the env's own `jit_step` into `data.xnext` and returns l_t; "
        "`calcDiff` is one numba kernel writing Fx, Fu (closed form, from the env's formulas), Lx and Lu. "
        "*python* variant: the same closed forms in plain Python floats. Both keep numpy views of the Eigen "
        "buffers (no allocation or property look-ups per call); constant Lxx, Luu are set once in `createData`, "
        "Lxu stays 0. crocoddyl's iteration count is that of its callbacks (one per backward pass + line "
        "search).",
        f"- ms/iter = wall time of a full solve / its iterations; median (min–max) over the {repeats} timed solves. "
        "Every solver is warmed up once, then the timed solves of all solvers of a problem are interleaved "
        "round-robin (rotating the order each round), so that they share the machine's noise. The speed target "
        "is judged on the median of the paired ratio ours/crocoddyl over the rounds (the leanest crocoddyl "
        "variant by median); process CPU time per iteration is given too, as it is less sensitive to other "
        "processes.",
        "- *to 1e-3 / 1e-6 (own)*: first iteration whose cost is within that relative distance of the solver's "
        "own final cost; *(opt)*: of the IPOPT optimum of its basin. Times marked ≈ are iterations × median "
        "ms/iter.",
        f"- CasADi {ca.__version__ if ca else '–'} + IPOPT, multiple shooting with X (dX×T) and U (dU×T) as "
        "variables, x_0 = x0 and x_{t+1} = f(x_t, u_t) as equality constraints, the same cost, exact Hessian, "
        f"tol {IPOPT_TOL:g}. The unlimited problems are unconstrained in u (the envs' ±1e4 bounds are never "
        "active); the torque-limited ones get the box. *Basin optimum*: IPOPT warm-started from a solver's "
        "(X, U); J* is our cost of the (X, U) it returns (its one-step dynamics defects are listed in the notes).",
        "- Basin signature: first move direction of the angle, number of velocity reversals, angle range and "
        "final angle (upright = 0).",
        f"- Backward pass: A = I + 0.05·N(0,1), B = 0.1·N(0,1), C = I, random c, f = 0, reg 1e-6, dX=20, dU=7, "
        f"T=100; median (min–max) over {bw_calls} calls after two warm-up calls, in interleaved blocks of 10.",
    ]
    L += [*(f"- **Note:** {n}" for n in notes)]

    L += ["", "## 1–3. Benchmark problems (unlimited torque / force)", ""]
    head = ("| solver | iters (stop) | ms/iter median (min–max) | CPU ms/iter median | solve ms median | final J | "
            "to 1e-3 (own) | to 1e-6 (own) | to 1e-3 (opt) | to 1e-6 (opt) | basin optimum J* | (J−J*)/J* | success | "
            "basin |")
    sep = "|" + "---|" * 14
    for p, rows, cold in results:
        if not p.benchmark:
            continue
        L += [f"### {p.label}: {p.env_id} ({p.kw_text}), x0 = {np.array2string(p.x0, precision=4)}", "", head, sep]
        for r in [*rows, *([cold] if cold else [])]:
            own = r.final_cost if r.history is not None else None
            L.append(f"| {r.solver} {r.variant} | {r.iterations} ({r.stop}) | {fmt_stats(r.ms_per_iter)} | "
                     f"{cpu_median(r)} | {fmt_stats(r.solve_ms, '.1f')} | {r.final_cost:.9f} | {fmt_to(r, 1e-3, own)} | "
                     f"{fmt_to(r, 1e-6, own)} | {fmt_to(r, 1e-3, r.optimum)} | {fmt_to(r, 1e-6, r.optimum)} | "
                     f"{fmt(r.optimum, '.9f')} | {fmt(r.rel_gap, '.2e')} | {r.success} | {r.basin} |")
        L += ["", basin_summary(rows, cold), ""]

    L += ["## Torque-limited envs (for the record; ours only, IPOPT with the box for the optimum)", "",
          "| problem | solver | iters (stop) | ms/iter median (min–max) | CPU ms/iter median | solve ms median | "
          "final J | to 1e-3 (own) | basin optimum J* | (J−J*)/J* | success | basin |", "|" + "---|" * 12]
    for p, rows, cold in results:
        if p.benchmark:
            continue
        for r in [*rows, *([cold] if cold else [])]:
            L.append(f"| {p.label} | {r.solver} {r.variant} | {r.iterations} ({r.stop}) | {fmt_stats(r.ms_per_iter)}"
                     f" | {cpu_median(r)} | {fmt_stats(r.solve_ms, '.1f')} | {r.final_cost:.9f} | "
                     f"{fmt_to(r, 1e-3, r.final_cost if r.history else None)} | {fmt(r.optimum, '.9f')} | "
                     f"{fmt(r.rel_gap, '.2e')} | {r.success} | {r.basin} |")
    L += ["", *(f"- {p.label}: {basin_summary(rows, cold)}" for p, rows, cold in results if not p.benchmark), ""]

    L += ["## 4. LQR backward pass (dX=20, dU=7, T=100)", "",
          "| implementation | problems per call | threads | ms per call median (min–max) | ms per problem "
          "(median; from min) | process CPU ms per call (median) |",
          "|---|---|---|---|---|---|"]
    for r in bw_rows:
        L.append(f"| {r['implementation']} | {r['problems']} | {r['threads']} | {r['median_ms']:.3f} "
                 f"({r['min_ms']:.3f}–{r['max_ms']:.3f}) | {r['ms_per_problem']:.3f}; "
                 f"{r['min_ms'] / r['problems']:.3f} | {r['cpu_ms']:.3f} |")
    L += ["", *(f"- {n}" for n in bw_notes), ""]

    L += ["## 5. Targets", "", "| target | status | figures |", "|---|---|---|"]
    L += [f"| {t} | **{s}** | {f} |" for t, s, f in evaluate_targets(results, bw_rows)]

    L += ["", "## Checks and per-row notes", ""]
    for p, rows, cold in results:
        L.append(f"**{p.label}** ({p.env_id}, {p.kw_text})")
        L += [f"- {c}" for c in p.checks]
        L.append("- cost: W_t, r, x* read from the env's cost derivatives and checked against `env.cost_value` "
                 "on random trajectories")
        for r in [*rows, *([cold] if cold else [])]:
            for n in r.notes:
                L.append(f"- {r.solver} {r.variant}: {n}")
        L.append("")
    (out / "solvers.md").write_text("\n".join(L) + "\n")
