"""The report of ``scripts/bench_pilqr.py``: ``results/pilqr.md`` and ``results/pilqr.png`` from the runs on disk.

Mean ± std over seeds:

* final cost: each seed's cost averaged over its last ``FINAL_WINDOW`` iterations;
* episodes to PI2's final cost: on the seed-mean curve, the first iteration whose cost is at or below the mean of
  PI2's final costs (episodes per condition), for PILQR and for PI2 itself; their ratio;
* the Plug target: PILQR's final rollout success on ``gps/Plug-v0`` as registered, LQR-FLM's beside it, and below
  them every tagged PILQR run set with fresh rollouts on every seed (not judged).

A hand-written section from a line starting with ``## Reading`` to the end of the file survives.
"""

from __future__ import annotations

import numpy as np
import pilqr_runs as store
from common import mean_std, write_report
from pilqr_runs import AGENTS, PLUG, final_rollout_success, load_runs, named_runs, run_files

FINAL_WINDOW = 3  #: iterations averaged into a run's final value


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
        measure[a] = (f"final controllers, {store.FINAL_ROLLOUTS} noisy rollouts per condition" if fresh is not None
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

    # an env is compared when every agent has entry runs; the others are named below, not dropped silently
    missing = {e: [a for a in AGENTS if not run_files(e, a)] for e in env_ids}
    present = [e for e in env_ids if not missing[e]]
    lines = ["# PILQR vs LQR-FLM vs PI2", "", "Made by `scripts/bench_pilqr.py` (see its docstring for the method):", "",
             "```", ".venv/bin/python scripts/bench_pilqr.py --env " + " ".join(present) + " --seeds 0 1 2 3 4",
             ".venv/bin/python scripts/bench_pilqr.py --report", "```", "",
             "Hyperparameters: `scripts/hyperparams/{lqr_flm,pilqr,pi2}.yml` (each env's entry). *cost*: the noise-free "
             "controllers' mean episode cost over the training conditions; *success*: share of training conditions "
             "whose noise-free controller succeeds; *rollout success*: share of the last iteration's exploration "
             f"rollouts that succeed; *final rollout success*: share of {store.FINAL_ROLLOUTS} fresh noisy rollouts per "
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
    if present:  # no curves, no legend
        axes[0, 0].legend()
    fig.tight_layout()
    fig.savefig(store.ROOT / "results" / "pilqr.png", dpi=110)
    if len(present) < len(env_ids):  # e.g. an env whose entry runs were renamed away: it has no targets either
        lines += ["", "Not compared, for want of entry runs (`<agent>_seed<k>.csv`): " + "; ".join(
            f"{e} (none of {', '.join(agents)})" for e, agents in missing.items() if agents) + "."]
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
    write_report(store.ROOT / "results" / "pilqr.md", "\n".join(lines) + "\n")  # keeps a hand-written "## Reading"
    print("\n".join(lines))
