"""Pieces of ``scripts/benchmark.py``: the grid file (``grid``), the baselines (``baselines``), one run
(``run``), running many (``execute``) and the report (``report``)."""
