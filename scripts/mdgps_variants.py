"""The variants ``scripts/bench_mdgps.py`` runs: each one's ``MDGPS`` (or ``GPS``) arguments over the env's entry
of ``scripts/hyperparams/mdgps.yml``, and the reruns (a variant's settings run with other budgets).

Every variant is kept, with the comment saying why it was tried, so that each committed run under
``results/mdgps/`` can be rebuilt from its name; the reports' Readings say what each one showed.
"""

from __future__ import annotations

import copy

#: each variant's MDGPS arguments over the env's entry: PILQR-MDGPS with its own step rule (the original's) and its
#: 20 samples, and with LQR-FLM-MDGPS's 5 smoothed samples and constant step (the same episodes per iteration)
VARIANTS = {
    "pilqr": {"local": "pilqr", "step_rule": "res_percent"},
    "lqr_flm": {"local": "lqr_flm"},
    "pi2": {"local": "pi2"},
    "pilqr_n5": {"local": "pilqr", "num_samples": 5, "step_rule": "const", "smooth_noise": True},
    # the same with the covariance damping of the original's PILQR task configs (pusher, door: d = 10), which slows
    # the PI2 half's covariance shrinking (Σ ← m^(1/d) Σ_old)
    "pilqr_n5_d10": {"local": "pilqr", "num_samples": 5, "step_rule": "const", "smooth_noise": True,
                     "covariance_damping": 10.0},
    # and with PI2's KL threshold scaled to 5 samples: 1 nat of 20 samples' log 20 = 3.0 is a third of the most the
    # weights can carry; the same share of log 5 = 1.6 is 0.5 nats (the original's door config also uses 0.5)
    "pilqr_n5_d10_kl05": {"local": "pilqr", "num_samples": 5, "step_rule": "const", "smooth_noise": True,
                          "covariance_damping": 10.0, "kl_threshold": 0.5},
    # and with PILQR's own step rule (res_percent: the multiplier grows where the quadratic model explains the cost)
    "pilqr_n5_d10_kl05_res": {"local": "pilqr", "num_samples": 5, "step_rule": "res_percent", "smooth_noise": True,
                              "covariance_damping": 10.0, "kl_threshold": 0.5},
    # PILQR-MDGPS with the original's door settings (mjc_door_opening_pilqr: covariance damping 10, PI2 KL threshold
    # 0.5, initial variance 10), with PILQR's own step rule and with the door config's constant one
    "door_pilqr": {"local": "pilqr", "step_rule": "res_percent", "covariance_damping": 10.0, "kl_threshold": 0.5,
                   "init_var": 10.0},
    "door_pilqr_const": {"local": "pilqr", "step_rule": "const", "covariance_damping": 10.0, "kl_threshold": 0.5,
                         "init_var": 10.0},
    # and sampling from the network, as the door config does (sample_on_policy)
    "door_pilqr_onpolicy": {"local": "pilqr", "step_rule": "res_percent", "covariance_damping": 10.0,
                            "kl_threshold": 0.5, "init_var": 10.0, "sample_on_policy": True},
    # and with the step multiplier capped at 1 (PILQR's default lets res_percent grow it to 10 → 5)
    "door_pilqr_mult1": {"local": "pilqr", "step_rule": "res_percent", "covariance_damping": 10.0,
                         "kl_threshold": 0.5, "init_var": 10.0, "max_step_mult": 1.0},
    # and the door config's network: two hidden layers of 100, 4000 Adam steps per fit
    "door_pilqr_net100": {"local": "pilqr", "step_rule": "res_percent", "covariance_damping": 10.0,
                          "kl_threshold": 0.5, "init_var": 10.0,
                          "policy_kwargs": {"net_arch": [100, 100], "iterations": 4000}},
    # GPS (Levine & Abbeel 2014) from scripts/hyperparams/gps.yml: as the env entry, and with GPS 2014's small
    # network (one hidden layer of 40), which did best on blind Insertion2D in exploratory runs
    "gps": {"algo": "gps"},
    "gps_net40": {"algo": "gps", "policy_kwargs": {"net_arch": [40]}},
    # LQR-FLM-MDGPS with that small network too
    "lqr_flm_net40": {"local": "lqr_flm", "policy_kwargs": {"net_arch": [40]}},
}
#: reruns of a variant with its settings unchanged, each with the run arguments that make it one: evaluated more often
#: (``_e5``: after every iteration of 5 samples, to resolve episodes-to-threshold finer than the default spacing of
#: 20) or run longer (``_long``, ``_4000``: does it keep what it reached?). ``main`` runs them with these arguments
#: whatever --episodes/--eval-every say, and only when named; the report does not pick the equal budget from them.
RERUNS: dict[str, tuple[str, dict]] = {}


def add_rerun(rerun: str, base: str, episodes: int, eval_every: int) -> None:
    """Register ``rerun`` as ``base``'s settings (a copy) run for ``episodes`` per condition, evaluated every
    ``eval_every``."""
    VARIANTS[rerun] = copy.deepcopy(VARIANTS[base])
    RERUNS[rerun] = (base, {"episodes": episodes, "eval_every": eval_every})


#: door_pilqr again, run for 3000 episodes per condition (2026-12-20) beside the 1000-episode runs kept under its name
add_rerun("door_pilqr_long", "door_pilqr", episodes=3000, eval_every=40)


def with_policy(variant: str, **policy_kwargs) -> dict:
    """``variant`` with ``policy_kwargs`` merged into its own network settings."""
    return {**VARIANTS[variant], "policy_kwargs": {**VARIANTS[variant].get("policy_kwargs", {}), **policy_kwargs}}


#: door_pilqr with the network's step size annealed to 0 over each fit (with a constant one, refits of one S-step in
#: other minibatch orders opened the door from 2-4 of the 4 training positions)
VARIANTS["door_pilqr_decay"] = with_policy("door_pilqr", learning_rate_decay=True)
#: blind Insertion2D's small-network GPS and MDGPS, and Reacher's LQR-FLM-, PILQR- and PI2-MDGPS, annealed likewise
for _name in ("gps_net40", "lqr_flm_net40", "lqr_flm", "pilqr_n5_d10_kl05", "pi2"):
    VARIANTS[f"{_name}_decay"] = with_policy(_name, learning_rate_decay=True)
#: Reacher, annealed, with 4x the samples per fit (Adam minibatches of 256): PILQR-MDGPS's own rollouts succeed more
#: often than LQR-FLM-MDGPS's (5-seed means 0.45 against 0.33 at 120 episodes/cond, 0.70 against 0.63 at 240) while
#: its network lags and its KL to the controllers is twice as large: the fit looked like PILQR-MDGPS's bottleneck
for _name in ("lqr_flm_decay", "pilqr_n5_d10_kl05_decay"):
    VARIANTS[f"{_name}_b256"] = with_policy(_name, batch_size=256)
#: Reacher, annealed: PILQR-MDGPS with PI2's KL threshold halved again (0.25 nats: weights nearer uniform, so less of
#: the 5 samples' noise in its controllers' means, which the network fits 1.6x worse than LQR-FLM-MDGPS's), and
#: LQR-FLM-MDGPS with PILQR's total KL per step (0.3 T, the mean of PILQR's 0.4 -> 0.2 schedule, against 0.2 T),
#: so that a gain from the larger LQR step alone shows on both
VARIANTS["pilqr_n5_d10_kl025_decay"] = {**VARIANTS["pilqr_n5_d10_kl05_decay"], "kl_threshold": 0.25}
VARIANTS["lqr_flm_kl03_decay"] = {**VARIANTS["lqr_flm_decay"], "kl_step": 0.3}
#: GPS on blind Insertion2D, annealed, with λ raised 10× faster (α = 1: the network's KL to the controllers stays at
#: 10-200 nats with α = 0.1, against 0-5 for MDGPS)
VARIANTS["gps_net40_decay_dual1"] = {**VARIANTS["gps_net40_decay"], "dual_rate": 1.0}
#: and with the controllers' step halved (kl_step 0.1), or 4 rounds of S-step, dual step and C-step per iteration
#: instead of 1: GPS bounds the C-step to the previous controllers, not to the network, so its targets may move by
#: more than the blind network can follow between fits
VARIANTS["gps_net40_decay_kl01"] = {**VARIANTS["gps_net40_decay"], "kl_step": 0.1}
VARIANTS["gps_net40_decay_inner4"] = {**VARIANTS["gps_net40_decay"], "inner_iterations": 4}
#: and with the controllers made to move toward the network: late in the run the laplace rule has shrunk GPS's step
#: multiplier to mostly 0.02-0.3 (KL mostly 0.3-3 nats per iteration), while the network's KL to the controllers stays
#: at mostly 8-60 nats (median 31; MDGPS 0.65), so the controllers never come to where the network is. A constant
#: step (0.2 T nats per iteration) with λ raised 10x faster, and λ raised 100x faster with the laplace rule
VARIANTS["gps_net40_decay_const_dual1"] = {**VARIANTS["gps_net40_decay"], "step_rule": "const", "dual_rate": 1.0}
VARIANTS["gps_net40_decay_dual10"] = {**VARIANTS["gps_net40_decay"], "dual_rate": 10.0}
#: Reacher only (ReacherEnv's cost kwargs): the cost of the original's MDGPS reacher (mjc_reacher_images) and of
#: Gymnasium's Reacher, the distance itself, l1·√(α + d²) with l1 = 1, l2 = 0, instead of ½ l2 d² + ½ l1 log(α + d²).
#: A cone, which the local quadratic model gets wrong away from the trajectory it is expanded on (PILQR's case).
#: A variant's "env_kwargs" update the env entry's.
L2_NORM_COST = {"penalty": "sqrt", "l1": 1.0, "l2": 0.0}
for _name in ("lqr_flm_kl03_decay", "pilqr_n5_d10_kl025_decay", "pi2_decay"):
    VARIANTS[f"{_name}_l2norm"] = {**VARIANTS[_name], "env_kwargs": L2_NORM_COST}
#: Reacher's distance cost with both LQR steps doubled (LQR-FLM-MDGPS 0.6 T, PILQR-MDGPS's schedule 0.8 -> 0.4):
#: from 0.2 T to 0.3 T LQR-FLM-MDGPS got faster; if a larger step makes the fitted model's errors cost LQR-FLM more than
#: PILQR, whose PI2 half sees the true cost, each at its own best step would not tie (run as the _e5 reruns only)
VARIANTS["lqr_flm_kl06_decay_l2norm"] = {**VARIANTS["lqr_flm_kl03_decay_l2norm"], "kl_step": 0.6}
VARIANTS["pilqr_n5_d10_kl025_step2x_decay_l2norm"] = {**VARIANTS["pilqr_n5_d10_kl025_decay_l2norm"],
                                                      "kl_step": [0.8, 0.4]}
#: and tripled (0.9 T; 1.2 -> 0.6): at 2x LQR-FLM-MDGPS's held-out success fell back after 75 episodes per
#: condition while PILQR-MDGPS's kept rising
VARIANTS["lqr_flm_kl09_decay_l2norm"] = {**VARIANTS["lqr_flm_kl03_decay_l2norm"], "kl_step": 0.9}
VARIANTS["pilqr_n5_d10_kl025_step3x_decay_l2norm"] = {**VARIANTS["pilqr_n5_d10_kl025_decay_l2norm"],
                                                      "kl_step": [1.2, 0.6]}
#: Door: the original door config's on-policy sampling with the annealed fit (each helped on its own)
VARIANTS["door_pilqr_onpolicy_decay"] = with_policy("door_pilqr_onpolicy", learning_rate_decay=True)
#: and with the door config's network too (two hidden layers of 100, 4000 Adam steps per fit): the original's door
#: settings complete, annealed
VARIANTS["door_pilqr_onpolicy_decay_net100"] = with_policy("door_pilqr_onpolicy_decay", net_arch=[100, 100],
                                                           iterations=4000)
#: and with the S-step fitting the last 3 iterations' states, relabelled with the new controllers (s_step_history):
#: the network refitted on each iteration's 80 fresh trajectories swings between evaluations after 2000 episodes per
#: condition, and two of nine seeds end missing one training position. Run on those two (6, 8): both miss by more
VARIANTS["door_pilqr_onpolicy_decay_hist3"] = {**VARIANTS["door_pilqr_onpolicy_decay"], "s_step_history": 3}
#: Door: the annealed off-policy variant for its first 1000 episodes per condition (50 iterations of 20), on-policy after:
#: off-policy, all 3 seeds first met the target at 560-720 and then declined; on-policy, 6 of 7 held it to 3000 but four
#: first met it late (1360-2640) while the network sampled itself before it could open the door
VARIANTS["door_pilqr_decay_onpolicy1000"] = {**VARIANTS["door_pilqr_decay"], "sample_on_policy": True,
                                             "on_policy_start": 50}
#: Door: both with the network handed out as the running average of its weights over the fits (average_rate 0.1,
#: about the last 10 fits); training is unchanged, so each run's training equals its base's and only the evaluated
#: network differs: the fitted network swings by one or two positions between evaluations late in a run
VARIANTS["door_pilqr_onpolicy_decay_avg"] = with_policy("door_pilqr_onpolicy_decay", average_rate=0.1)
VARIANTS["door_pilqr_decay_onpolicy1000_avg"] = with_policy("door_pilqr_decay_onpolicy1000", average_rate=0.1)
#: blind Insertion2D's small-network GPS likewise (its held-out success swings between 3 and 4 of the 5 inside
#: positions from one evaluation to the next, constant step size)
VARIANTS["gps_net40_avg"] = with_policy("gps_net40", average_rate=0.1)
#: blind Insertion2D's annealed small-network GPS with a smoother network: per-condition logs (seed 0, rerun
#: 2026-12-21) show its network opening all 4 training corners while it fails 2 of the 5 inside positions between them,
#: (0.1, 0) and (0, 0.1): it fits the training conditions without interpolating. Weight decay 10x the original's 0.005,
#: or tanh units instead of relu
VARIANTS["gps_net40_decay_wd05"] = with_policy("gps_net40_decay", weight_decay=0.05)
VARIANTS["gps_net40_decay_tanh"] = with_policy("gps_net40_decay", activation="tanh")
#: weight decay 0.05 held 0.8 at 34 of the 40 evaluations from 160 episodes per condition on (19 without): more of it
VARIANTS["gps_net40_decay_wd02"] = with_policy("gps_net40_decay", weight_decay=0.2)
#: and between the two (0.2 held 0.8 at 6 of 8 on seed 0 but fell to 0.2 at its end)
VARIANTS["gps_net40_decay_wd01"] = with_policy("gps_net40_decay", weight_decay=0.1)
#: and with the laplace rule's step multiplier capped at 1 instead of 10: before one of the late dips (seed 2, 260
#: episodes per condition) the multiplier had jumped from 0.5 to 2.3 and the controllers moved 47 nats
VARIANTS["gps_net40_decay_wd05_mult1"] = {**VARIANTS["gps_net40_decay_wd05"], "max_step_mult": 1.0}
#: and handed out as the running average of its weights (average_rate 0.1): the 6 misses of the 40 were dips of one
#: to two evaluations, about as long as the average's memory (~10 fits)
VARIANTS["gps_net40_decay_wd05_avg"] = with_policy("gps_net40_decay_wd05", average_rate=0.1)
#: and fitted on the last 3 iterations' states (s_step_history 3, which alone held 0.8 at 17 of 24 evaluations)
VARIANTS["gps_net40_decay_wd05_hist3"] = {**VARIANTS["gps_net40_decay_wd05"], "s_step_history": 3}
#: and with a quarter of the Adam steps per fit (500): late in a run the controllers barely move (step multiplier
#: 0.02-0.3) while the network refitted on each iteration's 20 fresh trajectories swings between 3 and 4 of the 5
#: inside positions, so each fit should move it less
VARIANTS["gps_net40_decay_it500"] = with_policy("gps_net40_decay", iterations=500)
#: and with the S-step fitting the last 3 iterations' states (60 trajectories instead of 20), relabelled with the
#: samplers and weighted by their steps' current λ (s_step_history): the same aim, less noise in what each fit sees
VARIANTS["gps_net40_decay_hist3"] = {**VARIANTS["gps_net40_decay"], "s_step_history": 3}
#: Reacher's distance-cost pair sampling from the network (sample_on_policy, from the second iteration), as the
#: original's on-policy MDGPS reacher (icra_reacher/mdgps_on) and its PILQR-MDGPS door config: never tried on Reacher.
#: With on-policy samples PI2's half weighs the costs of what the network itself does, which LQR-FLM's linear model
#: only predicts (run to 120 episodes per condition, evaluated after every iteration, as the _e5 reruns)
for _name in ("lqr_flm_kl03_decay_l2norm", "pilqr_n5_d10_kl025_decay_l2norm"):
    VARIANTS[f"{_name}_onpolicy"] = {**VARIANTS[_name], "sample_on_policy": True}
#: reruns: Reacher's distance-cost pair evaluated after every iteration, Door's on-policy annealed variant run longer
for _name in ("lqr_flm_kl03_decay_l2norm", "pilqr_n5_d10_kl025_decay_l2norm", "lqr_flm_kl06_decay_l2norm",
              "pilqr_n5_d10_kl025_step2x_decay_l2norm", "lqr_flm_kl09_decay_l2norm",
              "pilqr_n5_d10_kl025_step3x_decay_l2norm"):
    add_rerun(f"{_name}_e5", _name, episodes=120, eval_every=5)
add_rerun("door_pilqr_onpolicy_decay_4000", "door_pilqr_onpolicy_decay", episodes=4000, eval_every=40)
#: blind Insertion2D's best GPS (weight decay 0.05, step multiplier capped at 1) with each fit's minibatch noise removed:
#: every Adam step sees all of the iteration's samples (batch_size above their number). Its late dips last one or two
#: evaluations while the controllers barely move (step multiplier 0.02-0.2), and refits of one S-step in other
#: minibatch orders had opened the door from 2-4 of its 4 training positions: the fit's own noise may set them off
VARIANTS["gps_net40_decay_wd05_mult1_full"] = with_policy("gps_net40_decay_wd05_mult1", batch_size=100_000)
#: and with λ raised 3x faster (α = 0.3): MDGPS, which meets the target, keeps its network within 0.3-5 nats of the
#: controllers and its held-out success never moves late; GPS's stays at 20-500 nats with λ balanced over the four
#: conditions (1-2.5 after 170 episodes per condition, seed 1 rerun), so its controllers go where the network cannot
VARIANTS["gps_net40_decay_wd05_mult1_dual03"] = {**VARIANTS["gps_net40_decay_wd05_mult1"], "dual_rate": 0.3}
#: Door's best variant (off-policy first, on-policy after 1000 episodes per condition, weights averaged) with weight
#: decay 0.05, 10x the original's: on blind Insertion2D the smoother network held GPS's held-out success at 0.8 at 34 of
#: 40 late evaluations (19 without); Door's misses are the same kind, one training position lost now and then late
VARIANTS["door_pilqr_decay_onpolicy1000_avg_wd05"] = with_policy("door_pilqr_decay_onpolicy1000_avg", weight_decay=0.05)
#: ablation of the one that meets the target (gps_net40_decay_wd05_mult1_dual03, 10 seeds): α = 0.3 alone, with the
#: original's weight decay and step multiplier cap
VARIANTS["gps_net40_decay_dual03"] = {**VARIANTS["gps_net40_decay"], "dual_rate": 0.3}
#: and with λ raised 10x faster (α = 1): α = 0.3 held the five held-out positions on 10 of 10 seeds, yet every network
#: still fails the two Δx = +0.1 training corners, whose controllers keep succeeding apart from it (rollouts 0.73);
#: pulled harder, they may settle on one blind strategy for all four corners (α = 1 without weight decay: 0.53)
VARIANTS["gps_net40_decay_wd05_mult1_dual1"] = {**VARIANTS["gps_net40_decay_wd05_mult1"], "dual_rate": 1.0}
#: blind Insertion2D's MDGPS sampling from the network (from the second iteration): every network that meets the
#: target fails the Δx = +0.1 training corners, whose controllers succeed off the network's path; on-policy, each
#: C-step improves the network's own trajectory there within ε instead
VARIANTS["lqr_flm_net40_decay_onpolicy"] = {**VARIANTS["lqr_flm_net40_decay"], "sample_on_policy": True}
#: Door's best variant with a floor on the controllers' noise (min_action_var, one variance per joint): a rerun of
#: seed 4 that logged the noise (2026-12-21, session 26) opened all 9 held-out positions from 560 to 1680 episodes per
#: condition and lost them from 1760, while the controllers' log|Σ_t| fell steadily by about 0.12 per iteration (12.9
#: to 0 at 1920); the floor is the network's variance per joint at 1120 episodes per condition in that run (std 2.0,
#: 1.76, 1.59, 1.85, 1.12, 0.89), when the 9 held and the network had begun to sample. 13 seeds: 10 meet the target
#: (without: 9), but 239 of 325 late evaluations do against 250: it moves which seeds miss
VARIANTS["door_pilqr_decay_onpolicy1000_avg_var"] = {**VARIANTS["door_pilqr_decay_onpolicy1000_avg"],
                                                     "min_action_var": [4.0, 3.1, 2.5, 3.4, 1.25, 0.8]}
#: Door's best variant aiming the door deeper, θ* = −1.5 rad instead of the env's −1.2 (the success rule stays θ < −1):
#: a rerun of the floor variant's seed 8 with the final hinge angles logged (scripts/door_failures.py) failed training
#: positions 2 and 3 and inside held-out ones by stopping short, at median θ −1.13 and −1.04 where they failed, so the
#: network lands about 0.2 rad short of its controllers' −1.2; aiming deeper leaves that margin
VARIANTS["door_pilqr_decay_onpolicy1000_avg_deep"] = {**VARIANTS["door_pilqr_decay_onpolicy1000_avg"],
                                                      "env_kwargs": {"hinge_target": -1.5}}
#: and sampling a training position the network has lost (its noise-free sample fails) from the last controllers
#: under which it was solved (recall_lost): branches of seeds 7 and 10 where they lost position 1
#: (scripts/door_recovery.py) showed the controllers failing it too, and a larger step, off-policy samples from those
#: controllers or more noise not bringing it back reliably
VARIANTS["door_pilqr_decay_onpolicy1000_avg_deep_recall"] = {**VARIANTS["door_pilqr_decay_onpolicy1000_avg_deep"],
                                                             "recall_lost": True}
#: and with the C-step following the averaged network (follow_average: the linearisation and the on-policy samples use
#: the running average of the weights, the network evaluated, instead of the last fit): the recall runs' probe showed
#: the last fit failing positions the average still opens, so the teacher followed a network that is never evaluated
#: (seeds 7 and 10: it hardly learns, at most 1 of 4 training positions in 3000 episodes per condition)
VARIANTS["door_pilqr_decay_onpolicy1000_avg_deep_follow"] = {**VARIANTS["door_pilqr_decay_onpolicy1000_avg_deep"],
                                                             "follow_average": True}
