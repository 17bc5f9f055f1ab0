"""LQR-FLM on peg insertion: with the GMM prior, without it, and the ILQG known-model line.

    python scripts/bench_insertion.py --env gps/Insertion2D-v0 --seeds 0 1 2 3 4 --iterations 15
    python scripts/bench_insertion.py --fit-benchmark   # one condition's dynamics fit at dX=26, dU=7
    python scripts/bench_insertion.py --report          # tables and the figure from the runs on disk

Each run writes one CSV per (env, variant, seed) under ``results/insertion/``; runs already on disk are
skipped, so an interrupted benchmark resumes where it stopped. A row per iteration records the env steps,
the episodes per condition so far, the sample cost and success, the deterministic (noise-free) success
of every training condition's controller (evaluated on the env, not counted as training steps), the
per-phase times (sampling, cost expansion, dynamics fit, dual search) and the η search's passes.
``--report`` writes ``results/insertion.md`` and ``results/insertion.png`` (cost and success against env
steps, mean ± std over seeds).
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from common import env_folder_name, iteration_steps

import envs  # noqa: F401  (registers gps/*)
from gps_agents import ILQG, LQRFLM
from gps_agents.evaluation import evaluate_conditions

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "insertion"

#: variant -> (agent class, constructor kwargs); num_samples is per condition per iteration
VARIANTS = {
    "lqr_flm_prior": (LQRFLM, {"num_samples": 5}),  # the defaults: one incremental EM iteration per update
    "lqr_flm_prior_em2": (LQRFLM, {"num_samples": 5, "prior_em_iterations": 2}),
    # the original's prior: EM to convergence (at most 100 iterations) on every tuple of the window
    "lqr_flm_prior_full_em": (LQRFLM, {"num_samples": 5, "prior_em_iterations": 100, "prior_max_points": None}),
    # plain regression, well posed: N > dX + dU (2-D: 21, 3-D: 33)
    "lqr_flm_no_prior": (LQRFLM, {"dynamics_prior": None}),
    # known model: the first iteration runs the initial (zero) plan, the second the converged plan
    "ilqg_known_model": (ILQG, {"num_samples": 1, "max_iter": 200}),
}
FIELDS = ["iteration", "env_steps", "episodes_per_condition", "sample_cost", "sample_success", "det_success_all",
          "det_success", "det_cost", "sample_s", "update_s", "cost_s", "fit_s", "dual_s", "eta_passes", "kl",
          "kl_target", "step_mult"]


def no_prior_samples(env_id: str) -> int:
    env = gym.make(env_id).unwrapped
    return env.state_space.shape[0] + env.action_space.shape[0] + 4


def run(env_id: str, variant: str, seed: int, iterations: int) -> Path:
    """Train one agent, evaluating the deterministic controllers after every iteration."""
    path = OUT / env_folder_name(env_id) / f"{variant}_seed{seed}.csv"
    if path.exists():
        print(f"skip {path.relative_to(ROOT)} (done)")
        return path
    cls, kwargs = VARIANTS[variant]
    kwargs = dict(kwargs)
    if variant == "lqr_flm_no_prior":
        kwargs["num_samples"] = no_prior_samples(env_id)
    agent = cls(env=gym.make(env_id), seed=seed, **kwargs)
    from stable_baselines3.common.logger import configure

    agent.set_logger(configure(None, []))
    M, N = agent.task.num_conditions, agent.num_samples
    rows = []
    started = time.time()
    for it in range(1, iterations + 1):
        agent.learn(iteration_steps(agent), reset_num_timesteps=False, log_interval=0)
        v = dict(agent.logger.name_to_value)
        ev = evaluate_conditions(agent, lambda: gym.make(env_id), list(range(M)), episodes_per_condition=1)
        samples = agent.last_samples
        rows.append({
            "iteration": it, "env_steps": agent.num_timesteps, "episodes_per_condition": it * N,
            "sample_cost": float(samples.total_cost().mean()), "sample_success": float(np.nanmean(samples.success)),
            "det_success_all": float(all(s == 1.0 for s in ev["per_condition_success"])),
            "det_success": json.dumps(ev["per_condition_success"]), "det_cost": ev["cost_mean"],
            "sample_s": v.get("time/sample_s"), "update_s": v.get("time/update_s"), "cost_s": v.get("time/cost_s"),
            "fit_s": v.get("time/fit_s"), "dual_s": v.get("time/dual_s"), "eta_passes": v.get("train/eta_passes"),
            "kl": v.get("train/kl"), "kl_target": v.get("train/kl_target"), "step_mult": v.get("train/step_mult"),
        })
        r = rows[-1]
        print(f"{env_id} {variant} seed {seed} it {it:2d}: det {ev['per_condition_success']} cost {r['det_cost']:.1f} "
              f"update/sample {r['update_s'] / r['sample_s']:.2f} passes {r['eta_passes']}", flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(path)
    print(f"wrote {path.relative_to(ROOT)} ({time.time() - started:.0f} s)")
    return path


# ----------------------------------------------------------------------------- dynamics-fit micro-benchmark
def fit_benchmark(dX: int = 26, dU: int = 7, T: int = 100, N: int = 5, calls: int = 200, seed: int = 0) -> dict:
    """Median times of one condition's dynamics fit at the 3-D insertion's sizes, single-threaded as in LQRFLM.

    Each condition has its own GMM prior, and each iteration LQRFLM runs, per condition, the prior's update
    (EM on the window, which also derives the mixture's evaluation terms) and then the dynamics fit: the
    prior's evaluation at every step, the per-step NIW MAP regression and conditioning, and the initial state.
    The fit's phases are timed alone and together (``fit_ms``, the 5 ms target); the update apart.
    """
    import copy
    import os

    from threadpoolctl import threadpool_limits

    from gps_agents.dynamics import GMMPrior, fit_dynamics
    from gps_agents.dynamics.gmm_prior import mixture_terms

    rng = np.random.default_rng(seed)
    A = np.eye(dX) + 0.05 * rng.standard_normal((dX, dX))
    A *= 0.98 / np.abs(np.linalg.eigvals(A)).max()  # a stable linear system with noise
    B = 0.1 * rng.standard_normal((dX, dU))

    def trajectories(n):
        X, U = np.zeros((n, T, dX)), rng.standard_normal((n, T, dU))
        X[:, 0] = 0.1 * rng.standard_normal((n, dX))
        for t in range(T - 1):
            X[:, t + 1] = X[:, t] @ A.T + U[:, t] @ B.T + 0.01 * rng.standard_normal((n, dX))
        return X, U

    prior = GMMPrior(seed=seed, em_iterations=1, max_points=1000)  # LQRFLM's defaults
    for _ in range(4):  # a full 20-trajectory window, as after four iterations
        prior.update(*trajectories(N))
    X, U = trajectories(N)

    def median_ms(fn, n, setup=None):
        """Medians of n timed calls (after one untimed warm-up call), ``setup`` untimed before each: wall-clock
        ms and this thread's CPU ms (which excludes the time other jobs on the shared cores take)."""
        wall, cpu = [], []
        for i in range(n + 1):
            arg = setup() if setup else None
            started, started_cpu = time.perf_counter(), time.thread_time()
            fn(arg)
            if i:
                wall.append(time.perf_counter() - started)
                cpu.append(time.thread_time() - started_cpu)
        return [float(np.median(wall) * 1e3), float(np.median(cpu) * 1e3)]

    def iteration_fit(_):  # LQRFLM._fit after prior.update
        return fit_dynamics(X, U, prior.eval(X, U), 1e-6, x0_prior=prior.initial_state())

    load_before = os.getloadavg()
    with threadpool_limits(limits=1):
        niw, x0 = prior.eval(X, U), prior.initial_state()
        result = {
            "dims": {"dX": dX, "dU": dU, "T": T, "N": N, "window": len(prior.X), "components": prior.gmm.n_components},
            "calls": calls,
            "prior_eval_ms": median_ms(lambda _: prior.eval(X, U), calls),
            "niw_fit_ms": median_ms(lambda _: fit_dynamics(X, U, niw, 1e-6, x0_prior=x0), calls),
            "fit_ms": median_ms(iteration_fit, calls),
            "mixture_terms_ms": median_ms(lambda _: mixture_terms(prior.gmm), calls),
            # on copies made untimed: the update changes the window and the mixture
            "prior_update_ms": median_ms(lambda p: p.update(X, U), 20, lambda: copy.deepcopy(prior)),
        }
    result["load_average"] = [round(v, 2) for v in (*load_before, *os.getloadavg())]
    (OUT / "fit_benchmark.json").write_text(json.dumps(result, indent=1))
    return result


# ----------------------------------------------------------------------------- report
def load_runs(env_id: str, variant: str) -> list[list[dict]]:
    folder = OUT / env_folder_name(env_id)
    runs = []
    for path in sorted(folder.glob(f"{variant}_seed*.csv")):
        with open(path) as fh:
            runs.append([{k: (json.loads(v) if k == "det_success" else float(v) if v not in ("", "None") else np.nan)
                          for k, v in row.items()} for row in csv.DictReader(fh)])
    return runs


def episodes_to_success(run_rows: list[dict]) -> float:
    """Episodes per condition until every condition's deterministic controller first succeeds (inf: never)."""
    for row in run_rows:
        if row["det_success_all"] == 1.0:
            return row["episodes_per_condition"]
    return np.inf


def fmt_mean_std(values) -> str:
    values = np.asarray(values, dtype=float)
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return "never"
    text = f"{finite.mean():.1f} ± {finite.std():.1f}"
    return text + (f" ({values.size - finite.size} never)" if finite.size < values.size else "")


def report(env_ids: list[str], iteration_targets: dict[str, int]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = ["# LQR-FLM on peg insertion", "", "Made by:", "", "```"]
    lines += [f"python scripts/bench_insertion.py --env {e} --seeds 0 1 2 3 4 --iterations {iteration_targets[e]}"
              for e in env_ids]
    lines += ["python scripts/bench_insertion.py --report", "```", "",
              f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, 2 cores "
              "shared with other jobs; the update/sampling ratios compare two phases of the same process. One "
              "process, runs in sequence; sampling runs on one thread, the update on one per core. 'Success' is the "
              "deterministic (noise-free) controller of every training "
              "condition inserting the peg (the env's `is_success`), evaluated after each iteration; the sample "
              "columns are the noisy training episodes.", "",
              "The `lqr_flm_prior` runs and the fit micro-benchmark were re-made at commit 7413a7e "
              "(--variants lqr_flm_prior; `--fit-benchmark`) with the other jobs on the machine paused (load "
              "average ≈ 1.3, this process's own two threads), after the update became about 1.4× faster: "
              "conditions fitted and solved in threads, one condition at a time, state-only marginals in the η "
              "search, the last step's Laplace estimate reused, no re-validation of the GMM's consumed initial "
              "values. Their episodes to success and final costs came out identical to the earlier runs. The "
              "other variants' runs are older (a 3.6× slower sampler, the slower update), so their ratios are "
              "not comparable with lqr_flm_prior's.", ""]
    fig, axes = plt.subplots(2, len(env_ids), figsize=(6 * len(env_ids), 7), squeeze=False)
    for col, env_id in enumerate(env_ids):
        target = iteration_targets[env_id]
        lines += [f"## {env_id}", "", "| variant | seeds | samples/cond/iter | episodes/cond to success (mean ± std) | "
                  f"seeds succeeding within {target} iterations | final sample success | final det. cost |",
                  "|---|---|---|---|---|---|---|"]
        per_variant = {}
        for variant in VARIANTS:
            runs = load_runs(env_id, variant)
            if not runs:
                continue
            n = runs[0][0]["episodes_per_condition"]
            eps = [episodes_to_success(r) for r in runs]
            per_variant[variant] = eps
            within = sum(1 for e in eps if e <= target * n)
            final_success = np.mean([r[-1]["sample_success"] for r in runs])
            final_cost = np.mean([r[-1]["det_cost"] for r in runs])
            lines.append(f"| {variant} | {len(runs)} | {int(n)} | {fmt_mean_std(eps)} | {within} / {len(runs)} | "
                         f"{final_success:.2f} | {final_cost:.1f} |")
            steps = np.array([[row["env_steps"] for row in r] for r in runs])
            for ax, key, label in ((axes[0, col], "det_cost", "cost (deterministic)"),
                                   (axes[1, col], "det_success", "success rate (deterministic)")):
                if key == "det_success":
                    values = np.array([[np.mean(row[key]) for row in r] for r in runs])
                else:
                    values = np.array([[row[key] for row in r] for r in runs])
                mean, std = values.mean(0), values.std(0)
                low, high = mean - std, mean + std
                if key == "det_success":
                    low, high = np.clip(low, 0, 1), np.clip(high, 0, 1)
                if variant == "ilqg_known_model":  # a reference: the converged plan, drawn across the plot
                    ax.axhline(mean[-1], color="k", linestyle="--", label=f"{variant} (reference)")
                    continue
                ax.plot(steps.mean(0), mean, label=variant)
                ax.fill_between(steps.mean(0), low, high, alpha=0.2)
                ax.set_xscale("log")
                ax.set_xlabel("env steps")
                ax.set_ylabel(label)
                ax.set_title(env_id)
        axes[0, col].legend()
        if "lqr_flm_prior" in per_variant and "lqr_flm_no_prior" in per_variant:
            prior = np.array(per_variant["lqr_flm_prior"], dtype=float)
            none = np.array(per_variant["lqr_flm_no_prior"], dtype=float)
            p, q = np.mean(prior[np.isfinite(prior)]), np.mean(none[np.isfinite(none)]) if np.isfinite(none).any() else np.inf
            bound = " (lower bound: some no-prior runs never succeeded)" if not np.all(np.isfinite(none)) else ""
            lines += ["", f"GMM prior vs none: episodes to success {q:.1f} / {p:.1f} = **{q / p:.1f}×**{bound} "
                      "(target ≥ 4, the paper reports 4–8×)."]
        prior_runs = load_runs(env_id, "lqr_flm_prior")
        if prior_runs:
            rows = [row for r in prior_runs for row in r]
            ratio = np.array([row["update_s"] / row["sample_s"] for row in rows])
            passes = np.array([row["eta_passes"] for row in rows])
            fit = np.array([row["fit_s"] for row in rows]) / len(prior_runs[0][0]["det_success"])
            first = np.median([r[0]["update_s"] / r[0]["sample_s"] for r in prior_runs])
            medians = []
            for v in ("lqr_flm_prior", "lqr_flm_prior_em2", "lqr_flm_prior_full_em"):
                ratios = [row["update_s"] / row["sample_s"] for r in load_runs(env_id, v) for row in r]
                if ratios:
                    medians.append(f"{v} {np.median(ratios):.2f}")
            lines += ["", "Update / sampling time per iteration of each prior variant (median over all iterations "
                      "of all seeds): " + ", ".join(medians) + "."]
            lines += ["", "Compute of LQR-FLM with the prior (all iterations of all seeds):", "",
                      f"- update / sampling time per iteration: median {np.median(ratio):.2f}, mean {ratio.mean():.2f}, "
                      f"max {ratio.max():.2f}; iterations with ratio ≤ 1: {np.mean(ratio <= 1) * 100:.0f}% "
                      f"(the first iteration, whose mixture starts from k-means: {first:.2f})",
                      f"- η search: {passes.mean():.1f} backward/forward passes on average (max {passes.max():.0f})",
                      f"- dynamics fit incl. GMM update per condition: median {np.median(fit) * 1e3:.0f} ms", ""]
    fit_path = OUT / "fit_benchmark.json"
    if fit_path.exists():
        fb = json.loads(fit_path.read_text())
        d = fb["dims"]
        lines += ["## Dynamics fit, one condition (micro-benchmark)", "",
                  f"dX = {d['dX']}, dU = {d['dU']}, T = {d['T']}, N = {d['N']} samples, a {d['window']}-trajectory "
                  f"prior window with {d['components']} components (`python scripts/bench_insertion.py "
                  f"--fit-benchmark`, run with `nice -n 19`; median of {fb['calls']} calls, one thread, as LQRFLM "
                  f"runs it; load average {fb['load_average'][0]:.2f} before, {fb['load_average'][3]:.2f} after, on "
                  "2 shared cores). Each condition has its own prior: per iteration and condition LQRFLM runs the "
                  "prior's update, then the dynamics fit.", "",
                  "| step | wall ms | CPU ms |", "|---|---|---|",
                  "| GMM prior evaluation at the samples (cluster weights and NIW prior at all T−1 steps) | "
                  f"{fb['prior_eval_ms'][0]:.2f} | {fb['prior_eval_ms'][1]:.2f} |",
                  "| NIW fit given the prior (per-step MAP regression + conditioning → F_t, f_t, D_t) | "
                  f"{fb['niw_fit_ms'][0]:.2f} | {fb['niw_fit_ms'][1]:.2f} |",
                  "| **dynamics fit of a condition per iteration** (evaluation + NIW fit + initial state; the target) "
                  f"| **{fb['fit_ms'][0]:.2f}** | **{fb['fit_ms'][1]:.2f}** |",
                  "| GMM prior update (1 warm-started EM iteration on ≤ 1000 tuples, incl. the next row) | "
                  f"{fb['prior_update_ms'][0]:.1f} | {fb['prior_update_ms'][1]:.1f} |",
                  "| … of which the mixture's evaluation terms (whitening blocks, packed moments) | "
                  f"{fb['mixture_terms_ms'][0]:.2f} | {fb['mixture_terms_ms'][1]:.2f} |",
                  "", "Wall-clock times include the time other jobs on the shared cores take from this one; the CPU "
                  "times (this thread's) do not. Target: the dynamics fit ≤ 5 ms per condition: "
                  f"{'met' if fb['fit_ms'][0] <= 5.0 else 'missed'} in wall-clock time, "
                  f"{'met' if fb['fit_ms'][1] <= 5.0 else 'missed'} in CPU time.", ""]
    fig.tight_layout()
    fig.savefig(ROOT / "results" / "insertion.png", dpi=110)
    (ROOT / "results" / "insertion.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", nargs="+", default=["gps/Insertion2D-v0"], help="env ids")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--iterations", type=int, default=15, help="iterations per run")
    parser.add_argument("--report", action="store_true", help="only write the tables and the figure")
    parser.add_argument("--fit-benchmark", action="store_true",
                        help="time one condition's dynamics fit at dX=26, dU=7, T=100 (results/insertion/fit_benchmark.json)")
    args = parser.parse_args(argv)
    targets = {"gps/Insertion2D-v0": 15, "gps/Insertion3D-v0": 20}
    if args.fit_benchmark:
        print(fit_benchmark())
    elif not args.report:
        for env_id in args.env:
            for variant in args.variants:
                seeds = args.seeds[:1] if variant == "ilqg_known_model" else args.seeds  # deterministic
                for seed in seeds:
                    run(env_id, variant, seed, 2 if variant == "ilqg_known_model" else args.iterations)
    done = [e for e in targets if (OUT / env_folder_name(e)).exists()]
    report(done, targets)
    return 0


if __name__ == "__main__":
    sys.exit(main())
