"""Learning curves: cost, success or return against env steps, mean ± std over seeds, to PNG.

    python scripts/plot.py -f logs/ --env gps/Pendulum-v0                       # every algo with runs
    python scripts/plot.py -f logs/ --env gps/Pendulum-v0 --algos ilqg ppo --metric success -o curves.png
    python scripts/plot.py -f logs/ --env gps/Pendulum-v0 --source train --metric cost

Every run folder ``<folder>/<algo>/<env>_<N>/`` is one seed. ``--source eval`` reads the run's
``evaluations.npz`` (SB3 EvalCallback: ``results`` are episode returns, cost = −return, ``successes``
if the env reports them), so RL-Zoo runs of SB3 baselines plot alongside; ``--source train`` reads the
logger's ``progress.csv`` (``train/cost``, ``rollout/success_rate``, ``rollout/ep_rew_mean`` against
``time/total_timesteps``). Runs on different x-grids are interpolated onto a common grid (their overlap).
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
from common import HelpFormatter, ScriptError, check_env_id, env_folder_name, run_cli, run_folders

matplotlib.use("Agg")
import matplotlib.pyplot as plt

METRICS = ("cost", "success", "return")
SOURCES = ("eval", "train")
#: progress.csv column of each metric for --source train
TRAIN_COLUMNS = {"cost": "train/cost", "success": "rollout/success_rate", "return": "rollout/ep_rew_mean"}
Y_LABELS = {"cost": "cost (−return)", "success": "success rate", "return": "episode return"}
SOURCE_LABELS = {"eval": "evaluation", "train": "training-sample"}

Curve = tuple[np.ndarray, np.ndarray]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="plot.py",
        description="Plot learning curves (mean ± std over the runs of each algorithm) against env steps to PNG.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("-f", "--log-folder", default="logs", help="root folder of the runs (as for train.py)")
    parser.add_argument("--env", required=True, metavar="ID", help="env id, e.g. gps/Pendulum-v0")
    parser.add_argument("--algos", nargs="+", default=None,
                        help="algorithm folders to plot (default: every folder under -f with runs of --env)")
    parser.add_argument("--metric", choices=METRICS, default="cost", help="what to plot")
    parser.add_argument("--source", choices=SOURCES, default="eval",
                        help="eval: evaluations.npz (deterministic evaluations on all conditions); "
                             "train: progress.csv (the training samples)")
    parser.add_argument("-o", "--output", default=None, metavar="PNG",
                        help="output file (default: <log folder>/<env>_<metric>_<source>.png)")
    parser.add_argument("--title", default=None, help="figure title (default: env, metric and source)")
    parser.add_argument("--log-y", action="store_true", help="logarithmic y axis (useful for costs)")
    return parser


# ---------------------------------------------------------------------------------------------- reading
def read_eval_curve(run_folder: Path, metric: str) -> Curve | None:
    """``(timesteps, value)`` from the run's evaluations.npz (mean over the episodes of each evaluation)."""
    path = run_folder / "evaluations.npz"
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        x = np.asarray(data["timesteps"], dtype=np.float64)
        if metric == "success":
            if "successes" not in data:
                raise ScriptError(f"{path} has no successes (the env does not report is_success); "
                                  "plot --metric cost or return.")
            y = np.asarray(data["successes"], dtype=np.float64).mean(axis=1)
        else:
            returns = np.asarray(data["results"], dtype=np.float64).mean(axis=1)
            y = -returns if metric == "cost" else returns
    return x, y


def read_train_curve(run_folder: Path, metric: str) -> Curve | None:
    """``(time/total_timesteps, column)`` from the run's progress.csv, skipping rows without the column."""
    path = run_folder / "progress.csv"
    if not path.is_file():
        return None
    column = TRAIN_COLUMNS[metric]
    xs, ys = [], []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            x, y = row.get("time/total_timesteps", ""), row.get(column, "")
            if x not in ("", None) and y not in ("", None):
                xs.append(float(x))
                ys.append(float(y))
    if not xs:
        return None
    return np.asarray(xs), np.asarray(ys)


def find_algos(log_folder: Path, env_id: str) -> list[str]:
    """Algorithm folders under ``log_folder`` that hold at least one run of ``env_id``."""
    if not log_folder.is_dir():
        return []
    return sorted(p.name for p in log_folder.iterdir() if p.is_dir() and run_folders(log_folder, p.name, env_id))


def load_curves(log_folder: str | Path, env_id: str, algos: Sequence[str] | None, metric: str,
                source: str) -> dict[str, list[Curve]]:
    """One curve per run folder, for each algorithm."""
    log_folder = Path(log_folder)
    pattern = f"{env_folder_name(env_id)}_<N>"
    if algos is None:
        algos = find_algos(log_folder, env_id)
        if not algos:
            raise ScriptError(f"No runs of {env_id} found in {log_folder}/ (looked for {log_folder}/<algo>/{pattern}/).")
    read = read_eval_curve if source == "eval" else read_train_curve
    needs = "evaluations.npz" if source == "eval" else "progress.csv"
    curves: dict[str, list[Curve]] = {}
    for algo in algos:
        runs = run_folders(log_folder, algo, env_id)
        if not runs:
            raise ScriptError(f"No runs of {algo} on {env_id} found in {log_folder / algo}/ (looked for {pattern}/).")
        loaded = []
        for _, run in runs:
            curve = read(run, metric)
            if curve is None:
                print(f"plot.py: skipping {run}: no {needs}"
                      + (f" with {TRAIN_COLUMNS[metric]}" if source == "train" else ""), file=sys.stderr)
                continue
            loaded.append(curve)
        if not loaded:
            hint = " (train with --eval-freq > 0, or plot --source train)" if source == "eval" else ""
            raise ScriptError(f"The runs of {algo} on {env_id} in {log_folder / algo}/ have no {needs}{hint}.")
        curves[algo] = loaded
    return curves


# ---------------------------------------------------------------------------------------------- aggregating
def aggregate(curves: Sequence[Curve]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and std over runs on a common x-grid (the runs' own grid if they share one, else their overlap)."""
    xs = [x for x, _ in curves]
    if all(x.shape == xs[0].shape and np.array_equal(x, xs[0]) for x in xs):
        grid = xs[0]
        values = np.stack([y for _, y in curves])
    else:
        lo, hi = max(x.min() for x in xs), min(x.max() for x in xs)
        if lo > hi:
            raise ScriptError("The runs' step ranges do not overlap; they cannot be averaged.")
        grid = np.unique(np.concatenate([x[(x >= lo) & (x <= hi)] for x in xs]))
        values = np.stack([np.interp(grid, x, y) for x, y in curves])
    return grid, values.mean(axis=0), values.std(axis=0)


def draw_band(ax, runs: Sequence[Curve], label: str, color=None) -> float:
    """The mean over ``runs`` as a line and ± std as a band on ``ax``; returns the lowest mean."""
    grid, mean, std = aggregate(runs)
    (line,) = ax.plot(grid, mean, marker="o" if grid.size < 30 else None, markersize=3, label=label, color=color)
    ax.fill_between(grid, mean - std, mean + std, color=line.get_color(), alpha=0.25, linewidth=0)
    return float(np.min(mean))


def plot_curves(curves: dict[str, list[Curve]], env_id: str, metric: str, source: str, output: str | Path,
                title: str | None = None, log_y: bool = False) -> Path:
    """Draw mean ± std bands of every algorithm on one figure and save it as PNG."""
    output = Path(output)
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    lowest = np.inf
    for algo, runs in curves.items():
        lowest = min(lowest, draw_band(ax, runs, f"{algo} ({len(runs)} run{'s' if len(runs) != 1 else ''})"))
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"{SOURCE_LABELS[source]} {Y_LABELS[metric]}")
    if metric == "success":
        ax.set_ylim(-0.05, 1.05)
    if log_y and lowest > 0:  # costs can be negative (log penalties): then a linear axis
        ax.set_yscale("log")
    ax.set_title(title or f"{env_id}: {metric} ({source}), mean ± std over runs")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output, format="png")
    plt.close(fig)
    return output


def plot_benchmark_curves(runs: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]], env_id: str,
                          output: str | Path, threshold: float | None = None) -> Path:
    """The benchmark figure of one env: train success rate and train cost against env steps (log axis).

    :param runs: method -> per seed ``(env steps, train success rate, train cost)`` of its evaluations.
    :param env_id: the env (title).
    :param output: the PNG to write.
    :param threshold: the success threshold, drawn as a dashed line.
    :return: ``output``.
    """
    output = Path(output)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), dpi=110)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (algo, seeds) in enumerate(runs.items()):
        label = f"{algo} ({len(seeds)} seed{'s' if len(seeds) != 1 else ''})"
        for ax, column in zip(axes, (1, 2), strict=True):
            curves = [(seed[0][seed[0] > 0], seed[column][seed[0] > 0]) for seed in seeds]
            if all(x.size for x, _ in curves):
                draw_band(ax, curves, label, color=colors[i % len(colors)])
    for ax, name in zip(axes, ("train success rate", "train cost (−return)"), strict=True):
        ax.set_xscale("log")
        ax.set_xlabel("env steps (log scale; the step-0 evaluation is left out)")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-0.05, 1.05)
    axes[1].set_yscale("symlog")  # costs span decades and may be negative
    if threshold is not None:
        axes[0].axhline(threshold, color="gray", lw=0.8, ls="--")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{env_id}: deterministic evaluation on all training conditions, mean ± std over seeds")
    fig.tight_layout()
    output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output, format="png")
    plt.close(fig)
    return output


def summary(curves: dict[str, list[Curve]], metric: str) -> str:
    """The last point of each algorithm's curve: mean ± std over its runs on the common grid."""
    lines = []
    for algo, runs in curves.items():
        grid, mean, std = aggregate(runs)
        lines.append(f"  {algo}: {metric} {mean[-1]:.4g} ± {std[-1]:.4g} at {int(grid[-1])} env steps "
                     f"({len(runs)} run{'s' if len(runs) != 1 else ''})")
    return "\n".join(lines)


def plot(args: argparse.Namespace) -> Path:
    """Make the figure that ``args`` (from :func:`build_parser`) describes."""
    check_env_id(args.env)
    curves = load_curves(args.log_folder, args.env, args.algos, args.metric, args.source)
    output = args.output or Path(args.log_folder) / f"{env_folder_name(args.env)}_{args.metric}_{args.source}.png"
    path = plot_curves(curves, args.env, args.metric, args.source, output, args.title, args.log_y)
    print(summary(curves, args.metric))
    print(f"Wrote {path}")
    return path


def main(argv: Sequence[str] | None = None) -> Path:
    return plot(build_parser().parse_args(argv))


if __name__ == "__main__":
    run_cli(main)
