"""Where ``scripts/bench_pilqr.py`` keeps its runs, and how they are named and read back.

One CSV per (env, agent, seed) under ``results/pilqr/<env folder>/``, named ``<agent>[_<tag>]_seed<k>.csv``, with
the final controllers' noisy rollouts beside it as ``<same stem>_final.json``. The benchmark writes them
(:mod:`bench_pilqr`), the report reads them (:mod:`pilqr_report`); both find them here, so a test that points
``OUT`` elsewhere moves both.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
from common import env_folder_name

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "results" / "pilqr"
AGENTS = ("lqr_flm", "pilqr", "pi2")
FINAL_ROLLOUTS = 25  #: noisy rollouts of the final controllers per training condition
PLUG = "gps/Plug-v0"  #: the env of the rollout-success target
TAG = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")  #: a --tag: one file-name part, never containing "seed"
RUN_NAME = re.compile(r"(.+)_seed(\d+)")  #: a run CSV's stem: <agent>[_<tag>]_seed<k>


def env_dir(env_id: str) -> Path:
    """The folder of an env's runs."""
    return OUT / env_folder_name(env_id)


def named_runs(env_id: str) -> list[tuple[str, int, Path]]:
    """``(name, seed, CSV)`` of every run of the env, ``name`` being ``<agent>`` or ``<agent>_<tag>``."""
    folder = env_dir(env_id)
    matches = [(RUN_NAME.fullmatch(p.stem), p) for p in folder.glob("*_seed*.csv")] if folder.exists() else []
    return [(m.group(1), int(m.group(2)), p) for m, p in matches if m]


def run_path(env_id: str, agent: str, seed: int, tag: str | None = None) -> Path:
    """The run's CSV; a ``tag`` (a run with other env kwargs or another budget) goes between the agent and the seed,
    which keeps the run out of the report's comparison (it reads ``<agent>_seed<k>.csv``)."""
    name = agent if tag is None else f"{agent}_{tag}"
    return env_dir(env_id) / f"{name}_seed{seed}.csv"


def final_path(env_id: str, agent: str, seed: int, tag: str | None = None) -> Path:
    """The JSON of the run's final noisy rollouts, beside its CSV."""
    path = run_path(env_id, agent, seed, tag)
    return path.with_name(f"{path.stem}_final.json")


def run_files(env_id: str, name: str) -> list[tuple[int, Path]]:
    """``(seed, CSV)`` of every run named ``<name>_seed<k>.csv`` (``name``: an agent, or an agent and its tag), by
    seed."""
    return sorted((seed, p) for run, seed, p in named_runs(env_id) if run == name)


def load_runs(env_id: str, agent: str) -> list[list[dict]]:
    """Every seed's rows of the runs named ``agent`` (``<agent>`` or ``<agent>_<tag>``), by seed; empty cells are
    NaN."""
    runs = []
    for _, path in run_files(env_id, agent):
        with open(path) as fh:
            runs.append([{k: (json.loads(v) if k == "per_condition_success" else float(v) if v not in ("", "None")
                              else np.nan) for k, v in row.items()} for row in csv.DictReader(fh)])
    return runs


def final_rollout_success(env_id: str, agent: str) -> np.ndarray | None:
    """Each seed's final rollout success, or None unless every seed of the agent on the env has it."""
    paths = [final_path(env_id, agent, k) for k, _ in run_files(env_id, agent)]
    if not paths or not all(p.exists() for p in paths):
        return None
    return np.array([json.loads(p.read_text())["rollout_success"] for p in paths])


def envs_on_disk() -> list[str]:
    """The env ids with runs under ``results/pilqr/``: the issue's four in their report order, then any other."""
    order = ["gps/PointMassWall-v0", "gps/Insertion2D-v0", "gps/Plug-v0", "gps/Pusher-v0"]
    dirs = [d for d in OUT.iterdir() if d.is_dir() and any(d.glob("*.csv"))] if OUT.exists() else []
    # run_path writes "gps/X" as "gps-X"; other ids keep their name
    found = {"gps/" + d.name[4:] if d.name.startswith("gps-") else d.name for d in dirs}
    return sorted(found, key=lambda e: (order.index(e) if e in order else len(order), e))
