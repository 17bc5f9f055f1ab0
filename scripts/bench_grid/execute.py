"""Running the grid's runs: in this process, in a local process pool (spawn), or as Ray tasks.

Workers only compute (:func:`bench_grid.run.execute_run` returns plain data); this process writes every
result (:func:`bench_grid.run.write_run`), so a Ray cluster needs no shared file system and an interrupted
grid leaves only finished runs behind. Runs already on disk are skipped.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from common import ScriptError
from tqdm.auto import tqdm

from bench_grid.grid import ROOT, RunSpec
from bench_grid.run import RunResult, execute_run, is_done, write_run

SCRIPTS = ROOT / "scripts"


@dataclass
class GridOutcome:
    """What a call of :func:`run_grid` did."""

    written: list[Path] = field(default_factory=list)
    skipped: list[RunSpec] = field(default_factory=list)
    failed: list[tuple[RunSpec, str]] = field(default_factory=list)


def _worker_init() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")


def _inline(pending: list[RunSpec], out: Path) -> Iterator[tuple[RunSpec, RunResult | BaseException]]:
    for spec in pending:
        try:
            yield spec, execute_run(spec, out)
        except Exception as err:
            yield spec, err


def _pool(pending: list[RunSpec], out: Path, workers: int) -> Iterator[tuple[RunSpec, RunResult | BaseException]]:
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_worker_init) as pool:
        futures = {pool.submit(execute_run, spec, out): spec for spec in pending}
        for future in as_completed(futures):
            error = future.exception()
            yield futures[future], error if error is not None else future.result()


def _ray_init(ray, address: str, workers: int) -> bool:
    """Connect to (or start) a Ray instance; return whether this call started it."""
    if ray.is_initialized():
        return False
    paths = os.pathsep.join([str(SCRIPTS), str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    local_env = {"env_vars": {"PYTHONPATH": paths, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}}
    if address == "local":
        ray.init(num_cpus=workers, runtime_env=local_env, include_dashboard=False, log_to_driver=False)
        return True
    if address == "auto":
        try:
            ray.init(address="auto", runtime_env=local_env, log_to_driver=False)
            return True
        except ConnectionError:
            print("benchmark.py: no running Ray cluster found; starting a local instance", file=sys.stderr)
            ray.init(num_cpus=workers, runtime_env=local_env, include_dashboard=False, log_to_driver=False)
            return True
    # a remote cluster: ship the checkout as the working directory (it must have the project's dependencies)
    ray.init(address=address, log_to_driver=False, runtime_env={
        "working_dir": str(ROOT), "excludes": [".venv/", "results/", "logs/", ".git/", "demo_output/"],
        "env_vars": {"PYTHONPATH": "scripts:.", "MUJOCO_GL": "egl"}})
    return True


def _ray(pending: list[RunSpec], out: Path, address: str, workers: int,
         ) -> Iterator[tuple[RunSpec, RunResult | BaseException]]:
    try:
        import ray
    except ImportError as err:
        raise ScriptError("--ray-address needs Ray: pip install -e '.[distributed]' (or pip install 'ray>=2.9').") from err
    started = _ray_init(ray, address, workers)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(execute_run)
        refs = {task.remote(spec, out): spec for spec in pending}
        remaining = list(refs)
        while remaining:
            done, remaining = ray.wait(remaining, num_returns=1)
            try:
                yield refs[done[0]], ray.get(done[0])
            except Exception as err:  # ray.exceptions.RayTaskError wraps the worker's exception
                yield refs[done[0]], err
    finally:
        if started:
            ray.shutdown()


def run_grid(runs: Iterable[RunSpec], out: str | Path, workers: int = 1, ray_address: str | None = None,
             progress: bool = True) -> GridOutcome:
    """Run every run not yet on disk under ``out``; write each result as it arrives.

    :param runs: the runs (e.g. ``load_grid(path).runs``).
    :param out: the results folder (CSV files go to ``out/benchmark/<env>/``).
    :param workers: processes of the local pool (1: run in this process); with Ray, the CPUs of a local instance.
    :param ray_address: ``None`` for the local pool; ``local`` to start a local Ray instance, ``auto`` to join a
        running cluster (or start a local instance), or a cluster address.
    :param progress: show a tqdm bar over the runs.
    :return: what was written, skipped and what failed (with the error).
    """
    out = Path(out)
    runs = list(runs)
    outcome = GridOutcome()
    pending = []
    for spec in runs:
        (outcome.skipped if is_done(spec, out) else pending).append(spec)
    if workers < 1:
        raise ScriptError(f"--workers must be at least 1, got {workers}.")
    if ray_address is not None:
        results = _ray(pending, out, ray_address, workers)
    elif workers == 1 or len(pending) <= 1:
        results = _inline(pending, out)
    else:
        results = _pool(pending, out, min(workers, len(pending)))
    with tqdm(total=len(runs), initial=len(outcome.skipped), unit="run", disable=not progress,
              desc="benchmark") as bar:
        for spec, result in results:
            if isinstance(result, BaseException):
                outcome.failed.append((spec, f"{type(result).__name__}: {result}"))
                bar.write(f"FAILED {spec.name}: {type(result).__name__}: {result}")
            else:
                outcome.written.append(write_run(result, out))
            bar.set_postfix_str(spec.name)
            bar.update()
    return outcome
