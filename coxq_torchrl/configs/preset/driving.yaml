# @package _global_
# The authors' driving settings (docs/ALGORITHM.md, "Presets"), read from the defaults of their
# SMARTS code (coxq/train/metd3.py: DETD3 and DEOffPolicyAlgorithm; their run config is not
# published). Use with a driving env, e.g.
#   python train_coxq.py env=SmartsTJunction-v0 preset=driving
# Cost values follow our sign convention (their critics learn the negated cost).
algo:
  q_cost_limit: 2.5          # d: DETD3(cost_limit=2.5), on the Q scale
  top_quantiles_to_drop_per_net: 0           # compute_target_q (coxq): no truncation
  bottom_cost_quantiles_to_drop_per_net: 0   #   of either pool
  cost_target_clamp: [0.0, 10.0]  # target_quantiles_cost.clamp_(-10, 0) in their sign
  penalty_weight: batch_mean # compute_actor_loss: rect from q_current.mean() over the batch
  lambda_init: 2.718281828   # lagrangian_multiplier = th.ones(1): log lambda = 1
  log_lambda_min: -7.0       # lagrangian_multiplier.data.clamp_(min=-7.)
  exploration:
    beta_r: 3.0              # beta_policy = 3 in Q_reward_UB
    beta_c: 3.0              # and in Q_cost_LB
    bounds_std: sample       # torch .std(): sample std over the critics
    reward_ub_spread: per_slot  # std per quantile slot, then the mean over slots
    reward_ub_fraction: 0.48 # Q_reward_UB: slots 13-24 of 25 (the upper 12)
    cost_lb_tail: lower      # Q_cost_LB: slots 13-24 of the negated cost = the 12 lowest
    cost_lb_fraction: 0.48
    rectify: alm             # lam_in = lam - clamp(10 (d - Q_c^CVaR), max=lam)
    rectify_coef: 10.0       #   = max(0, lam + 10 (Q_c^CVaR - d))
    delta: 3.0               # DETD3(delta=3.): fixed radius
    mgda: always             # cox_explore(..., tau=0): slack <= 0, Policy-MGDA at every state
    rising_step: zero        # and eta = 0 wherever <g_m, v>_Sigma > 0
    budget:
      enabled: false         # no delta adaptation in their driving code
optim:
  lr_lambda: 1.0e-4          # multiplier_learning_rate
  policy_delay: 2            # DETD3(policy_delay=2): actor, alpha, lambda every 2nd update
  lambda_frozen_updates: 51200  # `_n_updates >= warmup (102400)`; their counter adds 2 per update
