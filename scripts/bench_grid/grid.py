"""The benchmark grid: a YAML file of envs × algorithms × seeds with budgets and evaluation intervals.

Top-level keys (see ``scripts/hyperparams/benchmark.yml``):

* ``seeds``: list of ints.
* ``algos``: names from ``gps_agents.ALGOS`` (trajectory agents) or ``BASELINES`` (SB3 baselines).
* ``known_model``: algos that plan on the env's true model (marked as references in the report).
* ``envs``: env id -> ``success_threshold`` (train success rate that counts as solved), ``budget`` and
  ``eval_freq`` (env steps; an int, or a mapping from an algo name or a family, ``trajectory`` or
  ``baseline``, to an int), optional ``env_kwargs``, ``hyperparams`` (algo -> overrides on this env) and
  ``report_thresholds`` (further train success rates the report gives env steps and ratios for; the runs do not
  depend on them).
* ``hyperparams``: algo -> overrides on every env (an env's own entry wins).
* ``variants``: name -> ``algo`` (a trajectory agent or baseline) and ``hyperparams``: a method of its own in the
  grid, e.g. PILQR-MDGPS as ``mdgps`` with ``local: pilqr``. It is listed under ``algos`` by its name, reads its
  base algo's hyperparameter file, and its ``hyperparams`` sit below the grid's and the env's overrides.

A trajectory agent without a budget uses its hyperparameter file's ``n_timesteps``.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from common import ScriptError, algos, check_env_id, env_folder_name, load_hyperparams

from bench_grid.baselines import BASELINES, load_baseline_hyperparams

ROOT = Path(__file__).resolve().parents[2]
GRID_KEYS = {"seeds", "algos", "known_model", "envs", "hyperparams", "variants"}
VARIANT_KEYS = {"algo", "hyperparams"}
ENV_KEYS = {"success_threshold", "budget", "eval_freq", "env_kwargs", "hyperparams", "report_thresholds"}
FAMILIES = ("trajectory", "baseline")


@dataclass(frozen=True)
class RunSpec:
    """One run of the grid: an algorithm on an env with a seed, its budget and evaluation interval."""

    algo: str
    env: str
    seed: int
    family: str
    budget: int
    eval_freq: int
    grid_file: str
    overrides: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)
    env_kwargs: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)
    base: str = ""  #: a variant's base algo ("" for a plain algo)

    @property
    def agent(self) -> str:
        """The algo that is built and whose hyperparameter file is read (the base algo of a variant)."""
        return self.base or self.algo

    @property
    def name(self) -> str:
        return f"{self.env} {self.algo} seed {self.seed}"

    def csv_path(self, out: str | Path) -> Path:
        """``<out>/benchmark/<env>/<algo>_seed<k>.csv``."""
        return Path(out) / "benchmark" / env_folder_name(self.env) / f"{self.algo}_seed{self.seed}.csv"

    def command(self, out: str | Path) -> str:
        """The command that reruns exactly this run (into ``out``)."""
        return (f"python scripts/benchmark.py --grid {self.grid_file} --envs {self.env} --algos {self.algo} "
                f"--seeds {self.seed} --out {display_path(out)} --no-report")


@dataclass
class Grid:
    """A parsed grid file."""

    path: Path
    seeds: list[int]
    algos: list[str]
    families: dict[str, str]  # algo -> "trajectory" or "baseline"
    known_model: list[str]
    envs: dict[str, dict[str, Any]]
    runs: list[RunSpec]

    def threshold(self, env_id: str) -> float:
        return float(self.envs[env_id]["success_threshold"])

    def report_thresholds(self, env_id: str) -> list[float]:
        """The env's further thresholds for the report (the runs do not depend on them)."""
        return [float(t) for t in self.envs[env_id].get("report_thresholds") or []]


def display_path(path: str | Path) -> str:
    """``path`` relative to the repository root when it lies inside it (commands stay portable)."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def family_of(algo: str, variants: dict[str, str] | None = None) -> str:
    """``trajectory`` for ``gps_agents.ALGOS``, ``baseline`` for ``BASELINES``, a variant's base family for a
    name in ``variants`` (name -> base algo); a clear error otherwise."""
    if algo in algos():
        return "trajectory"
    if algo in BASELINES:
        return "baseline"
    if variants and algo in variants:
        return family_of(variants[algo])
    known = sorted(algos()) + sorted(BASELINES) + sorted(variants or {})
    close = difflib.get_close_matches(algo, known, n=2)
    hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    raise ScriptError(f"Unknown algo {algo!r}.{hint} Trajectory agents: {', '.join(sorted(algos()))}; "
                      f"baselines: {', '.join(sorted(BASELINES))}.")


def _check_keys(table: dict, allowed: set[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), sorted(allowed), n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise ScriptError(f"Unknown key {key!r} in {where}.{hint} Valid keys: {', '.join(sorted(allowed))}.")


def _per_algo(value: Any, algo: str, family: str, what: str, where: str, variants: dict[str, str]) -> int | None:
    """An int setting, either one for all algos or looked up by algo name, then by family."""
    if value is None:
        return None
    if isinstance(value, dict):
        _check_keys(value, set(algos()) | set(BASELINES) | set(variants) | set(FAMILIES), f"{where} {what}")
        value = value.get(algo, value.get(family))
        if value is None:
            return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) != value or value < 1:
        raise ScriptError(f"{where}: {what} of {algo} must be a positive whole number of env steps, got {value!r}.")
    return int(value)


def _overrides(table: Any, algo: str, where: str, variants: dict[str, str]) -> dict[str, Any]:
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise ScriptError(f"{where}: hyperparams must map algo names to hyperparameter overrides.")
    for name in table:
        family_of(name, variants)
    entry = table.get(algo) or {}
    if not isinstance(entry, dict):
        raise ScriptError(f"{where}: hyperparams of {algo} must be a mapping.")
    return dict(entry)


def _trajectory_settings(algo: str, env_id: str, overrides: dict[str, Any], env_kwargs: dict[str, Any],
                         ) -> int | None:
    """Check a trajectory agent's hyperparameters; return its file's ``n_timesteps`` (the fallback budget)."""
    hyperparams, source = load_hyperparams(algo, env_id, overrides=overrides or None)
    own_kwargs = hyperparams.get("env_kwargs") or {}
    if own_kwargs and own_kwargs != env_kwargs:
        raise ScriptError(f"{source} sets env_kwargs {own_kwargs} for {algo}; the benchmark builds every method's "
                          f"env from the grid's env_kwargs ({env_kwargs}) so all see the same task.")
    n = hyperparams.get("n_timesteps")
    return None if n is None else int(n)


def _check_report_thresholds(values: Any, threshold: float, where: str) -> None:
    if values is None:
        return
    if not isinstance(values, list) or not all(
            not isinstance(t, bool) and isinstance(t, (int, float)) and 0 < t <= 1 for t in values):
        raise ScriptError(f"{where}: report_thresholds must be a list of numbers in (0, 1], got {values!r}.")
    if len(set(values) | {threshold}) != len(values) + 1:
        raise ScriptError(f"{where}: report_thresholds {values} repeat each other or success_threshold {threshold}.")


def _variants(table: Any, where: str) -> dict[str, dict[str, Any]]:
    """The grid's ``variants``: name -> ``{"algo": base, "hyperparams": {...}}``, checked."""
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise ScriptError(f"{where}: variants must map names to {{algo: ..., hyperparams: {{...}}}}.")
    out = {}
    for name, entry in table.items():
        if name in algos() or name in BASELINES:
            raise ScriptError(f"{where}: variant {name!r} has the name of an algo; give it a name of its own.")
        if not isinstance(entry, dict) or "algo" not in entry:
            raise ScriptError(f"{where}: variant {name!r} needs an 'algo' (its base) and optional 'hyperparams'.")
        _check_keys(entry, VARIANT_KEYS, f"{where} variant {name!r}")
        family_of(entry["algo"])
        hyperparams = entry.get("hyperparams") or {}
        if not isinstance(hyperparams, dict):
            raise ScriptError(f"{where}: hyperparams of variant {name!r} must be a mapping.")
        out[name] = {"algo": entry["algo"], "hyperparams": dict(hyperparams)}
    return out


def load_grid(path: str | Path) -> Grid:
    """Parse and check a grid file: every key, algo, env id and hyperparameter override.

    :param path: the YAML file.
    :return: the grid with one :class:`RunSpec` per (env, algo, seed), in env, algo, seed order.
    """
    path = Path(path)
    if not path.is_file():
        raise ScriptError(f"Grid file {path} does not exist.")
    try:
        table = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ScriptError(f"{path} is not valid YAML: {err}") from err
    if not isinstance(table, dict):
        raise ScriptError(f"{path} must be a mapping with keys {', '.join(sorted(GRID_KEYS))}.")
    _check_keys(table, GRID_KEYS, str(path))
    for key in ("seeds", "algos", "envs"):
        if not table.get(key):
            raise ScriptError(f"{path} needs a non-empty {key!r}.")
    seeds = table["seeds"]
    if not isinstance(seeds, list) or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        raise ScriptError(f"{path}: seeds must be a list of non-negative ints, got {seeds!r}.")
    variant_settings = _variants(table.get("variants"), str(path))
    variants = {name: v["algo"] for name, v in variant_settings.items()}
    algo_names = list(table["algos"])
    families = {a: family_of(a, variants) for a in algo_names}
    known_model = list(table.get("known_model") or [])
    for algo in known_model:
        family_of(algo, variants)
    if not isinstance(table["envs"], dict):
        raise ScriptError(f"{path}: envs must map env ids to their settings.")
    grid_file = display_path(path)
    runs: list[RunSpec] = []
    envs: dict[str, dict[str, Any]] = {}
    for env_id, settings in table["envs"].items():
        check_env_id(env_id)
        settings = dict(settings or {})
        where = f"{path} [{env_id}]"
        _check_keys(settings, ENV_KEYS, where)
        threshold = settings.get("success_threshold")
        if isinstance(threshold, bool) or not isinstance(threshold, (int, float)) or not 0 < threshold <= 1:
            raise ScriptError(f"{where}: success_threshold must be a number in (0, 1], got {threshold!r}.")
        _check_report_thresholds(settings.get("report_thresholds"), threshold, where)
        env_kwargs = dict(settings.get("env_kwargs") or {})
        envs[env_id] = settings
        for algo in algo_names:
            family, agent = families[algo], variants.get(algo, algo)
            overrides = {**(variant_settings[algo]["hyperparams"] if algo in variants else {}),
                         **_overrides(table.get("hyperparams"), algo, str(path), variants),
                         **_overrides(settings.get("hyperparams"), algo, where, variants)}
            if family == "trajectory":
                fallback = _trajectory_settings(agent, env_id, overrides, env_kwargs)
            else:
                load_baseline_hyperparams(agent, env_id, overrides)  # checks the keys now, not in a worker
                fallback = None
            budget = _per_algo(settings.get("budget"), algo, family, "budget", where, variants) or fallback
            if budget is None:
                raise ScriptError(f"{where}: no budget for {algo} (give budget: {{{algo}: STEPS}} or {{{family}: STEPS}}).")
            eval_freq = _per_algo(settings.get("eval_freq"), algo, family, "eval_freq", where, variants)
            if eval_freq is None:
                raise ScriptError(f"{where}: no eval_freq for {algo}.")
            for seed in seeds:
                runs.append(RunSpec(algo=algo, env=env_id, seed=int(seed), family=family, budget=budget,
                                    eval_freq=eval_freq, grid_file=grid_file, overrides=overrides,
                                    env_kwargs=env_kwargs, base=variants.get(algo, "")))
    return Grid(path=path, seeds=list(seeds), algos=algo_names, families=families, known_model=known_model, envs=envs,
                runs=runs)


def select(runs: list[RunSpec], envs: list[str] | None = None, algos_: list[str] | None = None,
           seeds: list[int] | None = None) -> list[RunSpec]:
    """The runs matching the filters (``None``: no filter); a filter value the grid lacks is an error."""
    for values, present, what in ((envs, {r.env for r in runs}, "env"), (algos_, {r.algo for r in runs}, "algo"),
                                  (seeds, {r.seed for r in runs}, "seed")):
        for value in values or []:
            if value not in present:
                raise ScriptError(f"--{what}s {value!r} is not in the grid (it has {', '.join(map(str, sorted(present)))}).")
    return [r for r in runs if (envs is None or r.env in envs) and (algos_ is None or r.algo in algos_)
            and (seeds is None or r.seed in seeds)]
