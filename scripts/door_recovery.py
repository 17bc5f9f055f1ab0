"""Does a Door network that has lost a training position get it back with a larger step, other samples or more noise?

    python scripts/door_recovery.py --variant door_pilqr_decay_onpolicy1000_avg_deep --seed 7 --branch-at 2640
    python scripts/door_recovery.py --report    # results/mdgps_Door-v0_recovery.md

Late in a run the Door networks lose a training position and, once that happens after about 2400 episodes per
condition, do not get it back before 3000 (results/mdgps_Door-v0_failures.md). All that while PILQR-MDGPS's step
multiplier sits at the floor of its ``res_percent`` rule, the schedule ``min_step_mult = [0.01, 0.5]`` of the
original's door config (a mean of 0.255 over the horizon): the early time steps, where the arm reaches for the
handle, may move the controllers only 0.01 of ``kl_step`` away from the network's linearisation.

A run retrains one seed of a ``bench_mdgps.py`` variant to ``--branch-at`` episodes per condition (the first
evaluation at which its bench CSV lost the position), saves a resume checkpoint (``save_checkpoint``, under
``logs/door_recovery/``) and continues it to the bench's budget once per branch (``BRANCHES``): ``same`` unchanged,
which must repeat the bench CSV (the check that the branch point is the run's), and the others changed from there
on: the floor of the step multiplier raised, sampling from the controllers again, or a floor on their noise. Each
branch is evaluated as the bench evaluates (``evaluation_row``) into
``results/mdgps/gps-Door-v0/recovery/<variant>_seed<k>_from<E>_<branch>.csv``; a finished branch is skipped.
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
from bench_mdgps import (
    FINAL_WINDOW,
    OUT,
    evaluation_points,
    evaluation_row,
    load_runs,
    machine,
    read_run,
    scored_held_out,
    variant_agent,
    write_rows,
)
from common import episode_states, write_report
from mdgps_variants import VARIANTS

import envs  # noqa: F401  (registers gps/*)
from gps_agents import MDGPS

ENV_ID = "gps/Door-v0"
ROOT = Path(__file__).resolve().parent.parent
RECOVERY_DIR = OUT / "gps-Door-v0" / "recovery"
ANGLES_DIR = RECOVERY_DIR / "angles"
CHECKPOINTS = ROOT / "logs" / "door_recovery"
REPORT = ROOT / "results" / "mdgps_Door-v0_recovery.md"
BUDGET, EVAL_EVERY = 3000, 40  #: the bench's Door budget and evaluation spacing [episodes per condition]
#: each branch's constructor overrides from the branch point on: the floor of PILQR's step multiplier raised 10x at
#: the first time step (0.01 -> 0.1, the last step's 0.5 kept), or to the last step's 0.5 everywhere; sampling from
#: the controllers again (off-policy: their samples no longer follow the network that lost the position); and the
#: floor variant's noise floor on the controllers (``door_pilqr_decay_onpolicy1000_avg_var``'s ``min_action_var``,
#: more exploration to find the handle again)
BRANCHES = {"same": {}, "floor01": {"min_step_mult": [0.1, 0.5]}, "floor05": {"min_step_mult": [0.5, 0.5]},
            "offpolicy": {"sample_on_policy": False, "on_policy_start": 1},
            "noise": {"min_action_var": VARIANTS["door_pilqr_decay_onpolicy1000_avg_var"]["min_action_var"]}}


def branch_path(variant: str, seed: int, at: int, branch: str) -> Path:
    return RECOVERY_DIR / f"{variant}_seed{seed}_from{at}_{branch}.csv"


def branch_point_angles(agent, env: gym.Env) -> list[list]:
    """θ at x_T of one episode from each training condition, acted on by the controllers' mean (u = K_t x + k_t, on
    the Markov state), the fitted network and the running average of its weights (the one evaluated): which of them
    lost the position. :return: rows ``[condition, actor, θ, success]``."""
    actors = {"controllers": None, "fitted network": False, "averaged network": True}
    hinge, unwrapped, rows = env.unwrapped.hinge_index, env.unwrapped, []
    for m in range(agent.task.num_conditions):
        for actor, averaged in actors.items():
            t = iter(range(agent.task.horizon))

            def act(obs, m=m, averaged=averaged, t=t):
                if averaged is None:
                    step = next(t)
                    return agent.controllers.K[m, step] @ unwrapped.state + agent.controllers.k[m, step]
                return agent.policy.mean_actions(obs, averaged=averaged)

            states, _, info = episode_states(env, m, act)
            rows.append([m, actor, round(float(states[-1, hinge]), 4), bool(info["is_success"])])
    return rows


def angles_path(variant: str, seed: int, at: int) -> Path:
    return ANGLES_DIR / f"{variant}_seed{seed}_at{at}.csv"


def run(variant: str, seed: int, at: int, branches=tuple(BRANCHES)) -> None:
    """Train ``variant``'s ``seed`` to ``at`` episodes per condition, then continue it once per branch."""
    th.set_num_threads(1)
    todo = [b for b in branches if not branch_path(variant, seed, at, b).exists()]
    if not todo and angles_path(variant, seed, at).exists():
        print(f"{variant} seed {seed} from {at}: every branch is on disk", flush=True)
        return
    agent, env_kwargs, _ = variant_agent(ENV_ID, variant, seed)
    if at % agent.num_samples or not 0 < at < BUDGET:
        raise SystemExit(f"--branch-at {at} must be a multiple of {agent.num_samples} episodes per condition "
                         f"between 0 and {BUDGET}.")

    def make_env():
        return gym.make(ENV_ID, **env_kwargs)

    checkpoint = CHECKPOINTS / f"{variant}_seed{seed}_at{at}.zip"
    if not checkpoint.exists():
        started = time.time()
        for _ in evaluation_points(agent, at, at):
            pass
        checkpoint.parent.mkdir(parents=True, exist_ok=True)
        agent.save_checkpoint(checkpoint)
        print(f"trained to {at} episodes per condition ({time.time() - started:.0f} s): {checkpoint}", flush=True)
    if not angles_path(variant, seed, at).exists():
        rows = branch_point_angles(MDGPS.resume(checkpoint, env=make_env()), make_env())
        angles_path(variant, seed, at).parent.mkdir(parents=True, exist_ok=True)
        with open(angles_path(variant, seed, at), "w", newline="") as fh:
            csv.writer(fh).writerows([["condition", "actor", "theta", "success"], *rows])
    held_out = scored_held_out(ENV_ID, make_env().unwrapped.num_test_conditions)
    for branch in todo:
        resumed = MDGPS.resume(checkpoint, env=make_env(), **BRANCHES[branch])
        resumed.set_logger(agent.logger)
        print(f"{variant} seed {seed} from {at}, branch {branch} {BRANCHES[branch]}", flush=True)
        path, rows, started, where = branch_path(variant, seed, at, branch), [], time.time(), machine()
        for it in evaluation_points(resumed, BUDGET, EVAL_EVERY, start=at // resumed.num_samples):
            rows.append(evaluation_row(resumed, make_env, it, held_out, started, where))
            write_rows(path.with_suffix(".part"), rows)
        path.with_suffix(".part").replace(path)
        print(f"wrote {path}", flush=True)


# ----------------------------------------------------------------------------- report
def parse_stem(path: Path) -> tuple[str, int, str]:
    """(variant, seed, the rest) of a ``<variant>_seed<k>_<rest>.csv`` written here."""
    variant, rest = path.stem.split("_seed")
    seed, tail = rest.split("_", 1)
    return variant, int(seed), tail


def branch_runs() -> list[tuple[str, int, str, str, Path]]:
    """(variant, seed, ``from<E>``, branch, path) of every branch CSV on disk, in the report's order."""
    order = list(BRANCHES)
    runs = [(variant, seed, *tail.split("_", 1), path)
            for path in RECOVERY_DIR.glob("*.csv") for variant, seed, tail in [parse_stem(path)]]
    return sorted(runs, key=lambda r: (r[0], r[1], r[2], order.index(r[3]) if r[3] in order else len(order)))


def summary(rows: list[dict], bench: dict[int, dict]) -> dict:
    """What a branch shows: evaluations with every training position open, the first one that has them all, the
    final (last 3) success rates, and how many evaluations repeat the bench CSV's success rates."""
    open_all = [r for r in rows if r["train_success"] >= 1 - 1e-9]
    same = sum(1 for r in rows if (b := bench.get(int(r["episodes_per_condition"]))) is not None
               and np.isclose(b["train_success"], r["train_success"]) and np.isclose(b["heldout_success"],
                                                                                    r["heldout_success"]))
    last = rows[-FINAL_WINDOW:]
    return {"evaluations": len(rows), "all_open": len(open_all),
            "first_all_open": int(open_all[0]["episodes_per_condition"]) if open_all else None,
            "final_train": np.mean([r["train_success"] for r in last]),
            "final_held_out": np.mean([r["heldout_success"] for r in last]), "same": same}


def report() -> None:
    lines = ["# Door: does a lost training position come back? (`scripts/door_recovery.py`)", "",
             "Made by `scripts/door_recovery.py --report` (its docstring has the method) from the branch CSVs under "
             "`results/mdgps/gps-Door-v0/recovery/`. Each run is a bench seed retrained to the first evaluation at "
             "which it had lost a training position and continued to 3000 episodes per condition once per branch. "
             "*all open*: evaluations (of the branch's, every 40 episodes per condition) with every training "
             "position open; *final*: the mean of the last 3, training and held-out positions; *repeats bench*: "
             "evaluations whose success rates equal the bench CSV's.", "",
             "| variant | seed | from | branch | all open | first all open | final training | final held-out | "
             "repeats bench |", "|---|---|---|---|---|---|---|---|---|"]
    for variant, seed, at, branch, path in branch_runs():
        s = summary(read_run(path), {int(r["episodes_per_condition"]): r
                                     for r in load_runs(ENV_ID, variant).get(seed, [])})
        lines.append(f"| {variant} | {seed} | {at[4:]} | {branch} {BRANCHES.get(branch, '')} | {s['all_open']} of "
                     f"{s['evaluations']} | {s['first_all_open'] or 'never'} | {s['final_train'] * 4:.2f}/4 | "
                     f"{s['final_held_out'] * 9:.2f}/9 | {s['same']} of {s['evaluations']} |")
    lines += ["", "At the branch point (the checkpoint): θ at x_T from each training position, one deterministic episode "
              "of the controllers' mean, the fitted network and the averaged network (the one evaluated); a failure is "
              "marked ✗.", "", "| variant | seed | at | " + " | ".join(f"position {m}" for m in range(4)) + " |",
              "|---|---|---|" + "---|" * 4]
    for path in sorted(ANGLES_DIR.glob("*.csv"), key=parse_stem):
        variant, seed, at = parse_stem(path)
        with open(path) as fh:
            rows = list(csv.DictReader(fh))
        cells = [" / ".join(f"{r['actor'].split()[0]} {float(r['theta']):.2f}{'' if r['success'] == 'True' else ' ✗'}"
                            for r in rows if int(r["condition"]) == m) for m in range(4)]
        lines.append(f"| {variant} | {seed} | {at[2:]} | " + " | ".join(cells) + " |")
    write_report(REPORT, "\n".join(lines) + "\n")
    print(f"wrote {REPORT}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default="door_pilqr_decay_onpolicy1000_avg_deep")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--branch-at", type=int, help="episodes per condition at which to branch")
    parser.add_argument("--branches", nargs="+", default=list(BRANCHES), choices=list(BRANCHES))
    parser.add_argument("--report", action="store_true", help="write results/mdgps_Door-v0_recovery.md")
    args = parser.parse_args(argv)
    if args.report:
        report()
        return 0
    if args.seed is None or args.branch_at is None:
        parser.error("give --seed and --branch-at (or --report)")
    run(args.variant, args.seed, args.branch_at, tuple(args.branches))
    return 0


if __name__ == "__main__":
    sys.exit(main())
