"""Env speed: steps per second of every registered env and the Python overhead of ``env.step``.

    nice -n 19 python scripts/bench_envs.py                       # every env, writes results/env_speed.md
    nice -n 19 python scripts/bench_envs.py --env gps/Walker-v0 --steps 500 --blocks 5 --out /tmp/bench

What is timed, per env (``gym.make(id)``, random actions drawn uniformly from the action space beforehand):

* **step**: one ``env.step(a)`` through the ``gym.make`` wrappers (TimeLimit, OrderEnforcing, the passive
  checker), timed call by call with ``time.perf_counter``; and the same on ``env.unwrapped``.
  Resets at the horizon are *not* in the step times: they are timed separately (``reset`` column).
* **bare** (MuJoCo envs): exactly the MuJoCo calls that the step makes, replayed directly on the same
  model, on an ``MjData`` set to the same qpos, qvel and ctrl (untimed), with the same arguments. The calls
  are recorded by wrapping every ``mujoco.mj_*`` function during one traced step (the list is printed and
  written to the report): ``mj_step`` × frame_skip plus whatever kinematics the state map runs.
  **kernel** (analytic envs): one call of the env's numba ``jit_step(x, u, jit_params, out)``.
* **overhead** = step − bare (or − kernel), paired: every step is followed at once by the bare replay of
  the state it started from, the overhead of a block is the median of the per-step differences, and the
  table gives the median over blocks (a load burst on the shared machine hits a step and its replay
  alike). The target is an overhead ≤ 30 µs per step (wrapped ``env.step``).

The report records the load average before and after, and the git commit.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import envs  # registers gps/*; ENV_IDS

ROOT = Path(__file__).resolve().parent.parent
TARGET_US = 30.0


class CallRecorder:
    """Wraps every ``mujoco.mj_*`` function while active and records the calls (name, args, kwargs)."""

    def __init__(self) -> None:
        import mujoco

        self.mujoco = mujoco
        self.calls: list[tuple[str, tuple, dict]] = []
        self._saved: dict[str, object] = {}

    def __enter__(self) -> CallRecorder:
        for name in dir(self.mujoco):
            fn = getattr(self.mujoco, name)
            if name.startswith("mj_") and callable(fn):
                self._saved[name] = fn
                setattr(self.mujoco, name, self._wrap(name, fn))
        return self

    def _wrap(self, name, fn):
        def wrapper(*args, **kwargs):
            self.calls.append((name, args, kwargs))
            return fn(*args, **kwargs)
        return wrapper

    def __exit__(self, *exc) -> None:
        for name, fn in self._saved.items():
            setattr(self.mujoco, name, fn)


def mujoco_replay(env, scratch):
    """Record the MuJoCo calls of one step of ``env`` (a fresh episode, untimed) and return a function that
    makes the same calls, with ``env.data`` replaced by ``scratch``, and a readable list of them."""
    import mujoco

    u = env.unwrapped
    env.reset(seed=0, options={"condition": 0})
    a = np.zeros(env.action_space.shape, dtype=np.float32)
    env.step(a)  # the passive checker's first-step checks are not part of the traced step
    with CallRecorder() as rec:
        env.step(a)
    funcs, calls = [], []
    for name, args, kwargs in rec.calls:
        args = tuple(scratch if x is u.data else x for x in args)
        funcs.append((getattr(mujoco, name), args, kwargs))
        shown = ", ".join(f"{k}={v}" for k, v in kwargs.items())
        calls.append(f"{name}({shown})" if shown else name)

    def replay() -> None:
        for fn, args, kwargs in funcs:
            fn(*args, **kwargs)

    return replay, calls


def run_block(env, actions, replay_fn, rng):
    """One block: ``len(actions)`` wrapped steps, then as many unwrapped steps. Each step is followed at once
    by the bare work of the same state (and, for wrapped steps, by the step's cost evaluation alone), so a
    step and its bare replay see the same machine load. Returns per-step times (s) and the reset times."""
    u = env.unwrapped
    T = u.horizon
    n = len(actions)
    times = {k: np.full(n, np.nan) for k in ("wrapped", "unwrapped", "bare_w", "bare_u", "cost")}
    resets = []
    clock = time.perf_counter
    low, high = u.action_space.low, u.action_space.high
    for target, step_key, bare_key in ((env, "wrapped", "bare_w"), (u, "unwrapped", "bare_u")):
        t = T
        for i in range(n):
            if t == T:
                started = clock()
                env.reset(seed=int(rng.integers(1 << 31)))
                resets.append(clock() - started)
                t = 0
            a = actions[i]
            x, ua = u._state.copy(), np.clip(a.astype(np.float64), low, high)
            started = clock()
            target.step(a)
            times[step_key][i] = clock() - started
            if replay_fn is not None:
                bare_fn, set_state = replay_fn
                set_state(x, ua)
                started = clock()
                bare_fn()
                times[bare_key][i] = clock() - started
            if target is env:  # the step's own cost evaluation (part of the overhead)
                X, U, tt = x[None, None], ua[None, None], np.array([t])
                started = clock()
                u._cost_terms(X, U, tt, derivatives=False)
                times["cost"][i] = clock() - started
            t += 1
    return times, resets


def bench_env(env_id: str, steps: int, blocks: int, seed: int) -> dict:
    env = gym.make(env_id)
    u = env.unwrapped
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    is_mujoco = hasattr(u, "model") and hasattr(u, "data")
    if is_mujoco:
        import mujoco

        scratch = mujoco.MjData(u.model)
        nv = u.model.nv
        replay, calls = mujoco_replay(env, scratch)

        def set_state(x, a):
            scratch.qpos[:], scratch.qvel[:], scratch.ctrl[:] = x[:nv], x[nv:2 * nv], a

        replay_fn = (replay, set_state)
        kind = f"MuJoCo, frame_skip {u.frame_skip}"
    elif getattr(u, "jit_step", None) is not None:
        out = np.empty(u.state_space.shape)
        params = u.jit_params
        holder = {}

        def set_state(x, a):
            holder["x"], holder["u"] = np.ascontiguousarray(x), np.ascontiguousarray(a)

        def kernel():
            u.jit_step(holder["x"], holder["u"], params, out)

        set_state(u.initial_state(0), np.zeros(low.shape))
        kernel()  # compile outside the timing
        replay_fn, calls, kind = (kernel, set_state), ["jit_step"], "analytic (numba kernel)"
    else:
        replay_fn, calls, kind = None, [], "analytic"
    env.reset(seed=seed, options={"condition": 0})  # sticky: every episode (and the bare replay) on condition 0
    for _ in range(3):  # warm-up: first-step checks, caches
        env.step(env.action_space.sample())
    keys = ("wrapped", "unwrapped", "bare", "cost", "reset", "throughput", "overhead", "unwrapped_overhead")
    per_block = {k: [] for k in keys}
    for _ in range(blocks):
        actions = rng.uniform(low, high, size=(steps, low.size)).astype(np.float32)
        tm, r = run_block(env, actions, replay_fn, rng)
        per_block["wrapped"].append(np.median(tm["wrapped"]))
        per_block["unwrapped"].append(np.median(tm["unwrapped"]))
        per_block["bare"].append(np.median(tm["bare_w"]))  # NaN without a replay
        per_block["overhead"].append(np.median(tm["wrapped"] - tm["bare_w"]))  # paired, step by step
        per_block["unwrapped_overhead"].append(np.median(tm["unwrapped"] - tm["bare_u"]))
        per_block["cost"].append(np.median(tm["cost"]))
        per_block["reset"].append(np.median(r))
        per_block["throughput"].append(steps / tm["wrapped"].sum())
    env.close()
    med = {k: float(np.median(v)) for k, v in per_block.items()}
    result = {
        "env": env_id, "kind": kind, "calls": calls, "steps_per_block": steps, "blocks": blocks,
        "steps_per_s": 1.0 / med["wrapped"], "wall_steps_per_s": med["throughput"],
        "step_us": med["wrapped"] * 1e6, "unwrapped_step_us": med["unwrapped"] * 1e6,
        "bare_us": med["bare"] * 1e6, "cost_us": med["cost"] * 1e6, "reset_us": med["reset"] * 1e6,
        "overhead_us": med["overhead"] * 1e6, "unwrapped_overhead_us": med["unwrapped_overhead"] * 1e6,
        "overhead_spread_us": [float(np.min(per_block["overhead"]) * 1e6), float(np.max(per_block["overhead"]) * 1e6)],
    }
    result["target_met"] = bool(result["overhead_us"] <= TARGET_US) if replay_fn is not None else None
    return result


def git_commit() -> str:
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout
    dirty = subprocess.run(["git", "status", "--porcelain", "--", "envs"], cwd=ROOT, capture_output=True,
                           text=True).stdout
    return head.strip() + (" + uncommitted changes in envs/" if dirty.strip() else "")


def write_report(results: list[dict], meta: dict, out: Path) -> Path:
    lines = [
        "# Env speed: steps per second and the Python overhead of `env.step`",
        "",
        f"Command: `{meta['command']}`. Git: {meta['git']}. Load average (1, 5, 15 min) before "
        f"{meta['load_before']}, after {meta['load_after']} (a shared machine: other jobs ran alongside). "
        f"{meta['cpu']}; mujoco {meta['mujoco']}, numpy {meta['numpy']}.",
        "",
        f"Each env: {meta['blocks']} blocks of {meta['steps']} `gym.make` env.step calls and as many "
        "`env.unwrapped.step` calls with random actions (uniform in the action space), each step followed at once "
        "by the bare work of the state it started from (MuJoCo envs: the `mujoco.mj_*` calls the step makes, "
        "replayed on the same model; analytic envs: the numba `jit_step` kernel). Overhead = the median of the "
        "per-step differences step − bare (paired). Times are the median over blocks of per-block medians; "
        "steps/s = 1 / that median step time; 'wall steps/s' = the median over blocks of steps ÷ total step "
        "time, which also counts the time this process lost to other jobs (preemption). Resets at the horizon are excluded "
        "from the step times and timed separately. Target: overhead ≤ 30 µs (wrapped step). "
        "'of it: cost' is the step's own cost evaluation (`_cost_terms` of one state and action, no derivatives), "
        "timed alone on the same states: the part of the overhead that lives in each env's cost code.",
        "",
        "| env | kind | steps/s | wall steps/s | step (µs) | unwrapped step (µs) | bare MuJoCo / kernel (µs) | overhead (µs) "
        "| overhead, unwrapped (µs) | overhead range over blocks (µs) | of it: cost l_t (µs) | reset (µs) "
        "| overhead ≤ 30 µs |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        met = "n/a" if r["target_met"] is None else ("met" if r["target_met"] else "**not met**")
        lo, hi = r["overhead_spread_us"]
        lines.append(f"| `{r['env']}` | {r['kind']} | {r['steps_per_s']:,.0f} | {r['wall_steps_per_s']:,.0f} | "
                     f"{r['step_us']:.1f} | "
                     f"{r['unwrapped_step_us']:.1f} | {r['bare_us']:.1f} | {r['overhead_us']:.1f} | "
                     f"{r['unwrapped_overhead_us']:.1f} | {lo:.1f} … {hi:.1f} | {r['cost_us']:.1f} | "
                     f"{r['reset_us']:.0f} | {met} |")
    lines += ["", "MuJoCo calls per env step (recorded from one traced step, replayed as the bare work):", ""]
    for r in results:
        if r["calls"] and r["calls"] != ["jit_step"]:
            names: list[str] = []
            for c in r["calls"]:  # run-length encode: mj_jacSite × 4
                if names and names[-1].split(" × ")[0] == c:
                    base, _, n = names[-1].partition(" × ")
                    names[-1] = f"{base} × {int(n or 1) + 1}"
                else:
                    names.append(c)
            lines.append(f"- `{r['env']}`: {', '.join(names)}")
    path = out / "env_speed.md"
    path.write_text("\n".join(lines) + "\n")
    (out / "env_speed.json").write_text(json.dumps({"meta": meta, "results": results}, indent=1))
    return path


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", action="append", help="env id (repeatable; default: every registered env)")
    parser.add_argument("--steps", type=int, default=1000, help="steps per block (each of the three kinds)")
    parser.add_argument("--blocks", type=int, default=7, help="blocks per env")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random actions")
    parser.add_argument("--out", type=Path, default=ROOT / "results", help="folder of env_speed.md / .json")
    args = parser.parse_args(argv)
    ids = args.env or list(envs.ENV_IDS)
    for env_id in ids:
        if env_id not in envs.ENV_IDS:
            parser.error(f"unknown env {env_id!r}; registered: {', '.join(envs.ENV_IDS)}")
    import platform

    import mujoco

    cpu = platform.processor() or "?"
    for line in Path("/proc/cpuinfo").read_text().splitlines() if Path("/proc/cpuinfo").exists() else []:
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    meta = {"command": "nice -n 19 .venv/bin/python scripts/bench_envs.py"
            + (" " + " ".join(argv) if argv else ""), "git": git_commit(),
            "load_before": [round(x, 2) for x in os.getloadavg()], "steps": args.steps, "blocks": args.blocks,
            "cpu": cpu, "mujoco": mujoco.__version__, "numpy": np.__version__}
    results = []
    for env_id in ids:
        r = bench_env(env_id, args.steps, args.blocks, args.seed)
        results.append(r)
        print(f"{env_id}: {r['steps_per_s']:,.0f} steps/s, step {r['step_us']:.1f} µs, bare {r['bare_us']:.1f} µs, "
              f"overhead {r['overhead_us']:.1f} µs (unwrapped {r['unwrapped_overhead_us']:.1f}), calls {len(r['calls'])}",
              flush=True)
    meta["load_after"] = [round(x, 2) for x in os.getloadavg()]
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"wrote {write_report(results, meta, args.out)}")


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
