"""Score blind Insertion2D networks on inside positions that chose no variant: a check on tuning to the held-out five.

    python scripts/mdgps_fresh_positions.py --variants gps_net40_decay_wd05_mult1_dual03 lqr_flm_net40_decay --seeds 0 1 2

Every GPS and MDGPS variant of ``results/mdgps_Insertion2D-v0.md`` was picked by its network's success on the same
five held-out positions inside the training square (test:0-4: the centre and the edge midpoints). This script trains
a variant's seeds as ``scripts/bench_mdgps.py`` does (its ``variant_agent``: the same construction and random streams,
the same number of iterations; the bench's evaluations draw nothing from them), so on the machine that made a seed's
CSV it is the same run: each row records whether the final policy KL equals that CSV's last one. Then it scores the
final deterministic network once on each of :data:`FRESH_OFFSETS`, the 16 other points of the 5 × 5 grid of step
0.05 m over the training square (the 4 training corners and the 5 held-out positions left out), and on the five
held-out positions again (which should match the CSV's last evaluation).

One row per (variant, seed) in ``results/mdgps/gps-Insertion2D-v0/fresh_positions.csv``, written as each finishes; a
pair already there is skipped, so an interrupted call resumes. The summary printed at the end (mean ± std over seeds)
goes into the Reading by hand.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time

import gymnasium as gym
import numpy as np
import torch as th
from bench_mdgps import HELD_OUT as BENCH_HELD_OUT
from bench_mdgps import OUT, failed, load_runs, machine, variant_agent
from common import env_folder_name, iteration_steps, mean_std
from mdgps_variants import VARIANTS

from envs.insertion.insertion2d import TEST_OFFSETS, TRAIN_OFFSETS
from gps_agents.evaluation import evaluate_conditions

ENV_ID = "gps/Insertion2D-v0"
HELD_OUT = BENCH_HELD_OUT[ENV_ID]  #: the test:j the bench scores (test:0-4, inside the training square)
#: the 5 x 5 grid over the training square [-0.1, 0.1]^2 (Δx, Δz) [m], without the training positions (its corners)
#: and the held-out ones every variant was scored on (its centre and edge midpoints)
_STEPS = (-0.1, -0.05, 0.0, 0.05, 0.1)
_USED = {tuple(p) for p in np.vstack([TRAIN_OFFSETS, TEST_OFFSETS[HELD_OUT]]).round(10)}
FRESH_OFFSETS = np.array([(dx, dz) for dx in _STEPS for dz in _STEPS if (round(dx, 10), round(dz, 10)) not in _USED])
PATH = OUT / env_folder_name(ENV_ID) / "fresh_positions.csv"
FIELDS = ["variant", "seed", "episodes_per_condition", "fresh_success", "fresh_failed", "heldout_success",
          "csv_heldout_success", "policy_kl", "csv_policy_kl", "same_run", "wall_s", "machine"]


def done_pairs() -> set[tuple[str, int]]:
    if not PATH.exists():
        return set()
    with open(PATH) as fh:
        return {(row["variant"], int(row["seed"])) for row in csv.DictReader(fh)}


def append_row(row: dict) -> None:
    new = not PATH.exists()
    PATH.parent.mkdir(parents=True, exist_ok=True)
    with open(PATH, "a", newline="") as fh:
        writer = csv.DictWriter(fh, FIELDS)
        if new:
            writer.writeheader()
        writer.writerow(row)


def score(variant: str, seed: int, episodes: int) -> dict:
    """Train one seed for ``episodes`` per condition and score its final network (see the module docstring)."""
    th.set_num_threads(1)
    started = time.time()
    agent, env_kwargs, _ = variant_agent(ENV_ID, variant, seed)
    iterations = max(1, episodes // agent.num_samples)
    for _ in range(iterations):
        agent.learn(iteration_steps(agent), reset_num_timesteps=False, log_interval=0)
    fresh = evaluate_conditions(agent, lambda: gym.make(ENV_ID, **env_kwargs, test_offsets=FRESH_OFFSETS),
                                [f"test:{j}" for j in range(len(FRESH_OFFSETS))])
    held = evaluate_conditions(agent, lambda: gym.make(ENV_ID, **env_kwargs), [f"test:{j}" for j in HELD_OUT])
    kl = float(agent.last_update_info.get("train/policy_kl"))
    last = (load_runs(ENV_ID, variant).get(seed) or [None])[-1]  # the bench's CSV of this seed, if any
    same = last is not None and int(last["iteration"]) == iterations and last["policy_kl"] == kl
    return {"variant": variant, "seed": seed, "episodes_per_condition": iterations * agent.num_samples,
            "fresh_success": fresh["success_rate"],
            "fresh_failed": failed(fresh, [f"({dx:g},{dz:g})" for dx, dz in FRESH_OFFSETS]),
            "heldout_success": held["success_rate"], "csv_heldout_success": last["heldout_success"] if last else "",
            "policy_kl": kl, "csv_policy_kl": last["policy_kl"] if last else "", "same_run": same,
            "wall_s": round(time.time() - started, 1), "machine": machine()}


def summary() -> str:
    with open(PATH) as fh:
        rows = list(csv.DictReader(fh))
    lines = ["| variant | seeds | fresh inside positions (16) | held-out five | same run as its CSV |",
             "|---|---|---|---|---|"]
    for variant in dict.fromkeys(row["variant"] for row in rows):
        mine = [row for row in rows if row["variant"] == variant]
        fresh = [float(row["fresh_success"]) for row in mine]
        held = [float(row["heldout_success"]) for row in mine]
        same = sum(row["same_run"] == "True" for row in mine)
        lines.append(f"| {variant} | {len(mine)} | {mean_std(fresh)} | {mean_std(held)} | {same} of {len(mine)} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variants", nargs="+", required=True, choices=list(VARIANTS), metavar="VARIANT")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--episodes", type=int, default=300, help="episodes per training condition (the bench's)")
    args = parser.parse_args(argv)
    done = done_pairs()
    for variant in args.variants:
        for seed in args.seeds:
            if (variant, seed) in done:
                print(f"skip {variant} seed {seed} (done)")
                continue
            row = score(variant, seed, args.episodes)
            append_row(row)
            print(f"{variant} seed {seed}: fresh {row['fresh_success']:.3f} held-out {row['heldout_success']:.3f} "
                  f"(CSV {row['csv_heldout_success']}), same run {row['same_run']} ({row['wall_s']:.0f} s)", flush=True)
    if PATH.exists():
        print(summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
