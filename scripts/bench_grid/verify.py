"""Reproducibility check: rerun finished runs of the grid and compare them with the stored CSVs.

``benchmark.py --verify`` reruns the selected runs that are already on disk into a scratch folder and compares
each CSV with the stored one, every cell except the wall-clock columns (``train_s``, ``eval_s``) as text, so the
check is bit-exact. The outcome of every run checked so far is kept in ``<out>/benchmark_reproducibility.csv``
(a rerun of the same run replaces its row) and written out as ``<out>/benchmark_reproducibility.md``.
"""

from __future__ import annotations

import csv
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from common import ScriptError, package_versions, write_report

from bench_grid.execute import run_grid
from bench_grid.grid import RunSpec, display_path
from bench_grid.run import WALL_FIELDS, is_done

RECORD_FIELDS = ["env", "algo", "seed", "identical", "rows", "first_difference", "checked", "versions"]


@dataclass
class Check:
    """The outcome of rerunning one run."""

    env: str
    algo: str
    seed: int
    rows: int  # rows of the stored CSV
    first_difference: str  # "" when identical
    checked: str  # when
    versions: str  # the packages of the rerun

    @property
    def identical(self) -> bool:
        return not self.first_difference


def stored_rows(path: Path) -> list[dict[str, str]]:
    """A run's CSV rows as text, without the wall-clock columns."""
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in WALL_FIELDS} for row in csv.DictReader(fh)]


def first_difference(stored: list[dict[str, str]], rerun: list[dict[str, str]]) -> str:
    """Where two runs' rows first differ, in words ("" when they are identical)."""
    for i, (a, b) in enumerate(zip(stored, rerun, strict=False)):  # a length change is reported below
        for key in a:
            if a[key] != b.get(key):
                return f"row {i} ({a.get('split')} at {a.get('env_steps')} env steps): {key} {a[key]} vs {b.get(key)}"
    if len(stored) != len(rerun):
        return f"{len(stored)} rows stored vs {len(rerun)} rerun"
    return ""


def verify_runs(runs: list[RunSpec], out: str | Path, workers: int = 1, ray_address: str | None = None,
                progress: bool = True) -> list[Check]:
    """Rerun each finished run of ``runs`` (stored under ``out``) in a scratch folder and compare.

    :param runs: the runs to check; those not on disk under ``out`` are an error (run them first).
    :param out: the results folder holding the stored runs.
    :return: one :class:`Check` per run, in the order of ``runs``; also merged into ``out``'s record.
    """
    out = Path(out)
    missing = [spec.name for spec in runs if not is_done(spec, out)]
    if missing:
        raise ScriptError(f"--verify reruns finished runs only; not under {out / 'benchmark'}/: "
                          + ", ".join(missing) + ". Run them first, or select others with --envs/--algos/--seeds.")
    if not runs:
        raise ScriptError("--verify: no runs selected.")
    versions = ", ".join(f"{k} {v}" for k, v in package_versions().items())
    with tempfile.TemporaryDirectory(prefix="benchmark_verify_") as scratch:
        outcome = run_grid(runs, scratch, workers=workers, ray_address=ray_address, progress=progress)
        if outcome.failed:
            raise ScriptError("reruns failed:\n" + "\n".join(f"  {spec.name}: {err}" for spec, err in outcome.failed))
        checks = []
        for spec in runs:
            stored, rerun = stored_rows(spec.csv_path(out)), stored_rows(spec.csv_path(scratch))
            checks.append(Check(env=spec.env, algo=spec.algo, seed=spec.seed, rows=len(stored),
                                first_difference=first_difference(stored, rerun),
                                checked=time.strftime("%Y-%m-%d %H:%M"), versions=versions))
    write_record(checks, out)
    return checks


def write_record(checks: list[Check], out: Path) -> None:
    """Merge ``checks`` into ``benchmark_reproducibility.csv`` and rewrite its markdown view."""
    path = out / "benchmark_reproducibility.csv"
    record: dict[tuple[str, str, str], dict[str, str]] = {}
    if path.is_file():
        with open(path, newline="") as fh:
            record = {(r["env"], r["algo"], r["seed"]): r for r in csv.DictReader(fh)}
    for check in checks:
        row = {k: str(v) for k, v in {**asdict(check), "identical": check.identical}.items()}
        record[row["env"], row["algo"], row["seed"]] = row
    rows = [record[key] for key in sorted(record)]
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, RECORD_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    same = sum(r["identical"] == "True" for r in rows)
    lines = ["# Benchmark reproducibility", "",
             "Made by `scripts/benchmark.py --verify` (`scripts/bench_grid/verify.py`): each run below was trained "
             "again with the same seed and settings and its CSV compared with the stored one, every cell but the "
             "wall-clock columns, as text (bit-exact).", "",
             "```", f"python scripts/benchmark.py --verify --out {display_path(out)} --envs ... --algos ... --seeds ...",
             "```", "", f"**{same} of {len(rows)} reruns identical.**", "",
             "| env | method | seed | identical | rows | first difference | checked |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['env']} | {r['algo']} | {r['seed']} | {'yes' if r['identical'] == 'True' else '**no**'} | "
              f"{r['rows']} | {r['first_difference'] or '—'} | {r['checked']} |" for r in rows]
    lines += ["", "Packages of the reruns: " + "; ".join(sorted({r["versions"] for r in rows})) + "."]
    write_report(out / "benchmark_reproducibility.md", "\n".join(lines) + "\n")  # keeps a "## Reading"
