# Quick start:  make demo   (train, save, evaluate and plot the flagship agent)
#               make test   (the test suite; CI runs exactly this through .ci/run)
# The virtual environment is created on first use. torch comes from constraints.txt's CPU pin first,
# because an unpinned torch resolves to a multi-GB CUDA build.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow bench lint clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt torch
	$(PY) -m pip install --quiet -c constraints.txt -e ".[dev,baselines,distributed]"
	touch $(STAMP)

demo: $(STAMP)
	MUJOCO_GL=egl $(PY) scripts/demo.py

test: $(STAMP)
	MUJOCO_GL=egl $(PY) -m pytest

test-slow: $(STAMP)
	MUJOCO_GL=egl $(PY) -m pytest -m slow

bench: $(STAMP)
	$(PY) -m pip install --quiet -c constraints.txt -e ".[bench]"
	$(PY) scripts/bench_solvers.py

lint: $(STAMP)
	$(VENV)/bin/ruff check gps_agents envs scripts tests

clean:
	rm -rf $(VENV) demo_output .pytest_cache
