"""PILQR against LQR-FLM and PI2: final cost, success and episodes to reach PI2's final cost.

    python scripts/bench_pilqr.py --env gps/PointMassWall-v0 gps/Insertion2D-v0 --seeds 0 1 2 3 4
    python scripts/bench_pilqr.py --report      # tables and the figure from the runs on disk
    python scripts/bench_pilqr.py --env gps/Plug-v0 --agents pilqr --env-kwargs chamfer:0.001 --tag chamfer1mm

Each agent runs with its hyperparameters from ``scripts/hyperparams/<agent>.yml`` (the env's entry; its
``n_timesteps`` is the budget), as ``scripts/train.py`` would. After every iteration the noise-free
controllers of all training conditions are evaluated on the env (one episode each, not counted as
training): *cost* in the report is their mean episode cost, *success* the share of conditions that succeed.
*sample success* is the share of that iteration's exploration rollouts that succeed. One CSV per
(env, agent, seed) under ``results/pilqr/``; finished runs are skipped, so an interrupted benchmark resumes.
At the end of a run the final controllers are also rolled out ``FINAL_ROLLOUTS`` times from each training
condition *with* their exploration noise, drawn as the agent draws it in training (smoothed in time where the
agent's ``smooth_noise`` is on, as LQR-FLM's default), through the training sampler, from a generator seeded
with the run's seed:
the share that succeeds is the *final rollout success*, written beside the CSV as ``<agent>_seed<k>_final.json``
(with the run's env kwargs, iterations and the ``-params`` overrides). Runs with ``--env-kwargs``, ``--iterations`` or
``-params`` (agent constructor arguments over the entry's) need a ``--tag`` and are named ``<agent>_<tag>_seed<k>``;
the report lists them apart from the comparison, and adds a row of the two cost targets for each tag that all three
agents were run under.
It is the success rate at convergence that the Plug target asks for, measured on fresh rollouts of the
controllers that training ends with (the last iteration's samples come from the controllers before it).

Where the runs live and how they are named: :mod:`pilqr_runs`. The report (``results/pilqr.md`` and
``results/pilqr.png``, written after every benchmark and by ``--report``): :mod:`pilqr_report`, whose docstring
gives how each figure is computed.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pilqr_runs as store
from common import ScriptError, StoreDict, add_env_kwargs_arg, check_hyperparams, iteration_steps, make_agent
from pilqr_report import report
from pilqr_runs import AGENTS, TAG, envs_on_disk, final_path, run_path

import envs  # noqa: F401  (registers gps/*)
from gps_agents.evaluation import evaluate_conditions

FIELDS = ["iteration", "env_steps", "episodes_per_condition", "cost", "success", "per_condition_success",
          "sample_cost", "sample_success", "sample_s", "update_s", "residual_ratio", "kl", "step_mult", "cov_trace"]


def final_rollouts(agent, seed: int, noise_scale: float = 1.0) -> dict:
    """Roll the final controllers out FINAL_ROLLOUTS times per training condition with the agent's own exploration
    noise (smoothed in time where the agent smooths it, times ``noise_scale``), through the sampler training uses."""
    from stable_baselines3.common.callbacks import BaseCallback

    from gps_agents.noise import exploration_noise
    from gps_agents.sampling import collect_samples, linear_gaussian_actions

    class Quiet(BaseCallback):
        def _on_step(self) -> bool:
            return True

    task, h = agent.task, agent.hyper
    rng = np.random.default_rng(seed)
    shape = (task.num_conditions, store.FINAL_ROLLOUTS, task.horizon, task.action_dim)

    def draw(size):
        return noise_scale * exploration_noise(rng, size, h["smooth_noise"], h["smooth_noise_var"])

    noise = draw(shape)
    callback = Quiet()
    callback.init_callback(agent)
    samples = collect_samples(agent, linear_gaussian_actions(agent.controllers), noise, callback,
                              redraw=lambda _m: draw(shape[2:]))
    per_condition = np.nanmean(samples.success, axis=1)
    return {"rollouts_per_condition": store.FINAL_ROLLOUTS, "smooth_noise": bool(h["smooth_noise"]),
            "rollout_success": float(per_condition.mean()), "per_condition_success": per_condition.tolist(),
            "cost_mean": float(samples.total_cost().mean())}


def mean_cov_trace(agent) -> float:
    """The controllers' exploration, mean over conditions and steps of tr Σ_t (how far training is from
    convergence: the noisy rollouts' misses shrink with it)."""
    return float(np.trace(agent.controllers.cov, axis1=-2, axis2=-1).mean())


def run(env_id: str, agent_name: str, seed: int, env_overrides: dict | None = None, tag: str | None = None,
        iterations: int | None = None, params: dict | None = None) -> Path:
    """Train one agent on its YAML budget (or ``iterations``), evaluating the noise-free controllers after every
    iteration (``env_overrides``: env kwargs over the entry's; ``params``: agent arguments over the entry's; a run
    with any of the three is written under ``tag``)."""
    path = run_path(env_id, agent_name, seed, tag)
    if path.exists():
        print(f"skip {path.relative_to(store.ROOT)} (done)")
        return path
    agent, budget, env_kwargs, source = make_agent(env_id, agent_name, seed, params, env_overrides)
    iterations = budget if iterations is None else iterations
    M, N = agent.task.num_conditions, agent.num_samples
    print(f"{env_id} {agent_name} seed {seed}: {iterations} iterations of {N} samples ({source}; env kwargs "
          f"{env_kwargs}; params {params or {}})", flush=True)
    rows = []
    started = time.time()
    for it in range(1, iterations + 1):
        agent.learn(iteration_steps(agent), reset_num_timesteps=False, log_interval=0)
        v = {**agent.logger.name_to_value, **agent.last_update_info}
        ev = evaluate_conditions(agent, lambda: gym.make(env_id, **env_kwargs), list(range(M)))
        samples = agent.last_samples
        rows.append({
            "iteration": it, "env_steps": agent.num_timesteps, "episodes_per_condition": it * N,
            "cost": ev["cost_mean"], "success": float(np.mean(ev["per_condition_success"])),
            "per_condition_success": json.dumps(ev["per_condition_success"]),
            "sample_cost": float(samples.total_cost().mean()), "sample_success": float(np.nanmean(samples.success)),
            "sample_s": v.get("time/sample_s"), "update_s": v.get("time/update_s"),
            "residual_ratio": v.get("train/residual_ratio"), "kl": v.get("train/kl"), "step_mult": v.get("train/step_mult"),
            "cov_trace": mean_cov_trace(agent),
        })
        r = rows[-1]
        print(f"  it {it:3d}: cost {r['cost']:9.3f} success {r['success']:.2f} sample success {r['sample_success']:.2f} "
              f"update {r['update_s']:.2f}s sample {r['sample_s']:.2f}s", flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    rollouts = final_rollouts(agent, seed)
    print(f"  final controllers, {store.FINAL_ROLLOUTS} noisy rollouts per condition: success "
          f"{rollouts['rollout_success']:.3f} {rollouts['per_condition_success']}", flush=True)
    # what the run was, for a tag reused by mistake
    rollouts.update(env_kwargs=env_kwargs, iterations=iterations, params=params or {})
    final_path(env_id, agent_name, seed, tag).write_text(json.dumps(rollouts, indent=1) + "\n")
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(path)
    print(f"wrote {path.relative_to(store.ROOT)} ({time.time() - started:.0f} s)", flush=True)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", nargs="+", default=["gps/PointMassWall-v0", "gps/Insertion2D-v0"], help="env ids")
    parser.add_argument("--agents", nargs="+", default=list(AGENTS), choices=list(AGENTS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--report", action="store_true",
                        help="only write the tables and the figure (of every env with runs on disk)")
    add_env_kwargs_arg(parser)
    parser.add_argument("--tag", default=None,
                        help="name the runs <agent>_<tag>_seed<k> (needed with --env-kwargs: such runs stay out of "
                             "the report's tables)")
    parser.add_argument("--iterations", type=int, default=None,
                        help="iterations instead of the entry's budget (needs --tag)")
    parser.add_argument("-params", "--hyperparams", nargs="+", action=StoreDict, default=None, metavar="KEY:VALUE",
                        help="agent constructor arguments over the entry's (needs --tag; policy_kwargs are merged "
                             "into the entry's; the budget stays the entry's env steps, so num_samples changes the "
                             "number of iterations)")
    args = parser.parse_args(argv)
    if (args.env_kwargs or args.iterations or args.hyperparams) and not args.tag:
        parser.error("--env-kwargs, --iterations and -params change the run: give the runs a --tag too, so they do "
                     "not pass for the entry's runs.")
    if args.tag is not None and (not TAG.fullmatch(args.tag) or "seed" in args.tag.lower()):
        parser.error(f"--tag {args.tag!r}: use letters, digits, '.', '_' and '-' only, not starting with one of the "
                     "last three and without 'seed' (the file names end in _seed<k>).")
    if args.iterations is not None and args.iterations < 1:
        parser.error(f"--iterations must be at least 1, got {args.iterations}.")
    for agent in args.agents if args.hyperparams else ():
        try:  # a typo fails here, with the valid keys, not at the first run's constructor call
            check_hyperparams(agent, args.hyperparams, "-params", script_keys={},
                              flag_keys={"n_timesteps": "--iterations", "env_kwargs": "--env-kwargs"})
        except ScriptError as error:
            parser.error(str(error))
    if not args.report:
        for env_id in args.env:
            for seed in args.seeds:
                for agent in args.agents:
                    run(env_id, agent, seed, args.env_kwargs, args.tag, args.iterations, args.hyperparams)
    report(envs_on_disk())  # every env with runs, so a run of one env never drops the others from the report
    return 0


if __name__ == "__main__":
    sys.exit(main())
