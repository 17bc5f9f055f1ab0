"""Pieces of the solver benchmark ``scripts/bench_solvers.py``: the mirrored env models and problems, the
solver runners, the LQR backward-pass micro-benchmark and the report."""
