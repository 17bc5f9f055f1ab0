"""Small measures of a solve: iterations to a tolerance, (median, min, max), basin signature, success."""

from __future__ import annotations

import numpy as np

from solver_bench.models import Problem


# ============================================================================ helpers
def iters_to(history, J_ref: float, rel: float):
    """First iteration whose cost is within ``rel`` (relative) of J_ref; None if never."""
    thr = J_ref + rel * abs(J_ref)
    for i, J in enumerate(history):
        if J <= thr:
            return i
    return None


def stats(values) -> tuple[float, float, float]:
    a = np.asarray(values, dtype=np.float64)
    return float(np.median(a)), float(a.min()), float(a.max())


def basin_signature(p: Problem, X: np.ndarray) -> str:
    """Describe a swing-up: direction of the first move, velocity reversals, angle range and final angle."""
    th = X[:, p.spec.angle_index]
    om = np.diff(th)
    sig = np.sign(om[np.abs(om) > 1e-4])
    reversals = int(np.count_nonzero(sig[1:] != sig[:-1])) if len(sig) > 1 else 0
    moved = np.flatnonzero(np.abs(th - th[0]) > 0.05)
    first = "none" if len(moved) == 0 else ("+" if th[moved[0]] > th[0] else "−")
    return f"first {first}, {reversals} rev, θ∈[{th.min():.2f},{th.max():.2f}]→{th[-1]:.2f}"


def success(p: Problem, X: np.ndarray) -> bool:
    p.model.set_condition(0)
    return bool(p.env._success(X[-1]))
