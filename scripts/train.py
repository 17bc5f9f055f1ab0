"""Train an agent and write an RL-Zoo-style run folder.

    python scripts/train.py --algo ilqg --env gps/Pendulum-v0 --seed 0 -n 20000 -f logs/ -P

writes ``logs/ilqg/gps-Pendulum-v0_<N>/`` (N: the next free run id) with

* ``gps-Pendulum-v0.zip``: the trained agent (``ALGOS[algo].load(path)`` reads it back),
* ``0.monitor.csv``: SB3 Monitor log of the training episodes,
* ``evaluations.npz`` (and ``best_model.zip``): SB3's ``EvalCallback`` on one eval env per training
  condition, so every evaluation covers all conditions (``timesteps``, ``results``, ``ep_lengths``,
  ``successes``),
* ``progress.csv``: the SB3 logger (``train/cost``, ``rollout/success_rate``, ``eval/*``, ``time/*``),
* ``config.yml``: the command line, algo, env, seed, n_timesteps, hyperparameters, env kwargs and versions,
* ``rl_model_<steps>_steps.zip`` with ``--save-freq``.

Hyperparameters come from ``scripts/hyperparams/<algo>.yml`` (entry ``--env``, else ``default``), or
``--conf-file``, then ``--hyperparams key:value`` overrides.
"""

from __future__ import annotations

import argparse
import importlib.util
import shlex
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from common import (
    HelpFormatter,
    ScriptError,
    StoreDict,
    add_algo_env_args,
    add_env_kwargs_arg,
    check_env_id,
    env_folder_name,
    iteration_steps,
    load_hyperparams,
    make_env_fn,
    next_run_folder,
    package_versions,
    run_cli,
)
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.logger import Logger, make_output_format
from stable_baselines3.common.monitor import Monitor

from gps_agents import ALGOS
from gps_agents.evaluation import condition_vec_env, has_conditions


@dataclass
class TrainResult:
    """Where a training run wrote its outputs."""

    run_folder: Path
    model_path: Path
    config_path: Path
    monitor_path: Path
    progress_path: Path
    evaluations_path: Path | None
    checkpoints: list[Path] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    agent: Any = None


class BetweenUpdates:
    """Mixin: run a periodic SB3 callback (``EvalCallback``, ``CheckpointCallback``) between updates.

    A trajectory agent's policy changes only at the update that ends each iteration, and SB3's schedule
    (``n_calls % freq == 0``, on env steps) lands on an iteration's last step, before its update: the
    final agent would never be evaluated, and every point would show the policy of one update earlier.
    With this mixin the callback fires at the start of an iteration (right after the previous update)
    once ``freq`` env steps have passed since it last fired, and at the end of training; the evaluation
    callback also fires before any training (step 0). Files and logger keys stay SB3's.
    """

    _freq_attr = "eval_freq"
    _at_start = True  # fire before the first iteration
    _always_at_end = True  # fire after the final update even if fewer than freq steps passed

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._last_step: int | None = None

    def _on_step(self) -> bool:
        return True  # nothing mid-iteration

    def _fire(self) -> None:
        self.num_timesteps = self.model.num_timesteps
        freq = getattr(self, self._freq_attr)
        setattr(self, self._freq_attr, 1)  # the SB3 callback acts when n_calls % freq == 0
        try:
            super()._on_step()
        finally:
            setattr(self, self._freq_attr, freq)
        self._last_step = self.num_timesteps

    def _due(self) -> bool:
        if self._last_step is None:
            return self._at_start
        return self.model.num_timesteps - self._last_step >= getattr(self, self._freq_attr)

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self._last_step = None if self._at_start else self.model.num_timesteps

    def _on_rollout_start(self) -> None:
        if self._due():
            self._fire()

    def _on_training_end(self) -> None:
        if self._last_step != self.model.num_timesteps and (self._always_at_end or self._due()):
            self._fire()
        super()._on_training_end()


class UpdateAlignedEvalCallback(BetweenUpdates, EvalCallback):
    """``EvalCallback`` at step 0, between updates every ``eval_freq`` env steps, and after the last update."""


class UpdateAlignedCheckpointCallback(BetweenUpdates, CheckpointCallback):
    """``CheckpointCallback`` between updates, every ``save_freq`` env steps (``rl_model_<steps>_steps.zip``)."""

    _freq_attr = "save_freq"
    _at_start = False
    _always_at_end = False


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="train.py",
        description="Train a trajectory agent on a registered env; write logs/<algo>/<env>_<N>/ as the RL Zoo does.",
        formatter_class=HelpFormatter,
    )
    add_algo_env_args(parser)
    parser.add_argument("--seed", type=int, default=-1, help="random seed (-1: draw one and record it)")
    parser.add_argument("-n", "--n-timesteps", type=int, default=None,
                        help="env steps to train for (default: n_timesteps of the hyperparameter entry)")
    parser.add_argument("-f", "--log-folder", default="logs", help="root folder of the runs")
    parser.add_argument("-P", "--progress", action="store_true", help="show a progress bar (tqdm + rich)")
    parser.add_argument("--eval-freq", type=int, default=None,
                        help="env steps between deterministic evaluations on all training conditions (default: "
                             "one per iteration, i.e. conditions × num_samples × horizon; 0 or less disables). "
                             "Evaluations run between updates: at step 0, after an update once this many steps "
                             "have passed, and after the final update")
    parser.add_argument("--eval-episodes", type=int, default=1,
                        help="evaluation episodes per condition (the evaluation is deterministic)")
    parser.add_argument("--save-freq", type=int, default=-1,
                        help="save a checkpoint every this many env steps, between updates (CheckpointCallback; "
                             "-1 disables)")
    parser.add_argument("--log-interval", type=int, default=-1,
                        help="write the logs every this many iterations (-1: the agent's default)")
    parser.add_argument("-params", "--hyperparams", nargs="+", action=StoreDict, default=None, metavar="KEY:VALUE",
                        help="override hyperparameters, values parsed as YAML, e.g. max_iter:50 method:ilqg")
    parser.add_argument("-conf", "--conf-file", default=None, metavar="YAML",
                        help="hyperparameter file keyed by env id (with a 'default' entry), instead of "
                             "scripts/hyperparams/<algo>.yml")
    add_env_kwargs_arg(parser)
    parser.add_argument("-tb", "--tensorboard-log", default=None, metavar="DIR",
                        help="also log to TensorBoard under DIR/<env>/<algo>_<N> (needs the tensorboard package)")
    parser.add_argument("-v", "--verbose", type=int, default=1, help="0: quiet, 1: log tables and evaluations")
    return parser


def _make_logger(run_folder: Path, verbose: int, tb_dir: Path | None) -> Logger:
    formats = (["stdout"] if verbose >= 1 else []) + ["csv"]
    writers = [make_output_format(f, str(run_folder)) for f in formats]
    if tb_dir is not None:
        writers.append(make_output_format("tensorboard", str(tb_dir)))
    return Logger(folder=str(run_folder), output_formats=writers)


def _write_config(path: Path, config: dict[str, Any]) -> None:
    with open(path, "w") as f:
        yaml.safe_dump(config, f, sort_keys=False, default_flow_style=False, width=1000)


def train(args: argparse.Namespace, argv: Sequence[str] | None = None) -> TrainResult:
    """Run the training that ``args`` (from :func:`build_parser`) describes."""
    check_env_id(args.env)
    cls = ALGOS[args.algo]
    hyperparams, source = load_hyperparams(args.algo, args.env, args.conf_file, args.hyperparams)
    yaml_n_timesteps = hyperparams.pop("n_timesteps", None)
    n_timesteps = args.n_timesteps if args.n_timesteps is not None else yaml_n_timesteps
    if n_timesteps is None:
        raise ScriptError(f"No n_timesteps for {args.env} in {source}; pass -n STEPS.")
    n_timesteps = int(n_timesteps)
    if n_timesteps < 1:
        raise ScriptError(f"-n/--n-timesteps must be positive, got {n_timesteps}.")
    env_kwargs = {**(hyperparams.pop("env_kwargs", None) or {}), **(args.env_kwargs or {})}
    seed = int(args.seed) if args.seed >= 0 else int(np.random.SeedSequence().generate_state(1)[0] % (2**31 - 1))
    tb_dir = None
    if args.tensorboard_log is not None and importlib.util.find_spec("tensorboard") is None:
        raise ScriptError("--tensorboard-log needs the tensorboard package (pip install tensorboard).")

    make_env = make_env_fn(args.env, env_kwargs)
    probe = make_env()  # fail on bad env kwargs before creating a run folder
    protocol = has_conditions(probe)
    probe.close()

    run_folder = next_run_folder(args.log_folder, args.algo, args.env)
    run_folder.mkdir(parents=True, exist_ok=False)
    env_name = env_folder_name(args.env)
    if args.tensorboard_log is not None:
        tb_dir = Path(args.tensorboard_log) / env_name / f"{args.algo}_{run_folder.name.rsplit('_', 1)[1]}"

    argv = list(sys.argv[1:] if argv is None else argv)
    config: dict[str, Any] = {
        "command": shlex.join(["python", "scripts/train.py", *argv]),
        "argv": argv,
        "algo": args.algo,
        "env": args.env,
        "seed": seed,
        "n_timesteps": n_timesteps,
        "hyperparams": hyperparams,
        "hyperparams_source": source,
        "env_kwargs": env_kwargs,
        "eval_freq": args.eval_freq,
        "eval_episodes": args.eval_episodes,
        "save_freq": args.save_freq,
        "log_interval": args.log_interval,
        "tensorboard_log": None if tb_dir is None else str(tb_dir),
        "versions": package_versions(),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    config_path = run_folder / "config.yml"
    _write_config(config_path, config)

    info_keywords = ("is_success",) if protocol else ()
    train_env = Monitor(make_env(), filename=str(run_folder / "0"), info_keywords=info_keywords)
    monitor_path = run_folder / "0.monitor.csv"
    try:
        agent = cls(env=train_env, seed=seed, verbose=args.verbose,
                    tensorboard_log=args.tensorboard_log, **hyperparams)
    except (TypeError, ValueError) as err:
        train_env.close()
        shutil.rmtree(run_folder)  # made above by this call (exist_ok=False): holds only config.yml and the monitor
        raise ScriptError(f"Cannot build {cls.__name__} on {args.env} with hyperparameters {hyperparams} "
                          f"(from {source}): {err}") from err
    agent.set_logger(_make_logger(run_folder, args.verbose, tb_dir))

    callbacks: list[BaseCallback] = []
    eval_env = None
    eval_freq = iteration_steps(agent) if args.eval_freq is None else int(args.eval_freq)
    config["eval_freq"] = eval_freq
    if eval_freq > 0:
        # every training condition once per evaluation: a gps/* env's, or a foreign env's reset seeds
        eval_env = condition_vec_env(make_env, agent.task.conditions)
        eval_env.seed(seed + 1)
        callbacks.append(UpdateAlignedEvalCallback(
            eval_env, n_eval_episodes=args.eval_episodes * eval_env.num_envs, eval_freq=eval_freq,
            log_path=str(run_folder), best_model_save_path=str(run_folder), deterministic=True,
            verbose=args.verbose,
        ))
    if args.save_freq > 0:
        callbacks.append(UpdateAlignedCheckpointCallback(save_freq=args.save_freq, save_path=str(run_folder),
                                                         name_prefix="rl_model", verbose=args.verbose))

    learn_kwargs: dict[str, Any] = {}
    if args.log_interval > -1:
        learn_kwargs["log_interval"] = args.log_interval
    elif args.log_interval < -1:
        learn_kwargs["log_interval"] = None
    started = time.perf_counter()
    try:
        agent.learn(n_timesteps, callback=CallbackList(callbacks), progress_bar=args.progress, **learn_kwargs)
    except KeyboardInterrupt:
        print("Interrupted: saving the agent as it is.", file=sys.stderr)
    wall = time.perf_counter() - started

    model_path = run_folder / f"{env_name}.zip"
    agent.save(model_path)
    config["trained"] = {"num_timesteps": int(agent.num_timesteps), "iterations": int(agent.iteration),
                         "model_steps": int(agent.model_steps), "wall_time_s": round(wall, 3)}
    _write_config(config_path, config)
    agent.env.close()
    if eval_env is not None:
        eval_env.close()

    evaluations_path = run_folder / "evaluations.npz"
    result = TrainResult(
        run_folder=run_folder, model_path=model_path, config_path=config_path, monitor_path=monitor_path,
        progress_path=run_folder / "progress.csv",
        evaluations_path=evaluations_path if evaluations_path.is_file() else None,
        checkpoints=sorted(run_folder.glob("rl_model_*_steps.zip")), config=config, agent=agent,
    )
    print(f"\nTrained {args.algo} on {args.env} for {agent.num_timesteps} env steps ({agent.iteration} iterations, "
          f"{agent.model_steps} model steps) in {wall:.1f} s. Wrote {run_folder}/:")
    print(f"  agent        {model_path}")
    print(f"  config       {config_path}")
    print(f"  monitor      {monitor_path}")
    print(f"  progress     {result.progress_path}")
    if result.evaluations_path is not None:
        print(f"  evaluations  {result.evaluations_path}  (and best_model.zip)")
    if result.checkpoints:
        print(f"  checkpoints  {len(result.checkpoints)} × rl_model_<steps>_steps.zip")
    if tb_dir is not None:
        print(f"  tensorboard  {tb_dir}")
    return result


def main(argv: Sequence[str] | None = None) -> TrainResult:
    args = build_parser().parse_args(argv)
    return train(args, argv)


if __name__ == "__main__":
    run_cli(main)
