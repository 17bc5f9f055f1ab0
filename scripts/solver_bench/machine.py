"""The machine state of a run: hardware and versions, CPU load of other processes, the command line."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numba as nb
import numpy as np
from common import cpu_model

from solver_bench.optional import ca, crocoddyl


def machine_info() -> list[tuple[str, str]]:
    info = [("date (UTC)", _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"))]
    cpu = cpu_model()
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    info += [("CPU", cpu), ("CPU count", f"{os.cpu_count()} (usable by this process: {affinity})"),
             ("platform", platform.platform()), ("python", platform.python_version())]
    versions = [("numpy", np.__version__), ("numba", nb.__version__ + f" ({nb.get_num_threads()} threads)")]
    try:
        import mujoco

        versions.append(("mujoco", mujoco.__version__))
    except ImportError:
        versions.append(("mujoco", "not importable"))
    versions.append(("crocoddyl", crocoddyl.__version__ if crocoddyl is not None else "not importable"))
    if crocoddyl is not None:
        try:
            import pinocchio

            versions.append(("pinocchio", pinocchio.__version__))
        except ImportError:
            pass
    versions.append(("casadi", ca.__version__ if ca is not None else "not importable"))
    info += versions
    try:
        from threadpoolctl import threadpool_info

        blas = "; ".join(f"{d.get('internal_api')} {d.get('version')} ({d.get('num_threads')} threads)"
                         for d in threadpool_info())
        info.append(("BLAS", blas or "?"))
    except ImportError:
        pass
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=False).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "gps_agents", "envs"], capture_output=True,
                               text=True, check=False).stdout.strip()
        info.append(("git", head + (" + uncommitted changes in gps_agents/ or envs/" if dirty else "")))
    except OSError:
        pass
    return info


def cpu_snapshot():
    """(wall, busy CPU seconds of the whole machine, CPU seconds of this process), for the contention figure."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
        v = [int(x) for x in fields]
        busy = (sum(v[:8]) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")  # all but idle and iowait
    except (OSError, ValueError, IndexError):
        busy = None
    t = os.times()
    return time.perf_counter(), busy, t.user + t.system


def other_load(start, end) -> str:
    """Average number of cores that other processes kept busy between two snapshots."""
    if start[1] is None or end[1] is None:
        return "unknown"
    wall = end[0] - start[0]
    others = ((end[1] - start[1]) - (end[2] - start[2])) / wall
    mine = (end[2] - start[2]) / wall
    return f"{max(others, 0.0):.2f} cores on average (this run: {mine:.2f} cores)"


def command_line() -> str:
    exe = sys.executable
    try:
        rel = os.path.relpath(exe)
        if not rel.startswith(".."):
            exe = rel
    except ValueError:
        pass
    script = os.path.relpath(sys.argv[0]) if not os.path.relpath(sys.argv[0]).startswith("..") else sys.argv[0]
    return " ".join([exe, script, *sys.argv[1:]])
