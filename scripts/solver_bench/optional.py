"""The optional ``bench`` extra: crocoddyl and casadi, or None with the reason they are missing."""

from __future__ import annotations

try:
    import crocoddyl
except ImportError as _err:  # optional `bench` extra
    crocoddyl = None
    CROCODDYL_MISSING = f"crocoddyl is not importable ({_err}); install the `bench` extra"
else:
    CROCODDYL_MISSING = ""

try:
    import casadi as ca
except ImportError as _err:
    ca = None
    CASADI_MISSING = f"casadi is not importable ({_err}); install the `bench` extra"
else:
    CASADI_MISSING = ""
