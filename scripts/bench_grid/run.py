"""One benchmark run: train an algorithm on its budget, evaluating on every train and test condition.

Both families are evaluated by the same code: ``gps_agents.evaluation.evaluate_conditions`` (what
``scripts/evaluate.py`` uses), deterministic actions, one episode from every training condition and one from
every held-out test condition, at env step 0, every ``eval_freq`` env steps and after the last update.
Trajectory agents are evaluated between updates (at the start of the first iteration due); baselines
after the env step that reaches the next multiple of ``eval_freq``.

:func:`execute_run` computes (in any process, returns plain data); :func:`write_run` stores the result
atomically: a JSON with the run's settings and command, then the CSV, renamed into place last, so a CSV
on disk always means a finished run.
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common import ScriptError, algos, load_hyperparams, make_env_fn, package_versions
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed

from bench_grid.baselines import build_baseline
from bench_grid.grid import ROOT, RunSpec
from gps_agents.evaluation import evaluate_conditions

FIELDS = ["env_steps", "model_steps", "split", "conditions", "success_rate", "return_mean", "return_std",
          "cost_mean", "train_s", "eval_s"]
#: wall-clock columns: the only ones that may differ between two runs of the same spec
WALL_FIELDS = ("train_s", "eval_s")


@dataclass
class RunResult:
    """What a run produced: one row per (evaluation, split) and the run's settings."""

    spec: RunSpec
    rows: list[dict[str, Any]]
    meta: dict[str, Any]


@contextmanager
def single_threaded() -> Iterator[None]:
    """torch and numba on one thread for the run (determinism, and one core per worker); restored after."""
    import numba
    import torch

    torch_threads, numba_threads = torch.get_num_threads(), numba.get_num_threads()
    torch.set_num_threads(1)
    numba.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(torch_threads)
        numba.set_num_threads(numba_threads)


class ScheduledEvaluation(BaseCallback):
    """Calls ``evaluate(env_steps)`` at step 0, every ``eval_freq`` env steps, and at the end of training.

    :param evaluate: the evaluation to run.
    :param eval_freq: env steps between evaluations (points at multiples of it).
    :param between_updates: evaluate at the start of an iteration (trajectory agents, whose policy changes
        only at the update that ends each iteration) instead of after an env step.
    """

    def __init__(self, evaluate: Callable[[int], None], eval_freq: int, between_updates: bool) -> None:
        super().__init__()
        self.evaluate, self.eval_freq, self.between_updates = evaluate, int(eval_freq), between_updates
        self._next, self._last = 0, -1

    def _evaluate(self) -> None:
        steps = int(self.model.num_timesteps)
        self.evaluate(steps)
        self._last, self._next = steps, (steps // self.eval_freq + 1) * self.eval_freq

    def _on_training_start(self) -> None:
        self._evaluate()

    def _on_step(self) -> bool:
        if not self.between_updates and self.model.num_timesteps >= self._next:
            self._evaluate()
        return True

    def _on_rollout_start(self) -> None:
        if self.between_updates and self.model.num_timesteps >= self._next:
            self._evaluate()

    def _on_training_end(self) -> None:
        if self._last != self.model.num_timesteps:
            self._evaluate()


class SplitEvaluator:
    """Evaluates a predictor on all training and all test conditions; collects CSV rows.

    :param predictor: anything with SB3's ``predict``.
    :param make_env: builds one env.
    :param num_conditions: training conditions of the env.
    :param num_test_conditions: test conditions of the env.
    :param model_steps: returns the model queries so far (ILQG's known model; 0 for the others).
    """

    def __init__(self, predictor: Any, make_env: Callable, num_conditions: int, num_test_conditions: int,
                 model_steps: Callable[[], int]) -> None:
        self.predictor, self.make_env, self.model_steps = predictor, make_env, model_steps
        self.splits = [("train", list(range(num_conditions)))]
        if num_test_conditions:
            self.splits.append(("test", [f"test:{j}" for j in range(num_test_conditions)]))
        self.rows: list[dict[str, Any]] = []
        self.started = time.perf_counter()
        self.eval_s = 0.0

    def __call__(self, env_steps: int) -> None:
        t0 = time.perf_counter()
        results = [(split, evaluate_conditions(self.predictor, self.make_env, conditions, deterministic=True))
                   for split, conditions in self.splits]
        self.eval_s += time.perf_counter() - t0
        train_s = time.perf_counter() - self.started - self.eval_s
        for split, r in results:
            self.rows.append({"env_steps": env_steps, "model_steps": int(self.model_steps()), "split": split,
                              "conditions": r["episodes"], "success_rate": r["success_rate"],
                              "return_mean": r["return_mean"], "return_std": r["return_std"],
                              "cost_mean": r["cost_mean"], "train_s": round(train_s, 3),
                              "eval_s": round(self.eval_s, 3)})


def fingerprint(spec: RunSpec) -> dict[str, Any]:
    """The settings a stored result must share with the grid's run to count as that run."""
    return {"budget": spec.budget, "eval_freq": spec.eval_freq, "overrides": spec.overrides,
            "env_kwargs": spec.env_kwargs}


def execute_run(spec: RunSpec, out: str | Path) -> RunResult:
    """Train and evaluate one run (seeded, single-threaded); nothing is written.

    :param spec: the run.
    :param out: the results folder (only for the reproducing command recorded in the result).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    started = time.perf_counter()
    with single_threaded():
        set_random_seed(spec.seed)
        make_env = make_env_fn(spec.env, spec.env_kwargs)
        probe = make_env()
        num_conditions = int(probe.unwrapped.num_conditions)
        num_test = int(getattr(probe.unwrapped, "num_test_conditions", 0))
        probe.close()
        if spec.family == "trajectory":
            hyperparams, source = load_hyperparams(spec.agent, spec.env, overrides=spec.overrides or None)
            kwargs = {k: v for k, v in hyperparams.items() if k not in ("n_timesteps", "env_kwargs")}
            try:
                model = algos()[spec.agent](env=make_env(), seed=spec.seed, **kwargs)
            except (TypeError, ValueError) as err:
                raise ScriptError(f"Cannot build {spec.algo} on {spec.env} with {kwargs} (from {source}): {err}") from err
            predictor = model
        else:
            baseline = build_baseline(spec.agent, spec.env, make_env, spec.seed, spec.overrides)
            model, predictor, hyperparams, source = (baseline.model, baseline.predictor, baseline.hyperparams,
                                                     baseline.source)
        evaluator = SplitEvaluator(predictor, make_env, num_conditions, num_test,
                                   lambda: getattr(model, "model_steps", 0))
        model.learn(spec.budget, callback=ScheduledEvaluation(evaluator, spec.eval_freq,
                                                              between_updates=spec.family == "trajectory"))
        model.get_env().close()
    meta = {
        "command": spec.command(out), "algo": spec.algo, "agent": spec.agent, "env": spec.env, "seed": spec.seed,
        "family": spec.family,
        **fingerprint(spec), "hyperparams": hyperparams, "hyperparams_source": source.replace(f"{ROOT}{os.sep}", ""),
        "num_timesteps": int(model.num_timesteps), "model_steps": int(getattr(model, "model_steps", 0)),
        "conditions": {"train": num_conditions, "test": num_test}, "versions": package_versions(),
        "wall_s": round(time.perf_counter() - started, 3), "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    return RunResult(spec=spec, rows=evaluator.rows, meta=meta)


def meta_path(spec: RunSpec, out: str | Path) -> Path:
    return spec.csv_path(out).with_suffix(".json")


def is_done(spec: RunSpec, out: str | Path) -> bool:
    """Whether ``out`` holds the finished run; refuses a stored run made with other settings."""
    path = spec.csv_path(out)
    if not path.is_file():
        return False
    meta_file = meta_path(spec, out)
    stored = json.loads(meta_file.read_text()) if meta_file.is_file() else {}
    differs = {k: (stored.get(k), v) for k, v in fingerprint(spec).items() if stored.get(k) != v}
    if differs:
        raise ScriptError(f"{path} was made with other settings than the grid's ({differs}, stored vs grid): "
                          "delete it to rerun it, or give another --out.")
    return True


def _replace(path: Path, write: Callable[[Any], None]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        write(fh)
    tmp.replace(path)


def write_run(result: RunResult, out: str | Path) -> Path:
    """Store a result: its JSON, then its CSV (renamed into place last: a CSV means a finished run).

    :return: the CSV's path.
    """
    path = result.spec.csv_path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    _replace(meta_path(result.spec, out), lambda fh: json.dump(result.meta, fh, indent=2))

    def write_csv(fh) -> None:
        writer = csv.DictWriter(fh, FIELDS)
        writer.writeheader()
        writer.writerows(result.rows)

    _replace(path, write_csv)
    return path
