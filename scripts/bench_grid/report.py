"""Aggregating the benchmark runs: ``benchmark.csv``, a README table per env, a learning-curve PNG per env.

Per env and method, over its seeds:

* env steps to the threshold: per seed, the env steps of the first evaluation whose *train* success rate
  is at or above the env's ``success_threshold``; mean ± std over seeds. When a seed never gets there the
  entry is ``> B`` (B: the fewest env steps an unreached seed was evaluated at), and the mean with B put in
  for each unreached seed is a lower bound;
* final train and test success rate and cost: each seed's last evaluation;
* ratio against each baseline: baseline steps / method steps (how many times fewer env steps the method
  needs). When only the baseline has unreached seeds it is a lower bound (``> r``); when only the method
  has, an upper bound (``< r``); when both have, unknown (``n/a``);
* train success at equal env steps: each seed's last evaluation at or before E, the fewest env steps any
  learning method (not a known-model one) was run for on the env, so every method is compared on the same
  number of samples;
* the same steps and ratios for the env's ``report_thresholds``, lower bars that more seeds clear where the
  threshold itself leaves most ratios unknown.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from common import ScriptError, env_folder_name, mean_std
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
    curves = []
    final: dict[str, list[float]] = {k: [] for k in ("success_train", "success_test", "cost_train", "cost_test",
                                                     "model_steps")}
    for run in runs:
        train = run["train"]
        curves.append((np.array([r["env_steps"] for r in train]), np.array([r["success_rate"] for r in train]),
                       np.array([r["cost_mean"] for r in train])))
        for split in ("train", "test"):
            last = run[split][-1] if run.get(split) else None
            final[f"success_{split}"].append(last["success_rate"] if last else math.nan)
            final[f"cost_{split}"].append(last["cost_mean"] if last else math.nan)
        final["model_steps"].append(train[-1]["model_steps"])
    steps, mask = first_crossings(curves, threshold)
    return MethodSummary(env=env, algo=algo, family=family, known_model=known_model,
                         seeds=len(runs), reached=int(mask.sum()), steps=steps, reached_mask=mask,
                         final={k: np.array(v, dtype=np.float64) for k, v in final.items()}, curves=curves)


def first_crossings(curves: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]], threshold: float,
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Per seed, the env steps of the first evaluation with train success ≥ ``threshold`` (the last evaluated
    env steps where there is none), and whether there is one."""
    steps, reached = [], []
    for x, success, _ in curves:
        hit = np.flatnonzero(success >= threshold)
        steps.append(x[hit[0]] if hit.size else x[-1])
        reached.append(bool(hit.size))
    return np.array(steps, dtype=np.float64), np.array(reached, dtype=bool)


def at_threshold(summary: MethodSummary, threshold: float) -> MethodSummary:
    """The same runs judged against another train success threshold."""
    steps, mask = first_crossings(summary.curves, threshold)
    return replace(summary, steps=steps, reached_mask=mask, reached=int(mask.sum()))


def equal_steps(rows: Sequence[MethodSummary]) -> int:
    """The fewest env steps any learning method (known-model references aside, unless there are only those)
    was evaluated up to: the budget every method is compared at."""
    learners = [r for r in rows if not r.known_model] or list(rows)
    return int(min(x[-1] for r in learners for x, _, _ in r.curves))


def success_at(summary: MethodSummary, steps: int) -> np.ndarray:
    """Per seed, the train success rate of the last evaluation at or before ``steps`` env steps (NaN if none)."""
    values = []
    for x, success, _ in summary.curves:
        upto = np.flatnonzero(x <= steps)
        values.append(success[upto[-1]] if upto.size else math.nan)
    return np.array(values, dtype=np.float64)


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


def by_threshold(grid: Grid, env: str, rows: list[MethodSummary]) -> dict[float, list[MethodSummary]]:
    """The env's rows judged against its success threshold, then against each of its report thresholds."""
    return {grid.threshold(env): rows, **{t: [at_threshold(r, t) for r in rows] for t in grid.report_thresholds(env)}}


def write_csv(grid: Grid, table: dict[str, list[MethodSummary]], baselines: list[str], path: Path) -> None:
    """``benchmark.csv``: one row per env × threshold × method (the env's success threshold first)."""
    fields = ["env", "threshold", "algo", "family", "known_model", "seeds", "seeds_reached", "steps_to_threshold",
              "steps_mean", "steps_std", "steps_is_lower_bound", "equal_steps", "success_train_at_equal_steps",
              "success_train_at_equal_steps_std", "final_success_train", "final_success_train_std",
              "final_success_test", "final_success_test_std", "final_cost_train", "final_cost_train_std",
              "final_cost_test", "final_cost_test_std", "model_steps"] + [f"ratio_vs_{b}" for b in baselines]
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fields)
        writer.writeheader()
        for env, env_rows in table.items():
            budget = equal_steps(env_rows)
            for threshold, rows in by_threshold(grid, env, env_rows).items():
                by_algo = {r.algo: r for r in rows}
                for r in rows:
                    at_budget = success_at(r, budget)
                    row = {"env": r.env, "threshold": threshold, "algo": r.algo, "family": r.family,
                           "known_model": r.known_model, "seeds": r.seeds, "seeds_reached": r.reached,
                           "steps_to_threshold": r.steps_text(), "steps_mean": r.steps_mean,
                           "steps_std": float(r.steps.std()), "steps_is_lower_bound": not r.exact,
                           "equal_steps": budget, "success_train_at_equal_steps": float(np.nanmean(at_budget)),
                           "success_train_at_equal_steps_std": float(np.nanstd(at_budget)),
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
             "*train success at E steps*: each seed's last evaluation at or before E, the smallest budget of a "
             "learning method on the env, so all are compared on the same number of samples. "
             "Final values are each seed's last evaluation. † plans on the env's known model (its env steps do "
             "not count model queries). The trajectory agents' controllers exist for the training conditions only: "
             "on a test condition they run the controller of the training condition whose initial state is nearest. "
             "Where few seeds reach the threshold, a second table gives the steps and ratios for a lower one.",
             "",
             "The PILQR paper (Chebotar et al. 2017) reports PILQR-MDGPS needing 25× fewer samples than DDPG and "
             "150× fewer than TRPO on its reacher; the ratios below are ours, measured on these tasks, whatever "
             "they are. PILQR-MDGPS is the row `mdgps_pilqr` (a neural-network policy, evaluated through the "
             "network, as `mdgps` and `gps`); `pilqr` trains per-condition TVLG controllers.",
             ""]
    for env, env_rows in table.items():
        budget = equal_steps(env_rows)
        lines += [f"### {env}", ""]
        for k, (threshold, rows) in enumerate(by_threshold(grid, env, env_rows).items()):
            by_algo = {r.algo: r for r in rows}
            present = [b for b in baselines if b in by_algo]
            ratios = "".join(f" × fewer steps than {b} |" for b in present)
            if k == 0:
                lines += [f"Threshold: train success rate ≥ {threshold:g}.", "",
                          f"| method | seeds | env steps to threshold | train success at {budget} steps | final train "
                          "success | final test success | final cost (train) | final cost (test) |" + ratios,
                          "|---" * (8 + len(present)) + "|"]
            else:
                lines += ["", f"Lower threshold: train success rate ≥ {threshold:g}.", "",
                          "| method | seeds | env steps to threshold |" + ratios, "|---" * (3 + len(present)) + "|"]
            for r in rows:
                name = f"{r.algo} †" if r.known_model else r.algo
                cells = [name, str(r.seeds), r.steps_text()]
                if k == 0:
                    cells += [mean_std(success_at(r, budget)), mean_std(r.final["success_train"]),
                              mean_std(r.final["success_test"]), mean_std(r.final["cost_train"], 4),
                              mean_std(r.final["cost_test"], 4)]
                cells += [ratio_text(*ratio(r, by_algo[b])) for b in present]
                lines.append("| " + " | ".join(cells) + " |")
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
    write_csv(grid, table, baselines, out / "benchmark.csv")
    update_readme(out / "README.md", markdown(grid, table, baselines, out, images))
    return {"csv": out / "benchmark.csv", "readme": out / "README.md", **images}
