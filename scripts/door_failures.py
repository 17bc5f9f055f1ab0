"""How the Door networks fail: the final hinge angle per condition, and what other ways of counting would say.

    python scripts/door_failures.py --variant door_pilqr_decay_onpolicy1000_avg --seeds 10 11
    python scripts/door_failures.py --report    # results/mdgps_Door-v0_failures.md

A run retrains one seed of a ``bench_mdgps.py`` variant (the same code path, so on the machine that made the
variant's CSV it repeats it, which the run checks evaluation by evaluation) and, every ``--eval-every`` episodes per
condition, records the hinge angle θ at the end of one episode of the deterministic network from each training
and held-out condition: ``results/mdgps/gps-Door-v0/hinge/<variant>_seed<k>.csv``. The success rule is θ < −1 rad
on x_{T−1}, the state the last action is applied in; θ here is one step later, at x_T, so a door that crosses −1 rad
in the last step counts as open here and not in the bench CSV (the check's few disagreements on one machine are
such borderline cases). A failure is a *miss* when the door barely moved (θ > ``MISS_ANGLE``: the hook never pulled
it) and *short* otherwise (the door moved but stopped before 1 rad, or slipped off the hook).

The report reads the bench CSVs of the variants in ``VARIANTS`` and the hinge CSVs on disk. Per seed it counts the
target (every training position and ≥ 80 % of the 9 held-out ones) three ways, all on the deterministic network:

* *final*: the bench's rule, the mean of the last 3 evaluations;
* *best by training cost*: the one evaluation with the least mean cost on the training conditions, the network that
  SB3's ``EvalCallback`` (eval env on the training conditions) would keep as its best model; nothing held out is
  used to pick it;
* *inside only*: final, with the held-out part counted on the 5 positions inside the training square (test:0–4), as
  Insertion2D's target is; needs the runs that log their failed conditions.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from bench_mdgps import FINAL_WINDOW, OUT, THRESHOLDS, evaluation_points, load_runs, variant_agent
from common import episode_states, write_report

import envs  # noqa: F401  (registers gps/*)

ENV_ID = "gps/Door-v0"
ROOT = Path(__file__).resolve().parent.parent
HINGE_DIR = OUT / "gps-Door-v0" / "hinge"
REPORT = ROOT / "results" / "mdgps_Door-v0_failures.md"
#: the variants the report counts (the best ones, with 13 seeds each), where they have runs
VARIANTS = ("door_pilqr_decay_onpolicy1000_avg", "door_pilqr_decay_onpolicy1000_avg_var",
            "door_pilqr_decay_onpolicy1000_avg_deep")
INSIDE = frozenset(range(5))  #: test:0-4 lie inside the training square, test:5-8 beyond it
MISS_ANGLE = -0.5  #: a failure with θ above this is a miss (the door barely moved), below it short


def final_angles(agent, env: gym.Env, conditions) -> list[float]:
    """θ at x_T, the end of one episode of the deterministic network, from each condition."""
    hinge = env.unwrapped.hinge_index

    def act(obs):
        return agent.predict(obs, deterministic=True)[0]

    return [float(episode_states(env, c, act)[0][-1, hinge]) for c in conditions]


def hinge_path(variant: str, seed: int) -> Path:
    return HINGE_DIR / f"{variant}_seed{seed}.csv"


def run(variant: str, seed: int, episodes: int, eval_every: int) -> Path:
    """Retrain ``variant`` with ``seed`` and write the final hinge angles at every evaluation (see the module)."""
    th.set_num_threads(1)
    agent, env_kwargs, _ = variant_agent(ENV_ID, variant, seed)
    env = gym.make(ENV_ID, **env_kwargs)
    M, N = agent.task.num_conditions, agent.num_samples
    conditions = list(range(M)) + [f"test:{j}" for j in range(env.unwrapped.num_test_conditions)]
    path = hinge_path(variant, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    started, rows = time.time(), []
    for it in evaluation_points(agent, episodes, eval_every):  # bench_mdgps.run's schedule
        rows.append([it * N, *final_angles(agent, env, conditions)])
        print(f"  {it * N} episodes/cond: " + " ".join(f"{x:.2f}" for x in rows[-1][1:]), flush=True)
        with open(path.with_suffix(".part"), "w", newline="") as fh:  # a finished run only under its own name
            writer = csv.writer(fh)
            writer.writerow(["episodes_per_condition", *map(str, conditions)])
            writer.writerows(rows)
    path.with_suffix(".part").replace(path)
    same, compared = agreement(variant, seed, *load_hinge(variant, seed), env.unwrapped.success_angle)
    print(f"wrote {path.relative_to(ROOT)} ({time.time() - started:.0f} s); successes agree with the bench CSV at "
          f"{same} of {compared} evaluations", flush=True)
    return path


def load_hinge(variant: str, seed: int) -> tuple[list[str], np.ndarray]:
    """The condition labels and the ``(evaluations, 1 + conditions)`` array of a hinge CSV."""
    with open(hinge_path(variant, seed)) as fh:
        header, *rows = list(csv.reader(fh))
    return header[1:], np.asarray(rows, dtype=np.float64)


def agreement(variant: str, seed: int, labels: list[str], table: np.ndarray, success_angle: float) -> tuple[int, int]:
    """At how many of the evaluations both runs made the hinge angles (``load_hinge``'s) give the bench CSV's success
    rates."""
    bench = {int(r["episodes_per_condition"]): r for r in load_runs(ENV_ID, variant).get(seed, [])}
    train = np.array([not label.startswith("test:") for label in labels])
    same = compared = 0
    for row in table:
        r = bench.get(int(row[0]))
        if r is None:
            continue
        success = row[1:] < -success_angle
        compared += 1
        same += bool(np.isclose(success[train].mean(), r["train_success"])
                     and np.isclose(success[~train].mean(), r["heldout_success"]))
    return same, compared


def meets(train: float, held_out: float, threshold: float) -> bool:
    return train >= 1 - 1e-9 and held_out >= threshold - 1e-9


def inside_success(row: dict) -> float | None:
    """Success on the inside held-out positions at one evaluation (``None`` for runs without the failed list)."""
    failed = row.get("heldout_failed")
    if failed is None:
        return None
    return 1 - len({int(j) for j in failed.split()} & INSIDE) / len(INSIDE)


def seed_counts(rows: list[dict], threshold: float) -> dict[str, object]:
    """One seed's target three ways (see the module): each a (met, text) pair; inside only is ``None`` unlogged."""
    last = rows[-FINAL_WINDOW:]
    train = float(np.mean([r["train_success"] for r in last]))
    held = float(np.mean([r["heldout_success"] for r in last]))
    best = min(rows, key=lambda r: r["train_cost"])
    out = {"final": (meets(train, held, threshold), f"{train * 4:.2f}/4, {held * 9:.2f}/9"),
           "best": (meets(best["train_success"], best["heldout_success"], threshold),
                    f"{best['train_success'] * 4:.0f}/4, {best['heldout_success'] * 9:.0f}/9 at "
                    f"{best['episodes_per_condition']:.0f}"),
           "inside": None}
    inside = [inside_success(r) for r in last]
    if None not in inside:
        out["inside"] = (meets(train, float(np.mean(inside)), threshold),
                         f"{train * 4:.2f}/4, {np.mean(inside) * 5:.2f}/5")
    return out


def failure_kinds(labels: list[str], table: np.ndarray, after: float, success_angle: float) -> list[str]:
    """Per condition of a hinge CSV (``load_hinge``'s) that fails after ``after`` episodes per condition: how often, as
    misses and short, and its median θ."""
    late = table[table[:, 0] > after, 1:]
    out = []
    for i, label in enumerate(labels):
        theta = late[:, i]
        fail = theta >= -success_angle
        if fail.any():
            miss = int((theta[fail] > MISS_ANGLE).sum())
            name = label if label.startswith("test:") else f"training {label}"
            out.append(f"{name}: {int(fail.sum())}/{len(theta)} ({miss} misses, {int(fail.sum()) - miss} short; "
                       f"median θ {np.median(theta):.2f}, of the failures {np.median(theta[fail]):.2f})")
    return out


def report() -> None:
    threshold = THRESHOLDS[ENV_ID]
    success_angle = gym.make(ENV_ID).unwrapped.success_angle
    lines = ["# How the Door networks fail (`scripts/door_failures.py`)", "",
             "Made by `scripts/door_failures.py --report` (its docstring has the method) from the bench CSVs under "
             "`results/mdgps/gps-Door-v0/` and the hinge CSVs under `results/mdgps/gps-Door-v0/hinge/`. The target: "
             f"every training position and ≥ {threshold:.0%} of the 9 held-out ones, counted three ways.", "",
             "## The target counted three ways", "",
             "| variant | seeds | final (the bench's rule) | best by training cost (EvalCallback) | inside only |",
             "|---|---|---|---|---|"]
    per_seed = []
    for variant in VARIANTS:
        runs = load_runs(ENV_ID, variant)
        if not runs:
            continue
        counts = {seed: seed_counts(rows, threshold) for seed, rows in runs.items()}
        cells = []
        for way in ("final", "best", "inside"):
            done = [c[way][0] for c in counts.values() if c[way] is not None]
            misses = [str(s) for s, c in counts.items() if c[way] is not None and not c[way][0]]
            cells.append(f"{sum(done)} of {len(done)}" + (f" (misses {', '.join(misses)})" if misses else ""))
        lines.append(f"| {variant} | {len(runs)} | " + " | ".join(cells) + " |")
        for seed, c in counts.items():
            inside = "–" if c["inside"] is None else f"{c['inside'][1]}{'' if c['inside'][0] else ' **miss**'}"
            per_seed.append(f"| {variant} | {seed} | {c['final'][1]}{'' if c['final'][0] else ' **miss**'} | "
                            f"{c['best'][1]}{'' if c['best'][0] else ' **miss**'} | {inside} |")
    lines += ["", "Per seed (training / held-out positions; best: at that many episodes per condition; inside: of the "
              "5 inside positions):", "", "| variant | seed | final | best by training cost | inside only |",
              "|---|---|---|---|---|", *per_seed, "", "## How the failures look (hinge CSVs)", "",
              f"Conditions failing after 2000 episodes per condition; a miss ends with θ > {MISS_ANGLE} rad (the door "
              "barely moved), short between that and the success angle. *agree*: evaluations whose hinge angles give "
              "the bench CSV's success rates (θ is read at x_T, the rule at x_{T−1}: a door crossing −1 rad in the last "
              "step disagrees). A rerun on the machine and code that made the bench CSV repeats it; "
              "after a change in the last bits (another machine, or the variance floor's rounding since 9193b6a) a "
              "Door run parts within a few iterations and is a fresh sample of the same training.", ""]
    for path in sorted(HINGE_DIR.glob("*_seed*.csv")):
        variant, seed = path.stem.rsplit("_seed", 1)
        labels, table = load_hinge(variant, int(seed))
        same, compared = agreement(variant, int(seed), labels, table, success_angle)
        kinds = failure_kinds(labels, table, 2000, success_angle)
        near = [not label.startswith("test:") or int(label[5:]) in INSIDE for label in labels]
        theta = table[table[:, 0] > 2000][:, 1:][:, near]
        lines.append(f"* `{variant}` seed {seed} (agree {same} of {compared}): training and inside positions after "
                     f"2000 at median θ {np.median(theta):.2f}, shallowest {theta.max():.2f}. Failing: "
                     + ("; ".join(kinds) or "none"))
    write_report(REPORT, "\n".join(lines) + "\n")
    print(f"wrote {REPORT.relative_to(ROOT)}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variant", default=VARIANTS[0], help="a bench_mdgps.py variant")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--episodes", type=int, default=3000, help="episodes per training condition")
    parser.add_argument("--eval-every", type=int, default=40, help="episodes per condition between evaluations")
    parser.add_argument("--report", action="store_true", help="write the report from the CSVs on disk")
    args = parser.parse_args(argv)
    if args.report:
        report()
        return 0
    for seed in args.seeds:
        run(args.variant, seed, args.episodes, args.eval_every)
    return 0


if __name__ == "__main__":
    sys.exit(main())
