"""Evaluate a saved agent: mean ± std cost, return and success rate per condition and in total.

    python scripts/evaluate.py --algo ilqg --env gps/Pendulum-v0 -f logs/                  # latest run
    python scripts/evaluate.py --algo ilqg --env gps/Pendulum-v0 -f logs/ --exp-id 2 -n 5 --conditions all
    python scripts/evaluate.py --algo ilqg --env gps/Pendulum-v0 --path agent.zip --video swingup.gif --json eval.json

Episodes run through ``gps_agents.evaluation.evaluate_conditions`` (SB3's ``evaluate_policy`` on an env
pinned to each condition); the cost of an episode is −return. The env kwargs of the run (its
``config.yml``) are reused unless ``--env-kwargs`` overrides them.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rgb_array rendering; before anything imports mujoco

import argparse
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from common import (
    HelpFormatter,
    ScriptError,
    add_algo_env_args,
    add_env_kwargs_arg,
    check_env_id,
    env_folder_name,
    find_run_folder,
    finite_or_none,
    make_env_fn,
    read_config,
    run_cli,
)
from stable_baselines3.common.utils import set_random_seed

from envs import parse_condition
from gps_agents import ALGOS
from gps_agents.evaluation import evaluate_conditions, has_conditions

VIDEO_SUFFIXES = {".gif"}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evaluate.py",
        description="Evaluate a saved agent over episodes and conditions; optionally write a JSON and a GIF.",
        formatter_class=HelpFormatter,
    )
    add_algo_env_args(parser)
    parser.add_argument("-f", "--log-folder", default="logs", help="root folder of the runs (as for train.py)")
    parser.add_argument("--exp-id", type=int, default=0, help="run id N of <env>_<N> (0: the latest run)")
    parser.add_argument("--load-best", action="store_true", help="load the run's best_model.zip (EvalCallback)")
    parser.add_argument("--path", default=None, metavar="ZIP", help="a saved agent to load instead of a run's")
    parser.add_argument("-n", "--n-episodes", type=int, default=1, help="episodes per condition")
    parser.add_argument("--conditions", default="train",
                        help="'train' (the agent's training conditions), 'test', 'all', or a comma list such "
                             "as 0,1,test:2 (on an env that is not gps/*: reset seeds, e.g. 10,11,12)")
    parser.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean action")
    parser.add_argument("--seed", type=int, default=0, help="seed of the policy noise and the video episode")
    parser.add_argument("--json", default=None, metavar="FILE", help="write the results as JSON")
    parser.add_argument("--video", default=None, metavar="FILE.gif",
                        help="write one episode per condition as an animated GIF (mp4 needs imageio-ffmpeg, "
                             "which is not installed)")
    add_env_kwargs_arg(parser)
    return parser


# ---------------------------------------------------------------------------------------------- pieces
def resolve_model(args: argparse.Namespace) -> tuple[Path, Path | None]:
    """The agent file to load and the run folder it belongs to (``None`` for a loose ``--path``)."""
    if args.path is not None:
        path = Path(args.path)
        if not path.suffix:
            path = path.with_suffix(".zip")
        if not path.is_file():
            raise ScriptError(f"No saved agent at {path}.")
        return path, path.parent if (path.parent / "config.yml").is_file() else None
    run_folder = find_run_folder(args.log_folder, args.algo, args.env, args.exp_id)
    name = "best_model.zip" if args.load_best else f"{env_folder_name(args.env)}.zip"
    path = run_folder / name
    if not path.is_file():
        hint = " (best_model.zip is written only when the run evaluated)" if args.load_best else ""
        raise ScriptError(f"{run_folder} holds no {name}{hint}.")
    return path, run_folder


def parse_conditions(spec: str, agent: Any, env: Any) -> list[Any]:
    """Condition labels from ``train``, ``test``, ``all`` or a comma list, checked against the env."""
    if not has_conditions(env):
        return foreign_conditions(spec, agent, env)
    base = env.unwrapped
    n_train, n_test = int(base.num_conditions), int(getattr(base, "num_test_conditions", 0))
    train = list(agent.task.conditions) if agent.task is not None else list(range(n_train))
    test = [f"test:{j}" for j in range(n_test)]
    spec = spec.strip()
    if spec == "train":
        return train
    if spec == "test":
        if not test:
            raise ScriptError("This env has no test conditions.")
        return test
    if spec == "all":
        return train + test
    labels: list[Any] = []
    for token in (t.strip() for t in spec.split(",")):
        label: Any = int(token) if token.lstrip("-").isdigit() else token
        try:
            parse_condition(label, n_train, n_test)
        except ValueError as err:
            raise ScriptError(f"--conditions: {err}") from err
        labels.append(label)
    if not labels:
        raise ScriptError("--conditions is empty.")
    return labels


def foreign_conditions(spec: str, agent: Any, env: Any) -> list[int]:
    """Conditions of an env without the gps/* protocol: reset seeds (``train``: the agent's own)."""
    spec = spec.strip()
    if spec in ("train", "all"):
        return [int(c) for c in agent.task.conditions]
    try:
        seeds = [int(token) for token in spec.split(",") if token.strip()]
    except ValueError:
        seeds = []
    if not seeds:
        raise ScriptError(f"{env.spec.id if env.spec else env} has no test conditions of its own (it is not a gps/* "
                          "env): its conditions are reset seeds. Give --conditions train (the agent's, "
                          f"{list(agent.task.conditions)}) or a comma list of seeds, e.g. --conditions 10,11,12.")
    return seeds


def combine(per_condition: list[dict[str, Any]]) -> dict[str, Any]:
    """Totals over all episodes from per-condition results with equal episode counts (pooled mean and std)."""
    means = np.array([r["return_mean"] for r in per_condition])
    second = np.array([r["return_std"] ** 2 + r["return_mean"] ** 2 for r in per_condition])
    mean = float(means.mean())
    std = float(math.sqrt(max(float(second.mean()) - mean**2, 0.0)))
    success = np.array([r["success_rate"] for r in per_condition], dtype=np.float64)
    rate = float(np.nanmean(success)) if np.isfinite(success).any() else float("nan")
    return {"episodes": int(sum(r["episodes"] for r in per_condition)), "cost_mean": -mean, "cost_std": std,
            "return_mean": mean, "return_std": std, "success_rate": rate}


def format_table(per_condition: list[dict[str, Any]], total: dict[str, Any]) -> str:
    """A plain-text table: one row per condition and the total."""
    widths = (10, 9, 26, 26, 9)

    def line(cells: Sequence[str]) -> str:
        return "".join(f"{cell:>{w}}" for cell, w in zip(cells, widths, strict=True))

    def row(label: str, r: dict[str, Any]) -> str:
        rate = r["success_rate"]
        success = "n/a" if rate is None or not math.isfinite(rate) else f"{rate:.2f}"
        return line([label, str(r["episodes"]), f"{r['cost_mean']:.3f} ± {r['cost_std']:.3f}",
                     f"{r['return_mean']:.3f} ± {r['return_std']:.3f}", success])

    header = line(["condition", "episodes", "cost (mean ± std)", "return (mean ± std)", "success"])
    rule = "-" * len(header)
    return "\n".join([header, rule, *(row(str(r["condition"]), r) for r in per_condition), rule, row("total", total)])


def check_video_path(path: str | None) -> Path | None:
    """Refuse video formats we cannot write before spending time on the evaluation."""
    if path is None:
        return None
    video = Path(path)
    suffix = video.suffix.lower()
    if suffix == ".mp4":
        raise ScriptError(f"Cannot write {video}: mp4 needs imageio-ffmpeg, which is not installed. "
                          f"Write an animated GIF instead: --video {video.with_suffix('.gif')}")
    if suffix not in VIDEO_SUFFIXES:
        raise ScriptError(f"Cannot write {video}: --video writes animated GIFs; give a file name ending in .gif.")
    return video


def record_episode(model: Any, make_env, condition: Any, deterministic: bool, seed: int) -> tuple[list, float, int]:
    """Frames (``rgb_array``) and return of one episode from ``condition``, threading predict's state."""
    env = make_env()
    try:
        if has_conditions(env):
            obs, _ = env.reset(seed=seed, options={"condition": condition})
        else:  # a foreign env's condition is its reset seed
            obs, _ = env.reset(seed=int(condition))
        frames = [env.render()]
        state, episode_start, total, done = None, np.ones((1,), dtype=bool), 0.0, False
        while not done:
            action, state = model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
            episode_start = np.zeros((1,), dtype=bool)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
            frames.append(env.render())
        fps = env.metadata.get("render_fps", 20)
    finally:
        env.close()
    return frames, total, fps


def write_video(model: Any, env_id: str, env_kwargs: dict[str, Any], conditions: list[Any], path: Path,
                deterministic: bool = True, seed: int = 0) -> Path:
    """One episode per condition, one after the other, as an animated GIF (Pillow)."""
    from PIL import Image, ImageDraw

    make_env = make_env_fn(env_id, env_kwargs, render_mode="rgb_array")
    images, fps = [], 20
    for condition in conditions:
        frames, total, fps = record_episode(model, make_env, condition, deterministic, seed)
        for frame in frames:
            if frame is None:
                raise ScriptError(f"{env_id} returned no frame from render(); it cannot be recorded.")
            image = Image.fromarray(np.asarray(frame, dtype=np.uint8)).convert("RGB")
            ImageDraw.Draw(image).text((6, 4), f"condition {condition}  cost {-total:.1f}", fill=(0, 0, 0))
            images.append(image)
    # One palette for the whole clip, from a strip of sampled frames: much faster than per-frame quantizing.
    sample = images[:: max(1, len(images) // 16)]
    strip = Image.new("RGB", (sample[0].width, sample[0].height * len(sample)))
    for i, image in enumerate(sample):
        strip.paste(image, (0, i * image.height))
    palette = strip.quantize(colors=255)
    frames_p = [image.quantize(palette=palette, dither=Image.Dither.NONE) for image in images]
    path.parent.mkdir(parents=True, exist_ok=True)
    duration = max(20, round(1000 / max(fps, 1)))  # ms per frame; browsers clamp shorter frames
    frames_p[0].save(path, save_all=True, append_images=frames_p[1:], duration=duration, loop=0)
    return path


# ---------------------------------------------------------------------------------------------- main job
def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    """Run the evaluation that ``args`` (from :func:`build_parser`) describes; return the results."""
    check_env_id(args.env)
    if args.n_episodes < 1:
        raise ScriptError(f"-n/--n-episodes must be at least 1, got {args.n_episodes}.")
    video = check_video_path(args.video)
    model_path, run_folder = resolve_model(args)
    config = read_config(run_folder) if run_folder is not None else {}
    if config.get("env") not in (None, args.env):
        raise ScriptError(f"{model_path} was trained on {config['env']}, not {args.env}.")
    env_kwargs = {**(config.get("env_kwargs") or {}), **(args.env_kwargs or {})}
    make_env = make_env_fn(args.env, env_kwargs)

    set_random_seed(args.seed)
    env = make_env()
    model = ALGOS[args.algo].load(str(model_path), env=make_env(), verbose=0)
    conditions = parse_conditions(args.conditions, model, env)
    env.close()
    deterministic = not args.stochastic

    print(f"Evaluating {model_path} ({args.algo}) on {args.env}: {args.n_episodes} episode(s) per condition, "
          f"{'deterministic' if deterministic else 'stochastic'} actions.")
    if any(isinstance(c, str) and c.startswith("test:") for c in conditions) and hasattr(model.policy, "x0"):
        print("Note: a TVLG agent has controllers for its training conditions only; on a test condition it uses "
              "the controller of the training condition whose initial state is nearest.")
    started = time.perf_counter()
    per_condition = []
    for condition in conditions:
        r = evaluate_conditions(model, make_env, [condition], episodes_per_condition=args.n_episodes,
                                deterministic=deterministic)
        per_condition.append({"condition": condition, "episodes": r["episodes"], "cost_mean": r["cost_mean"],
                              "cost_std": r["cost_std"], "return_mean": r["return_mean"],
                              "return_std": r["return_std"], "success_rate": r["success_rate"]})
    total = combine(per_condition)
    wall = time.perf_counter() - started
    print(format_table(per_condition, total))

    result: dict[str, Any] = {
        "algo": args.algo, "env": args.env, "model_path": str(model_path), "env_kwargs": env_kwargs,
        "deterministic": deterministic, "episodes_per_condition": args.n_episodes, "conditions": conditions,
        **{k: finite_or_none(v) if isinstance(v, float) else v for k, v in total.items()},
        "per_condition": [{k: finite_or_none(v) if isinstance(v, float) else v for k, v in r.items()}
                          for r in per_condition],
        "wall_time_s": round(wall, 3),
    }
    if args.json is not None:
        json_path = Path(args.json)
        json_path.parent.mkdir(parents=True, exist_ok=True)
        with open(json_path, "w") as f:
            json.dump(result, f, indent=2)
        result["json_path"] = str(json_path)
        print(f"Wrote {json_path}")
    if video is not None:
        write_video(model, args.env, env_kwargs, conditions, video, deterministic, args.seed)
        result["video_path"] = str(video)
        print(f"Wrote {video} ({len(conditions)} episode(s), one per condition)")
    return result


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    return evaluate(build_parser().parse_args(argv))


if __name__ == "__main__":
    run_cli(main)
