"""Aggregating the benchmark runs: ``benchmark.csv``, a README table per env, a learning-curve PNG per env.

Per env and method, over its seeds:

* env steps to the threshold: per seed, the env steps of the first evaluation whose *train* success rate
  is at or above the env's ``success_threshold``; mean ± std over seeds. When a seed never gets there the
  entry is ``> B`` (B: the fewest env steps an unreached seed was evaluated at), and the mean with B put in
  for each unreached seed is a lower bound;
* final train and test success rate and cost: each seed's last evaluation;
* ratio against each baseline: baseline steps / method steps (how many times fewer env steps the method
  needs). When only the baseline has unreached seeds it is a lower bound (``> r``); when only the method
  has, an upper bound (``< r``); when both have, unknown (``n/a``).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from common import ScriptError, env_folder_name
from plot import plot_benchmark_curves

from bench_grid.grid import Grid, display_path

README_BEGIN, README_END = "<!-- benchmark:begin -->", "<!-- benchmark:end -->"


@dataclass
class MethodSummary:
    """One env × method row of the report."""

    env: str
    algo: str
    family: str
    known_model: bool
    seeds: int
    reached: int
    steps: np.ndarray  # per seed: env steps to the threshold, or the last evaluated env steps if never
    reached_mask: np.ndarray
    final: dict[str, np.ndarray]  # success_train, success_test, cost_train, cost_test, model_steps
    curves: list[tuple[np.ndarray, np.ndarray, np.ndarray]]  # per seed: env steps, train success, train cost

    @property
    def exact(self) -> bool:
        return self.reached == self.seeds

    @property
    def steps_mean(self) -> float:
        """Mean over seeds (a lower bound unless :attr:`exact`)."""
        return float(self.steps.mean())

    def steps_text(self) -> str:
        if self.exact:
            return f"{self.steps.mean():.0f} ± {self.steps.std():.0f}"
        bound = int(self.steps[~self.reached_mask].min())
        return f"> {bound} ({self.reached}/{self.seeds} seeds reached)"


def read_run(path: Path) -> dict[str, list[dict[str, float]]]:
    """A run's CSV as rows per split, numbers as floats (NaN for empty cells), sorted by env steps."""
    splits: dict[str, list[dict[str, float]]] = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            split = row.pop("split")
            splits.setdefault(split, []).append({k: float(v) if v not in ("", "nan") else math.nan
                                                 for k, v in row.items()})
    for rows in splits.values():
        rows.sort(key=lambda r: r["env_steps"])
    return splits


def summarize(runs: Sequence[dict[str, list[dict[str, float]]]], threshold: float, env: str, algo: str,
              family: str, known_model: bool) -> MethodSummary:
    """Steps to the threshold, final values and curves of one method's runs (one per seed).

    :param runs: :func:`read_run` of each seed.
    :param threshold: train success rate that counts as reaching the goal.
    """
    steps, reached, curves = [], [], []
    final: dict[str, list[float]] = {k: [] for k in ("success_train", "success_test", "cost_train", "cost_test",
                                                     "model_steps")}
    for run in runs:
        train = run["train"]
        x = np.array([r["env_steps"] for r in train])
        success = np.array([r["success_rate"] for r in train])
        hit = np.flatnonzero(success >= threshold)
        steps.append(x[hit[0]] if hit.size else x[-1])
        reached.append(bool(hit.size))
        curves.append((x, success, np.array([r["cost_mean"] for r in train])))
        for split in ("train", "test"):
            last = run[split][-1] if run.get(split) else None
            final[f"success_{split}"].append(last["success_rate"] if last else math.nan)
            final[f"cost_{split}"].append(last["cost_mean"] if last else math.nan)
        final["model_steps"].append(train[-1]["model_steps"])
    mask = np.array(reached)
    return MethodSummary(env=env, algo=algo, family=family, known_model=known_model, seeds=len(runs),
                         reached=int(mask.sum()), steps=np.array(steps, dtype=np.float64), reached_mask=mask,
                         final={k: np.array(v, dtype=np.float64) for k, v in final.items()}, curves=curves)


def ratio(method: MethodSummary, baseline: MethodSummary) -> tuple[float, str]:
    """Baseline env steps / method env steps, and its kind: ``=`` exact, ``>`` lower bound, ``<`` upper bound,
    ``?`` unknown (both have unreached seeds)."""
    if not method.exact and not baseline.exact:
        return math.nan, "?"
    value = baseline.steps_mean / method.steps_mean if method.steps_mean > 0 else math.inf
    if method.exact and baseline.exact:
        return value, "="
    return value, ">" if method.exact else "<"


def ratio_text(value: float, kind: str) -> str:
    if kind == "?":
        return "n/a"
    text = "∞" if math.isinf(value) else f"{value:.3g}×"
    return text if kind == "=" else f"{kind} {text}"


def mean_std(values: np.ndarray, digits: int = 3) -> str:
    values = values[np.isfinite(values)]
    if values.size == 0:
        return "n/a"
    return f"{values.mean():.{digits}g} ± {values.std():.2g}"


def collect(grid: Grid, out: Path) -> dict[str, list[MethodSummary]]:
    """Every env × method of the grid with at least one finished run under ``out``."""
    table: dict[str, list[MethodSummary]] = {}
    for env in grid.envs:
        rows = []
        for algo in grid.algos:
            paths = [p for seed in grid.seeds
                     if (p := out / "benchmark" / env_folder_name(env) / f"{algo}_seed{seed}.csv").is_file()]
            if paths:
                rows.append(summarize([read_run(p) for p in paths], grid.threshold(env), env, algo, grid.families[algo],
                                      algo in grid.known_model))
        if rows:
            table[env] = rows
    return table


def write_csv(table: dict[str, list[MethodSummary]], baselines: list[str], path: Path) -> None:
    """``benchmark.csv``: one row per env × method."""
    fields = ["env", "algo", "family", "known_model", "seeds", "seeds_reached", "steps_to_threshold", "steps_mean",
              "steps_std", "steps_is_lower_bound", "final_success_train", "final_success_train_std",
              "final_success_test", "final_success_test_std", "final_cost_train", "final_cost_train_std",
              "final_cost_test", "final_cost_test_std", "model_steps"] + [f"ratio_vs_{b}" for b in baselines]
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fields)
        writer.writeheader()
        for rows in table.values():
            by_algo = {r.algo: r for r in rows}
            for r in rows:
                row = {"env": r.env, "algo": r.algo, "family": r.family, "known_model": r.known_model, "seeds": r.seeds,
                       "seeds_reached": r.reached, "steps_to_threshold": r.steps_text(), "steps_mean": r.steps_mean,
                       "steps_std": float(r.steps.std()), "steps_is_lower_bound": not r.exact,
                       "model_steps": float(r.final["model_steps"].mean())}
                for key in ("success_train", "success_test", "cost_train", "cost_test"):
                    values = r.final[key]
                    row[f"final_{key}"] = float(np.nanmean(values)) if np.isfinite(values).any() else ""
                    row[f"final_{key}_std"] = float(np.nanstd(values)) if np.isfinite(values).any() else ""
                for b in baselines:
                    row[f"ratio_vs_{b}"] = ratio_text(*ratio(r, by_algo[b])) if b in by_algo else ""
                writer.writerow(row)


def markdown(grid: Grid, table: dict[str, list[MethodSummary]], baselines: list[str], out: Path,
             images: dict[str, Path]) -> str:
    """The README block: method, commands, one table and one figure per env."""
    grid_file, out_text = display_path(grid.path), display_path(out)
    lines = [README_BEGIN, "## Benchmark against Stable-Baselines3", "",
             "Made by `scripts/benchmark.py` (method in its docstring and in `scripts/bench_grid/`):", "", "```",
             f"python scripts/benchmark.py --grid {grid_file} --out {out_text} --workers 2    # resumes; skips finished runs",
             f"python scripts/benchmark.py --grid {grid_file} --out {out_text} --report       # this table",
             "```", "",
             "Each run's CSV (`benchmark/<env>/<algo>_seed<k>.csv`) has a JSON beside it with the exact command "
             "that reproduces it, its hyperparameters and package versions. Evaluations use deterministic actions, "
             "one episode from every training and every held-out test condition, by the same function for every "
             "method. *env steps to threshold*: first evaluation whose train success rate reaches the threshold "
             "(mean ± std over seeds; `> B`: some seed never did within its budget, so ratios involving it are "
             "bounds). *× fewer steps than X*: X's env steps / this method's; `>`: lower bound, `<`: upper bound. "
             "Final values are each seed's last evaluation. † plans on the env's known model (its env steps do "
             "not count model queries). The trajectory agents' controllers exist for the training conditions only: "
             "on a test condition they run the controller of the training condition whose initial state is nearest.",
             "",
             "The PILQR paper (Chebotar et al. 2017) reports PILQR-MDGPS needing 25× fewer samples than DDPG and "
             "150× fewer than TRPO on its reacher; the ratios below are ours, measured on these tasks, whatever "
             "they are. PILQR-MDGPS is the row `mdgps_pilqr` (a neural-network policy, evaluated through the "
             "network, as `mdgps` and `gps`); `pilqr` trains per-condition TVLG controllers.",
             ""]
    for env, rows in table.items():
        threshold = grid.threshold(env)
        by_algo = {r.algo: r for r in rows}
        present = [b for b in baselines if b in by_algo]
        lines += [f"### {env}", "", f"Threshold: train success rate ≥ {threshold:g}.", "",
                  "| method | seeds | env steps to threshold | final train success | final test success | final cost "
                  "(train) | final cost (test) |" + "".join(f" × fewer steps than {b} |" for b in present),
                  "|---" * (7 + len(present)) + "|"]
        for r in rows:
            name = f"{r.algo} †" if r.known_model else r.algo
            lines.append(f"| {name} | {r.seeds} | {r.steps_text()} | {mean_std(r.final['success_train'])} | "
                         f"{mean_std(r.final['success_test'])} | {mean_std(r.final['cost_train'], 4)} | "
                         f"{mean_std(r.final['cost_test'], 4)} |"
                         + "".join(f" {ratio_text(*ratio(r, by_algo[b]))} |" for b in present))
        if env in images:
            lines += ["", f"![{env}]({images[env].name})"]
        lines.append("")
    lines.append(README_END)
    return "\n".join(lines) + "\n"


def update_readme(path: Path, block: str) -> None:
    """Replace the block between the markers of ``path`` (or append it); the rest of the file is kept."""
    text = path.read_text() if path.is_file() else ""
    if README_BEGIN in text and README_END in text:
        head, rest = text.split(README_BEGIN, 1)
        text = head + block.rstrip("\n") + rest.split(README_END, 1)[1]
    else:
        text = (text.rstrip("\n") + "\n\n" if text else "") + block
    path.write_text(text)


def write_report(grid: Grid, out: str | Path) -> dict[str, Path]:
    """Write ``benchmark.csv``, the block in ``README.md`` and ``benchmark_<env>.png`` under ``out``.

    :return: the paths written, by kind (``csv``, ``readme`` and one per env id).
    """
    out = Path(out)
    table = collect(grid, out)
    if not table:
        raise ScriptError(f"No finished runs of {grid.path} under {out / 'benchmark'}/: run the grid first.")
    baselines = [a for a in grid.algos if grid.families[a] == "baseline"]
    images = {env: plot_benchmark_curves({r.algo: r.curves for r in rows}, env,
                                         out / f"benchmark_{env_folder_name(env)}.png", threshold=grid.threshold(env))
              for env, rows in table.items()}
    write_csv(table, baselines, out / "benchmark.csv")
    update_readme(out / "README.md", markdown(grid, table, baselines, out, images))
    return {"csv": out / "benchmark.csv", "readme": out / "README.md", **images}
