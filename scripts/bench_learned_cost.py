"""LQR agents on Gymnasium's own MuJoCo tasks, from their rewards alone (the learned quadratic cost).

    python scripts/bench_learned_cost.py --envs Reacher-v5 Pusher-v5 --algos zero lqr_flm pilqr pi2 sac --seeds 0 1 2 3 4
    python scripts/bench_learned_cost.py --report     # results/learned_cost.md and .png from the runs on disk

Gymnasium's ``Reacher-v5`` and ``Pusher-v5`` have no ``cost(X, U)``: LQR-FLM and PILQR fit a quadratic to the
rewards of their samples (``cost="auto"`` picks :class:`gps_agents.learned_cost.LearnedQuadraticCost` there); PI2
needs no cost model; SB3's SAC (its defaults) is the model-free deep-RL line. Every method trains on the same four
conditions, the starts of ``reset(seed=k)`` for k = 0..3 (each its own target or object and goal): the trajectory
agents sample each of them every iteration, with their own default samples per condition (LQR-FLM 5, PILQR and PI2
20, as the original), SAC resets to one of them at random. Every method gets the same env steps, 32 × 4 × 5 × T.
After each iteration (SAC: every 4 × 5 × T steps) it is evaluated without noise once from every condition, off the
training count: the episode's cost (−return) and the final distance the task is about (Reacher: fingertip to target;
Pusher: object to goal). The ``zero`` rows are doing nothing (zero torques) from every condition. One CSV per
(env, method, seed) under ``results/learned_cost/``; runs on disk are skipped, so an interrupted benchmark resumes.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from common import cpu_model, mean_std, package_versions, write_report

from gps_agents import LQRFLM, PI2, PILQR
from gps_agents.evaluation import SeededResets

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "learned_cost"
CONDITIONS = [0, 1, 2, 3]
#: the env-step budget, in LQR-FLM iterations (4 conditions × 5 samples × T steps each)
BUDGET_ITERATIONS = 32
#: env -> the final distance the task is about, from the last observation
TASKS = {
    "Reacher-v5": ("fingertip to target", lambda obs: float(np.linalg.norm(obs[8:10]))),
    "Pusher-v5": ("object to goal", lambda obs: float(np.linalg.norm(obs[17:20] - obs[20:23]))),
}
TRAJECTORY_AGENTS = {"lqr_flm": LQRFLM, "pilqr": PILQR, "pi2": PI2}
ALGOS = [*TRAJECTORY_AGENTS, "sac", "zero"]
FIELDS = ["iteration", "env_steps", "sample_cost", "det_cost", "det_distance", "det_distance_max", "wall_s"]


def evaluate(predict, env_id: str) -> tuple[float, float, float]:
    """Noise-free episodes from every condition: mean cost, mean and largest final distance."""
    distance_of = TASKS[env_id][1]
    env = gym.make(env_id)
    costs, distances = [], []
    for condition in CONDITIONS:
        obs, _ = env.reset(seed=condition)
        state, cost, done = None, 0.0, False
        while not done:
            action, state = predict(obs, state)
            obs, reward, terminated, truncated, _ = env.step(action)
            cost -= float(reward)
            done = terminated or truncated
        costs.append(cost)
        distances.append(distance_of(obs))
    return float(np.mean(costs)), float(np.mean(distances)), float(np.max(distances))


def run(env_id: str, algo: str, seed: int) -> Path:
    """Train one method, evaluating it after every iteration (SAC: every 4 × 5 × T steps); write its CSV."""
    path = OUT / env_id / f"{algo}_seed{seed}.csv"
    if path.exists():
        print(f"skip {path.relative_to(ROOT)} (on disk)")
        return path
    horizon = gym.make(env_id).spec.max_episode_steps
    eval_every = len(CONDITIONS) * 5 * horizon
    budget = BUDGET_ITERATIONS * eval_every
    rows, started = [], time.perf_counter()

    def record(iteration: int, env_steps: int, sample_cost: float, predict) -> None:
        det_cost, distance, distance_max = evaluate(predict, env_id)
        rows.append([iteration, env_steps, sample_cost, det_cost, distance, distance_max,
                     time.perf_counter() - started])
        print(f"{env_id} {algo} seed {seed} it {iteration}: cost {det_cost:.2f}, distance {distance:.4f}", flush=True)

    if algo == "zero":
        record(0, 0, float("nan"), lambda obs, state: (np.zeros(gym.make(env_id).action_space.shape), None))
    elif algo == "sac":
        import torch
        from stable_baselines3 import SAC
        from stable_baselines3.common.callbacks import BaseCallback

        torch.set_num_threads(1)  # one core per run, as the benchmark grid's (far faster with two runs side by side)
        agent = SAC("MlpPolicy", SeededResets(gym.make(env_id), CONDITIONS, seed), seed=seed, device="cpu")

        class EveryIteration(BaseCallback):
            def _on_step(self) -> bool:
                if self.num_timesteps % eval_every == 0:
                    record(self.num_timesteps // eval_every - 1, self.num_timesteps, float("nan"),
                           lambda obs, state: (agent.predict(obs, deterministic=True)[0], None))
                return True

        agent.learn(budget, callback=EveryIteration())
    else:
        agent = TRAJECTORY_AGENTS[algo](env=gym.make(env_id), conditions=CONDITIONS, init="zero", seed=seed)
        per_iteration = len(CONDITIONS) * agent.num_samples * horizon
        if budget % per_iteration:
            raise ValueError(f"{algo}'s iterations of {per_iteration} env steps do not divide the budget {budget}.")
        for iteration in range(budget // per_iteration):
            agent.learn(per_iteration, reset_num_timesteps=False)
            record(iteration, agent.num_timesteps, float(agent.last_samples.total_cost().mean()),
                   lambda obs, state: agent.predict(obs, state=state, deterministic=True))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".part")
    with tmp.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(FIELDS)
        writer.writerows(rows)
    tmp.replace(path)  # a run is on disk whole or not at all
    path.with_suffix(".json").write_text(json.dumps({
        "command": f"python scripts/bench_learned_cost.py --envs {env_id} --algos {algo} --seeds {seed}",
        "machine": cpu_model(), "versions": package_versions()}, indent=1))
    return path


def load_runs(env_id: str, algo: str) -> list[dict[str, np.ndarray]]:
    runs = []
    for path in sorted((OUT / env_id).glob(f"{algo}_seed*.csv")):
        with path.open() as f:
            table = list(csv.DictReader(f))
        runs.append({k: np.array([float(r[k]) for r in table]) for k in FIELDS})
    return runs


def report() -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = ["# Gymnasium's own tasks from rewards alone: the learned quadratic cost", "",
             "Made by `scripts/bench_learned_cost.py` (its docstring has the method); commands:", "", "```",
             "python scripts/bench_learned_cost.py --envs Reacher-v5 Pusher-v5 --algos zero lqr_flm pilqr pi2 sac "
             "--seeds 0 1 2 3 4", "python scripts/bench_learned_cost.py --report", "```", "",
             "Four conditions (the starts of `reset(seed=k)`, k = 0..3); LQR-FLM 5 samples per condition per "
             "iteration, PILQR and PI2 20 (their defaults), SAC resetting to one of the four at random; the same env "
             "steps for all; every method evaluated without noise once from each condition after each iteration "
             "(SAC: every 4 × 5 × T steps). `zero`: zero torques. Mean ± std over seeds.", ""]
    fig, axes = plt.subplots(1, len(TASKS), figsize=(6 * len(TASKS), 4))
    for ax, (env_id, (what, _)) in zip(np.atleast_1d(axes), TASKS.items(), strict=True):
        lines += [f"## {env_id}", "",
                  f"| method | seeds | env steps | final cost | final distance, {what} (m) | largest final distance "
                  f"| cost at a quarter of the steps | wall time per run (s) |", "|---|---|---|---|---|---|---|---|"]
        for algo in ALGOS:
            runs = load_runs(env_id, algo)
            if not runs:
                continue
            steps = runs[0]["env_steps"]
            quarter = int(np.argmin(np.abs(steps - steps[-1] / 4)))
            lines.append(f"| {algo} | {len(runs)} | {int(runs[0]['env_steps'][-1])} | "
                         f"{mean_std([r['det_cost'][-1] for r in runs])} | "
                         f"{mean_std([r['det_distance'][-1] for r in runs])} | "
                         f"{mean_std([r['det_distance_max'][-1] for r in runs])} | "
                         f"{mean_std([r['det_cost'][quarter] for r in runs])} | "
                         f"{mean_std([r['wall_s'][-1] for r in runs], 2)} |")
            cost = np.stack([r["det_cost"] for r in runs])
            if algo == "zero":
                ax.axhline(cost.mean(), color="gray", linestyle="--", label=algo)
                continue
            ax.plot(steps, cost.mean(0), label=algo)
            ax.fill_between(steps, cost.mean(0) - cost.std(0), cost.mean(0) + cost.std(0), alpha=0.2)
        ax.set(title=env_id, xlabel="env steps", ylabel="noise-free episode cost (−return)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
        lines.append("")
    fig.tight_layout()
    fig.savefig(ROOT / "results" / "learned_cost.png", dpi=110)
    write_report(ROOT / "results" / "learned_cost.md", "\n".join(lines) + "\n![cost](learned_cost.png)\n")
    print("wrote results/learned_cost.md and results/learned_cost.png")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--algos", nargs="+", default=ALGOS, choices=ALGOS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--report", action="store_true", help="write the report from the runs on disk")
    args = parser.parse_args(argv)
    if args.report:
        report()
    else:
        for env_id, algo, seed in itertools.product(args.envs, args.algos, args.seeds):
            run(env_id, algo, seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
