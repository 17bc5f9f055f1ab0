"""The project's main job on a default task: train, save, evaluate and plot (``make demo``).

    python scripts/demo.py                                  # LQR-FLM on gps/Insertion2D-v0, 1-2 minutes
    python scripts/demo.py --algo ilqg --env gps/Pendulum-v0 -o /tmp/demo     # ILQG swing-up, seconds

It runs ``scripts/train.py`` (with a progress bar), then ``scripts/evaluate.py`` on the trained agent
(a JSON and a GIF of one episode per training condition) and ``scripts/plot.py``'s learning-curve code
on this run's ``evaluations.npz``, and prints where everything is. Everything goes under the output
folder (default ``demo_output/``), in the run folder ``<out>/<algo>/<env>_<N>/``.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import evaluate
import plot
import train
from common import HelpFormatter, ScriptError, add_algo_env_args, run_cli

DEFAULT_ALGO = "lqr_flm"  # the flagship agent
DEFAULT_ENV = "gps/Insertion2D-v0"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="demo.py",
        description="Train the flagship agent on the default env, save it, evaluate it and plot its learning curve.",
        formatter_class=HelpFormatter,
    )
    add_algo_env_args(parser, algo_default=DEFAULT_ALGO, env_default=DEFAULT_ENV)
    parser.add_argument("-n", "--n-timesteps", type=int, default=None,
                        help="env steps to train for (default: n_timesteps of scripts/hyperparams/<algo>.yml)")
    parser.add_argument("-o", "--output-folder", default="demo_output", help="where to write everything")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument("--eval-episodes", type=int, default=1, help="final evaluation episodes per condition")
    parser.add_argument("--no-video", action="store_true", help="skip the GIF")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def demo(args: argparse.Namespace) -> dict[str, Any]:
    """Train, evaluate and plot; return the paths and the measured numbers."""
    started = time.perf_counter()
    out = Path(args.output_folder)
    train_argv = ["--algo", args.algo, "--env", args.env, "--seed", str(args.seed), "-f", str(out), "-v", "0"]
    if args.n_timesteps is not None:
        train_argv += ["-n", str(args.n_timesteps)]
    if not args.no_progress:
        train_argv.append("-P")
    print(f"[1/3] Training: python scripts/train.py {' '.join(train_argv)}")
    trained = train.main(train_argv)
    run = trained.run_folder

    json_path, gif_path = run / "evaluation.json", run / "episodes.gif"
    eval_argv = ["--algo", args.algo, "--env", args.env, "--path", str(trained.model_path),
                 "-n", str(args.eval_episodes), "--conditions", "train", "--json", str(json_path)]
    if not args.no_video:
        eval_argv += ["--video", str(gif_path)]
    print(f"\n[2/3] Evaluating: python scripts/evaluate.py {' '.join(eval_argv)}")
    result = evaluate.main(eval_argv)

    print("\n[3/3] Plotting the learning curve of this run (evaluations.npz)")
    if trained.evaluations_path is None:
        raise ScriptError(f"{run} has no evaluations.npz, so there is no learning curve to plot.")
    curve = plot.read_eval_curve(run, "cost")
    png_path = plot.plot_curves({args.algo: [curve]}, args.env, "cost", "eval", run / "learning_curve.png",
                                title=f"{args.algo} on {args.env} (seed {trained.config['seed']})", log_y=True)
    wall = time.perf_counter() - started

    rate = result["success_rate"]
    success = "n/a (the env reports no success)" if rate is None or not math.isfinite(rate) else f"{rate:.0%}"
    print(f"\nDemo finished in {wall:.1f} s ({args.algo} on {args.env}, {trained.agent.num_timesteps} env steps).")
    print(f"  agent           {trained.model_path}")
    print(f"  evaluation      {json_path}" + (f"  (video: {gif_path})" if not args.no_video else ""))
    print(f"  learning curve  {png_path}")
    print(f"  success rate    {success} over {result['episodes']} episodes on the training conditions")
    print(f"  mean cost       {result['cost_mean']:.3f} ± {result['cost_std']:.3f}")
    return {"run_folder": run, "model_path": trained.model_path, "json_path": json_path,
            "video_path": None if args.no_video else gif_path, "png_path": png_path,
            "success_rate": rate, "cost_mean": result["cost_mean"], "wall_time_s": wall}


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    return demo(build_parser().parse_args(argv))


if __name__ == "__main__":
    run_cli(main)
