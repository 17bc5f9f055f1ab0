"""Head-to-head benchmark: trajectory agents against SB3 / sb3-contrib baselines on the gps/* envs.

    python scripts/benchmark.py --workers 2                  # the default grid (hyperparams/benchmark.yml) -> results/
    python scripts/benchmark.py --report                     # only the tables and figures from the runs on disk
    python scripts/benchmark.py --quick                      # the seconds-long grid of the tests -> results/quick/
    python scripts/benchmark.py --envs gps/Reacher-v0 --algos sac --seeds 0      # one run of the grid
    python scripts/benchmark.py --ray-address local --workers 2                   # the same runs as Ray tasks
    python scripts/benchmark.py --verify --envs gps/Insertion2D-v0 --seeds 0      # rerun finished runs, compare

The grid (envs × algos × seeds, budgets, evaluation intervals, success thresholds) is a YAML file, see
``scripts/bench_grid/grid.py``. Trajectory agents (``gps_agents.ALGOS``) take their hyperparameters from
``scripts/hyperparams/<algo>.yml``, the baselines from ``scripts/hyperparams/baselines/<algo>.yml`` (the RL
Zoo's tuned MuJoCo settings); the baselines train on random training conditions (each reset draws one). Every
run is evaluated at fixed env-step intervals, deterministically, on every training and every held-out test
condition, by ``gps_agents.evaluation.evaluate_conditions`` (``scripts/bench_grid/run.py``). One CSV per run
under ``<out>/benchmark/<env>/<algo>_seed<k>.csv``, with a JSON beside it (settings, the command that
reproduces it); runs already there are skipped, so an interrupted grid resumes. Every run is seeded and
single-threaded (torch, numba). ``--report`` writes ``<out>/benchmark.csv``, the benchmark block of
``<out>/README.md`` and ``<out>/benchmark_<env>.png`` (``scripts/bench_grid/report.py``). ``--verify`` trains
the selected finished runs again in a scratch folder and records whether each CSV came out bit-identical
(``<out>/benchmark_reproducibility.md``, ``scripts/bench_grid/verify.py``).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless MuJoCo, also in the worker processes (inherited)

import argparse
from collections.abc import Sequence
from pathlib import Path

from bench_grid.execute import run_grid
from bench_grid.grid import ROOT, load_grid, select
from bench_grid.report import write_report
from common import HYPERPARAMS_DIR, HelpFormatter, ScriptError, run_cli

DEFAULT_GRID = HYPERPARAMS_DIR / "benchmark.yml"
QUICK_GRID = HYPERPARAMS_DIR / "benchmark_quick.yml"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="benchmark.py", formatter_class=HelpFormatter,
                                     description="Run the benchmark grid (resumable) and write its report.")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--grid", default=None, metavar="YAML", help=f"grid file (default: {DEFAULT_GRID.name})")
    source.add_argument("--quick", action="store_true", help=f"the tiny grid {QUICK_GRID.name} (seconds; for tests)")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="results folder (default: results/, with --quick results/quick/)")
    parser.add_argument("--workers", type=int, default=1,
                        help="runs at a time: processes of the local pool (1: in this process), or the CPUs of a "
                             "local Ray instance")
    parser.add_argument("--ray-address", default=None, metavar="ADDR",
                        help="run the runs as Ray tasks: 'local' starts a local instance with --workers CPUs, 'auto' "
                             "joins a running cluster (else starts a local one), or a cluster address "
                             "(needs the distributed extra)")
    parser.add_argument("--envs", nargs="+", default=None, metavar="ID", help="only these envs of the grid")
    parser.add_argument("--algos", nargs="+", default=None, help="only these algos of the grid")
    parser.add_argument("--seeds", nargs="+", type=int, default=None, help="only these seeds of the grid")
    parser.add_argument("--report", action="store_true", help="only aggregate the runs on disk (no training)")
    parser.add_argument("--no-report", action="store_true", help="run, but do not rewrite the report")
    parser.add_argument("--dry-run", action="store_true", help="list the runs and whether each is done")
    parser.add_argument("--verify", action="store_true",
                        help="train the selected finished runs again (scratch folder) and record whether each CSV is "
                             "bit-identical to the stored one (benchmark_reproducibility.md)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    if args.report and args.no_report:
        raise ScriptError("--report and --no-report exclude each other.")
    if args.verify and (args.report or args.dry_run):
        raise ScriptError("--verify reruns finished runs; it excludes --report and --dry-run.")
    grid_path = QUICK_GRID if args.quick else Path(args.grid) if args.grid else DEFAULT_GRID
    out = Path(args.out) if args.out else ROOT / "results" / ("quick" if args.quick else "")
    grid = load_grid(grid_path)
    runs = select(grid.runs, args.envs, args.algos, args.seeds)
    if args.dry_run:
        from bench_grid.run import is_done

        for spec in runs:
            status = "done" if is_done(spec, out) else "to run"
            print(f"{status:7s} {spec.name}: {spec.budget} env steps, evaluation every {spec.eval_freq}")
        return {"runs": runs}
    if args.verify:
        from bench_grid.verify import verify_runs

        checks = verify_runs(runs, out, workers=args.workers, ray_address=args.ray_address,
                             progress=not args.no_progress)
        for check in checks:
            print(f"{'identical' if check.identical else 'DIFFERS':9s} {check.env} {check.algo} seed {check.seed}"
                  + (f": {check.first_difference}" if check.first_difference else ""))
        print(f"wrote {out / 'benchmark_reproducibility.md'}")
        return {"checks": checks, "out": out}
    outcome = None
    if not args.report:
        outcome = run_grid(runs, out, workers=args.workers, ray_address=args.ray_address,
                           progress=not args.no_progress)
        print(f"{len(outcome.written)} run(s) written, {len(outcome.skipped)} already done, "
              f"{len(outcome.failed)} failed, under {out / 'benchmark'}/")
    written = {} if args.no_report else write_report(grid, out)
    for kind, path in written.items():
        print(f"wrote {path}" + ("" if kind in ("csv", "readme") else f" ({kind})"))
    if outcome is not None and outcome.failed:
        raise ScriptError("failed runs:\n" + "\n".join(f"  {spec.name}: {error}" for spec, error in outcome.failed))
    return {"outcome": outcome, "report": written, "out": out}


if __name__ == "__main__":
    run_cli(main)
