"""How much noise PILQR's 80-iteration Plug controllers take (before the convergence phase), and what training on does.

    python scripts/plug_margin.py --seed 1        # results/pilqr/gps-Plug-v0/pilqr_seed1_margin.json

Trains PILQR on ``gps/Plug-v0`` with its ``scripts/hyperparams/pilqr.yml`` entry for 80 iterations without the
convergence phase (``converge_after=None``), exactly as ``scripts/bench_pilqr.py`` did before the entry took the phase
on, so the run is that benchmark's ``it80`` run of the same seed. It then measures two things.

* **Noise margin.** It redraws the final rollouts (:func:`bench_pilqr.final_rollouts`, 25 per training condition,
  the run's seed) with the exploration noise scaled by each ``--scales`` factor. Scale 1 is the benchmark's *final
  rollout success*.
* **Training on.** It trains ``--extend`` more iterations and redraws the scale-1 rollouts every
  ``--check-every``. Each check rolls out a reloaded copy of the agent, so the training run itself is not
  disturbed. It also records the mean trace of Σ_t.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
from bench_pilqr import final_rollouts, mean_cov_trace
from common import env_folder_name, iteration_steps, make_agent
from pilqr_runs import OUT

import envs  # noqa: F401  (registers gps/*)

ENV_ID = "gps/Plug-v0"
MARGIN_ITERATIONS = 80  #: the budget the diagnosis is of


def rollouts_of_copy(agent, seed: int, noise_scale: float, workdir: Path) -> dict:
    """final_rollouts on a saved and reloaded copy, so that the agent being trained is left as it was."""
    path = workdir / "copy.zip"
    agent.save(path)
    return final_rollouts(type(agent).load(path, env=gym.make(ENV_ID)), seed, noise_scale)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--scales", nargs="+", type=float, default=[0.0, 0.1, 0.3, 1.0, 3.0])
    parser.add_argument("--extend", type=int, default=80, help="iterations trained on after the 80")
    parser.add_argument("--check-every", type=int, default=20)
    args = parser.parse_args(argv)
    # the diagnosis is of the 80-iteration entry without the convergence phase (the runs tagged it80), the run the
    # Reading's noise-margin table measured; the entry now goes on with the phase to 160
    agent, _, _, _ = make_agent(ENV_ID, "pilqr", args.seed, {"converge_after": None})
    iterations = MARGIN_ITERATIONS
    per_iteration = iteration_steps(agent)
    for _ in range(iterations):  # as bench_pilqr.run: one learn call per iteration
        agent.learn(per_iteration, reset_num_timesteps=False, log_interval=0)
    result = {"env": ENV_ID, "seed": args.seed, "iterations": iterations, "noise_scales": {}, "training_on": []}
    with tempfile.TemporaryDirectory() as tmp:
        for scale in args.scales:
            r = rollouts_of_copy(agent, args.seed, scale, Path(tmp))
            result["noise_scales"][str(scale)] = r
            print(f"iteration {iterations}, noise x{scale:g}: success {r['rollout_success']:.2f} "
                  f"{r['per_condition_success']}", flush=True)
        for it in range(iterations + 1, iterations + args.extend + 1):
            agent.learn(per_iteration, reset_num_timesteps=False, log_interval=0)
            if (it - iterations) % args.check_every == 0:
                r = rollouts_of_copy(agent, args.seed, 1.0, Path(tmp))
                r.update(iteration=it, cov_trace=mean_cov_trace(agent))
                result["training_on"].append(r)
                print(f"iteration {it}: mean trace Σ {r['cov_trace']:.2e}, success {r['rollout_success']:.2f} "
                      f"{r['per_condition_success']}", flush=True)
    path = OUT / env_folder_name(ENV_ID) / f"pilqr_seed{args.seed}_margin.json"
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
