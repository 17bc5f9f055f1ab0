"""PILQR against LQR-FLM and PI2: final cost, success and episodes to reach PI2's final cost.

    python scripts/bench_pilqr.py --env gps/PointMassWall-v0 gps/Insertion2D-v0 --seeds 0 1 2 3 4
    python scripts/bench_pilqr.py --report      # tables and the figure from the runs on disk
    python scripts/bench_pilqr.py --env gps/Plug-v0 --agents pilqr --env-kwargs chamfer:0.001 --tag chamfer1mm

Each agent runs with its hyperparameters from ``scripts/hyperparams/<agent>.yml`` (the env's entry; its
``n_timesteps`` is the budget), as ``scripts/train.py`` would. After every iteration the noise-free
controllers of all training conditions are evaluated on the env (one episode each, not counted as
training): *cost* below is their mean episode cost, *success* the share of conditions that succeed.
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

Report (``results/pilqr.md``, ``results/pilqr.png``), mean ± std over seeds:
* final cost: each seed's cost averaged over its last 3 iterations;
* episodes to PI2's final cost: on the seed-mean curve, the first iteration whose cost is at or below the
  mean of PI2's final costs (episodes per condition), for PILQR and for PI2 itself; their ratio.

A hand-written section from a line starting with ``## Reading`` to the end of the file survives ``--report``.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from common import (
    ScriptError,
    StoreDict,
    add_env_kwargs_arg,
    check_hyperparams,
    env_folder_name,
    iteration_steps,
    make_agent,
    mean_std,
    write_report,
)

import envs  # noqa: F401  (registers gps/*)
from gps_agents.evaluation import evaluate_conditions

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "pilqr"
AGENTS = ("lqr_flm", "pilqr", "pi2")
FIELDS = ["iteration", "env_steps", "episodes_per_condition", "cost", "success", "per_condition_success",
          "sample_cost", "sample_success", "sample_s", "update_s", "residual_ratio", "kl", "step_mult"]
FINAL_WINDOW = 3
FINAL_ROLLOUTS = 25  #: noisy rollouts of the final controllers per training condition
PLUG = "gps/Plug-v0"  #: the env of the rollout-success target
TAG = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")  #: a --tag: one file-name part, never containing "seed"
RUN_NAME = re.compile(r"(.+)_seed(\d+)")  #: a run CSV's stem: <agent>[_<tag>]_seed<k>


def env_dir(env_id: str) -> Path:
    """The folder of an env's runs."""
    return OUT / env_folder_name(env_id)


def named_runs(env_id: str) -> list[tuple[str, int, Path]]:
    """``(name, seed, CSV)`` of every run of the env, ``name`` being ``<agent>`` or ``<agent>_<tag>``."""
    folder = env_dir(env_id)
    matches = [(RUN_NAME.fullmatch(p.stem), p) for p in folder.glob("*_seed*.csv")] if folder.exists() else []
    return [(m.group(1), int(m.group(2)), p) for m, p in matches if m]


def run_path(env_id: str, agent: str, seed: int, tag: str | None = None) -> Path:
    """The run's CSV; a ``tag`` (a run with other env kwargs or another budget) goes between the agent and the seed,
    which keeps the run out of the report's comparison (it reads ``<agent>_seed<k>.csv``)."""
    name = agent if tag is None else f"{agent}_{tag}"
    return env_dir(env_id) / f"{name}_seed{seed}.csv"


def final_path(env_id: str, agent: str, seed: int, tag: str | None = None) -> Path:
    path = run_path(env_id, agent, seed, tag)
    return path.with_name(f"{path.stem}_final.json")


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
    shape = (task.num_conditions, FINAL_ROLLOUTS, task.horizon, task.action_dim)

    def draw(size):
        return noise_scale * exploration_noise(rng, size, h["smooth_noise"], h["smooth_noise_var"])

    noise = draw(shape)
    callback = Quiet()
    callback.init_callback(agent)
    samples = collect_samples(agent, linear_gaussian_actions(agent.controllers), noise, callback,
                              redraw=lambda _m: draw(shape[2:]))
    per_condition = np.nanmean(samples.success, axis=1)
    return {"rollouts_per_condition": FINAL_ROLLOUTS, "smooth_noise": bool(h["smooth_noise"]),
            "rollout_success": float(per_condition.mean()), "per_condition_success": per_condition.tolist(),
            "cost_mean": float(samples.total_cost().mean())}


def run(env_id: str, agent_name: str, seed: int, env_overrides: dict | None = None, tag: str | None = None,
        iterations: int | None = None, params: dict | None = None) -> Path:
    """Train one agent on its YAML budget (or ``iterations``), evaluating the noise-free controllers after every
    iteration (``env_overrides``: env kwargs over the entry's; ``params``: agent arguments over the entry's; a run
    with any of the three is written under ``tag``)."""
    path = run_path(env_id, agent_name, seed, tag)
    if path.exists():
        print(f"skip {path.relative_to(ROOT)} (done)")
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
        })
        r = rows[-1]
        print(f"  it {it:3d}: cost {r['cost']:9.3f} success {r['success']:.2f} sample success {r['sample_success']:.2f} "
              f"update {r['update_s']:.2f}s sample {r['sample_s']:.2f}s", flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    rollouts = final_rollouts(agent, seed)
    print(f"  final controllers, {FINAL_ROLLOUTS} noisy rollouts per condition: success "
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
    print(f"wrote {path.relative_to(ROOT)} ({time.time() - started:.0f} s)", flush=True)
    return path


# ----------------------------------------------------------------------------- report
def run_files(env_id: str, name: str) -> list[tuple[int, Path]]:
    """``(seed, CSV)`` of every run named ``<name>_seed<k>.csv`` (``name``: an agent, or an agent and its tag), by
    seed."""
    return sorted((seed, p) for run, seed, p in named_runs(env_id) if run == name)


def load_runs(env_id: str, agent: str) -> list[list[dict]]:
    runs = []
    for _, path in run_files(env_id, agent):
        with open(path) as fh:
            runs.append([{k: (json.loads(v) if k == "per_condition_success" else float(v) if v not in ("", "None")
                              else np.nan) for k, v in row.items()} for row in csv.DictReader(fh)])
    return runs


def final_rollout_success(env_id: str, agent: str) -> np.ndarray | None:
    """Each seed's final rollout success, or None unless every seed of the agent on the env has it."""
    paths = [final_path(env_id, agent, k) for k, _ in run_files(env_id, agent)]
    if not paths or not all(p.exists() for p in paths):
        return None
    return np.array([json.loads(p.read_text())["rollout_success"] for p in paths])


def curve(runs: list[list[dict]], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Episodes per condition and the per-seed values ``(seeds, iterations)`` (runs cut to the shortest)."""
    n = min(len(r) for r in runs)
    episodes = np.array([row["episodes_per_condition"] for row in runs[0][:n]])
    return episodes, np.array([[row[key] for row in r[:n]] for r in runs])


def final(values: np.ndarray) -> np.ndarray:
    """Each seed's value averaged over its last iterations."""
    return values[:, -FINAL_WINDOW:].mean(axis=1)


def episodes_to_reach(episodes: np.ndarray, mean_curve: np.ndarray, target: float) -> float:
    hit = np.flatnonzero(mean_curve <= target)
    return float(episodes[hit[0]]) if hit.size else np.inf


def cost_targets(runs: dict[str, list[list[dict]]]) -> tuple[dict, dict, float, float]:
    """The issue's two cost targets for each agent's runs (``load_runs`` of ``<agent>`` or ``<agent>_<tag>``).

    :return: each agent's per-seed final costs, the episodes per condition at which its seed-mean cost curve first
        reaches PI2's mean final cost (inf if never), PI2's episodes over PILQR's (0 if PILQR never gets there), and
        that target cost.
    """
    target = float(final(curve(runs["pi2"], "cost")[1]).mean())
    finals, reach = {}, {}
    for agent in AGENTS:
        episodes, cost = curve(runs[agent], "cost")
        finals[agent] = final(cost)
        reach[agent] = episodes_to_reach(episodes, cost.mean(0), target)
    ratio = reach["pi2"] / reach["pilqr"] if np.isfinite(reach["pilqr"]) and reach["pilqr"] > 0 else 0.0
    return finals, reach, ratio, target


def tagged_groups(env_id: str) -> list[str]:
    """The names ``<agent>_<tag>`` of the env's runs made with a ``--tag`` (or renamed so), in name order."""
    names = {name for name, _, _ in named_runs(env_id)}
    return sorted(n for n in names if n not in AGENTS and any(n.startswith(f"{a}_") for a in AGENTS))


def tags_of(env_id: str, agent: str) -> list[str]:
    """The tags ``<tag>`` of the env's runs named ``<agent>_<tag>``, in name order."""
    return [n[len(agent) + 1:] for n in tagged_groups(env_id) if n.startswith(f"{agent}_")]


def tagged_runs_table(env_ids: list[str]) -> list[str]:
    """Lines of a table of the runs outside the comparison (other budgets or env kwargs: see the Reading)."""
    rows = []
    for env_id in env_ids:
        for name in tagged_groups(env_id):
            runs = load_runs(env_id, name)
            episodes, cost = curve(runs, "cost")
            fresh = final_rollout_success(env_id, name)
            seeds = "–" if fresh is None else f"{mean_std(fresh)} ({per_seed(fresh)})"
            rows.append(f"| {env_id} | {name} | {len(runs)} | {episodes[-1]:.0f} | {mean_std(final(cost))} | "
                        f"{mean_std(final(curve(runs, 'success')[1]))} | {seeds} |")
    if not rows:
        return []
    return ["", "Runs outside the comparison above (another budget or other env kwargs; the Reading says which):", "",
            "| env | runs | seeds | episodes/cond | final cost | final success | final rollout success (per seed) |",
            "|---|---|---|---|---|---|---|", *rows]


def per_seed(values: np.ndarray) -> str:
    """Per-seed values as the tables list them: ``0.93, 0.84, …``."""
    return ", ".join(f"{v:.2f}" for v in values)


def plug_rollout_rows() -> list[str]:
    """Lines of the Plug target's table: PILQR's rollout success at convergence, LQR-FLM's beside it.

    The entry runs (the task as registered) are judged against the target: their final controllers' fresh noisy
    rollouts where every seed has them, else the last iteration's samples. Below them, each tagged PILQR run set with
    fresh rollouts on every seed (another socket, budget or setting: the Reading says which), with LQR-FLM's under the
    same tag where it was run; they are not the entries' runs, so they get no met / not met.
    """
    rollout, measure = {}, {}
    for a in ("pilqr", "lqr_flm"):
        fresh = final_rollout_success(PLUG, a)
        rollout[a] = fresh if fresh is not None else curve(load_runs(PLUG, a), "sample_success")[1][:, -1]
        measure[a] = (f"final controllers, {FINAL_ROLLOUTS} noisy rollouts per condition" if fresh is not None
                      else "last iteration's rollouts")
    met = bool(np.all(rollout["pilqr"] == 1.0))
    lines = ["", "| Plug: PILQR's rollout success at convergence is 100 % | LQR-FLM beside it |", "|---|---|",
             f"| {'**met**' if met else '**not met**'}: {mean_std(rollout['pilqr'])} (per seed "
             f"{per_seed(rollout['pilqr'])}; {measure['pilqr']}) | {mean_std(rollout['lqr_flm'])} (per seed "
             f"{per_seed(rollout['lqr_flm'])}; {measure['lqr_flm']}) |"]
    for tag in tags_of(PLUG, "pilqr"):
        fresh = final_rollout_success(PLUG, f"pilqr_{tag}")
        if fresh is None:
            continue
        beside = final_rollout_success(PLUG, f"lqr_flm_{tag}")
        at_100 = int(np.sum(fresh == 1.0))
        lines.append(f"| `{tag}` runs: {mean_std(fresh)} (per seed {per_seed(fresh)}; "
                     f"{at_100} of {len(fresh)} seeds at 100 %) | " +
                     ("–" if beside is None else f"{mean_std(beside)} (per seed {per_seed(beside)})") + " |")
    if len(lines) > 4:
        lines += ["", "The first row is the task as registered with the entries' settings, the one the target is "
                  "judged on. The rows under it are runs under a `--tag` (another socket, budget or setting: the "
                  "Reading says which), given as figures and not judged."]
    return lines


def report(env_ids: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    present = [e for e in env_ids if all(load_runs(e, a) for a in AGENTS)]
    lines = ["# PILQR vs LQR-FLM vs PI2", "", "Made by `scripts/bench_pilqr.py` (see its docstring for the method):", "",
             "```", ".venv/bin/python scripts/bench_pilqr.py --env " + " ".join(present) + " --seeds 0 1 2 3 4",
             ".venv/bin/python scripts/bench_pilqr.py --report", "```", "",
             "Hyperparameters: `scripts/hyperparams/{lqr_flm,pilqr,pi2}.yml` (each env's entry). *cost*: the noise-free "
             "controllers' mean episode cost over the training conditions; *success*: share of training conditions "
             "whose noise-free controller succeeds; *rollout success*: share of the last iteration's exploration "
             f"rollouts that succeed; *final rollout success*: share of {FINAL_ROLLOUTS} fresh noisy rollouts per "
             "condition of the final controllers that succeed (– for runs made before it was measured). "
             "Mean ± std over seeds.", "",
             "| env | agent | seeds | episodes/cond | final cost | final success | rollout success (last it.) | "
             "final rollout success | episodes/cond to PI2's final cost |", "|---|---|---|---|---|---|---|---|---|"]
    targets = []
    fig, axes = plt.subplots(2, max(1, len(present)), figsize=(5 * max(1, len(present)), 7), squeeze=False)
    for col, env_id in enumerate(present):
        runs = {a: load_runs(env_id, a) for a in AGENTS}
        finals, reach, ratio, target = cost_targets(runs)
        for agent in AGENTS:
            episodes, cost = curve(runs[agent], "cost")
            _, success = curve(runs[agent], "success")
            _, rollout = curve(runs[agent], "sample_success")
            reach_text = "never" if not np.isfinite(reach[agent]) else f"{reach[agent]:.0f}"
            fresh = final_rollout_success(env_id, agent)
            lines.append(f"| {env_id} | {agent} | {len(runs[agent])} | {episodes[-1]:.0f} | {mean_std(finals[agent])} | "
                         f"{mean_std(final(success))} | {mean_std(rollout[:, -1])} | "
                         f"{mean_std(fresh) if fresh is not None else '–'} | {reach_text} |")
            for row, (values, label) in enumerate(((cost, "cost"), (success, "success (noise-free, share of conditions)"))):
                ax = axes[row, col]
                m, s = values.mean(0), values.std(0)
                ax.plot(episodes, m, label=agent)
                ax.fill_between(episodes, m - s, m + s, alpha=0.2)
                ax.set_xscale("log")
                ax.set_xlabel("episodes per condition")
                ax.set_ylabel(label)
                if row == 0:
                    ax.set_title(env_id)
                    ax.axhline(target, color="gray", lw=0.8, ls="--")
        targets.append((env_id, finals, reach, ratio, target))
        # the same targets on a changed task, where all three agents were run on it under one tag
        for tag in tags_of(env_id, "pi2"):
            tag_runs = {a: load_runs(env_id, f"{a}_{tag}") for a in AGENTS}
            if all(tag_runs.values()):
                targets.append((f"{env_id} (`{tag}` runs)", *cost_targets(tag_runs)))
    axes[0, 0].legend()
    fig.tight_layout()
    fig.savefig(ROOT / "results" / "pilqr.png", dpi=110)
    lines += ["", "## Targets", "", "| env | PILQR final cost ≤ LQR-FLM's | PILQR reaches PI2's final cost with ≥ 5× fewer "
              "episodes |", "|---|---|---|"]
    for env_id, finals, reach, ratio, target in targets:
        better = finals["pilqr"].mean() <= finals["lqr_flm"].mean()
        lines.append(f"| {env_id} | {'**met**' if better else '**not met**'}: {finals['pilqr'].mean():.4g} vs "
                     f"{finals['lqr_flm'].mean():.4g} | {'**met**' if ratio >= 5 else '**not met**'}: target {target:.4g}; "
                     f"PI2 {reach['pi2']:.0f}, PILQR {reach['pilqr']:.0f} episodes/cond → {ratio:.1f}× |")
    if PLUG in present:
        lines += plug_rollout_rows()
    lines += ["", "PI2's final cost is what it reaches within its budget (the episodes/cond column), not a converged "
              "value: on these machines 5 seeds × 4 envs of PI2 took most of the session."]
    lines += tagged_runs_table(env_ids)
    write_report(ROOT / "results" / "pilqr.md", "\n".join(lines) + "\n")  # keeps a hand-written "## Reading"
    print("\n".join(lines))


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


def envs_on_disk() -> list[str]:
    """The env ids with runs under ``results/pilqr/``: the issue's four in their report order, then any other."""
    order = ["gps/PointMassWall-v0", "gps/Insertion2D-v0", "gps/Plug-v0", "gps/Pusher-v0"]
    dirs = [d for d in OUT.iterdir() if d.is_dir() and any(d.glob("*.csv"))] if OUT.exists() else []
    # run_path writes "gps/X" as "gps-X"; other ids keep their name
    found = {"gps/" + d.name[4:] if d.name.startswith("gps-") else d.name for d in dirs}
    return sorted(found, key=lambda e: (order.index(e) if e in order else len(order), e))


if __name__ == "__main__":
    sys.exit(main())
