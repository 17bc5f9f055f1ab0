"""scripts/bench_mdgps.py: a variant's settings reach the agent and its env."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
bench_mdgps = pytest.importorskip("bench_mdgps")


def test_l2norm_variant_runs_reacher_with_the_distance_cost_and_keeps_the_entry_kwargs():
    agent, env_kwargs, _ = bench_mdgps.variant_agent("gps/Reacher-v0", "pilqr_n5_d10_kl025_decay_l2norm", 0)
    env = agent.env.envs[0].unwrapped
    assert (env.penalty, env.l1, env.l2) == ("sqrt", 1.0, 0.0)
    assert env_kwargs["train_rings"] == 4 and agent.task.num_conditions == 32  # the entry's kwargs stay
    assert agent.num_samples == 5 and agent.hyper["kl_threshold"] == 0.25


def test_plain_variant_keeps_the_entry_cost():
    agent, env_kwargs, _ = bench_mdgps.variant_agent("gps/Reacher-v0", "pilqr_n5_d10_kl025_decay", 0)
    env = agent.env.envs[0].unwrapped
    assert (env.penalty, env.l1, env.l2) == ("log", 0.1, 10.0)
    assert "penalty" not in env_kwargs
