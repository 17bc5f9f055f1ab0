"""scripts/bench_mdgps.py: a variant's settings reach the agent and its env."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import bench_mdgps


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


def test_the_report_names_the_variants_run_with_their_own_env_kwargs():
    runs = {v: {} for v in bench_mdgps.VARIANTS}
    assert bench_mdgps.own_env_kwargs(runs) == ""  # none run: nothing to say
    runs["pilqr_n5_d10_kl025_decay_l2norm"] = {0: [{}]}
    runs["lqr_flm"] = {0: [{}]}  # the entry's own kwargs: not named
    sentence = bench_mdgps.own_env_kwargs(runs)
    assert "`pilqr_n5_d10_kl025_decay_l2norm` {'penalty': 'sqrt', 'l1': 1.0, 'l2': 0.0}" in sentence
    assert "lqr_flm`" not in sentence and "lqr_flm_kl03" not in sentence
