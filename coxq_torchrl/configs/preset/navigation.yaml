# @package _global_
# The authors' Safe Navigation settings (docs/ALGORITHM.md, "Presets"), e.g.
#   python train_coxq.py env=SafetyPointGoal1-v0 preset=navigation
# Read from their SafeNavigation code: algorithms/off_policy/bae.py (BAE, their COX-Q),
# common/lagrange.py, adapter/offpolicy_adapter.py, off-policy/BAE.yaml and the grid in
# offpolicy_benchmark.py. The env side (D = 10, fixed layout, physics step) is in the navigation
# env configs; the preset applies to any env.
frames: 1200000              # offpolicy_benchmark.py: total_steps = 2000 x 600
env:
  episode_cost_limit: 10.0   # D: lagrange_cfgs.cost_limit
  gamma: 0.975               # algo_cfgs.gamma
  normalize_observations: false  # BAE.yaml: obs_normalize False
algo:
  q_cost_limit: 1.0          # d in force: their cost_limit / 10 (not (D/T)/(1-gamma) = 0.4)
  num_quantiles: 32          # their critics' 32 quantiles; the CVaR takes slots 16-31
  top_quantiles_to_drop_per_net: 0           # tail_reward 0: no truncation
  bottom_cost_quantiles_to_drop_per_net: 0   # tail_cost 0
  cvar_fraction: 0.5         # _loss_pi: q_cost[:, 16:] of 32
  cost_target_action: mean   # _update_cost_critic: predict(next_obs, deterministic=True)
  penalty_weight: batch_mean # _loss_pi: rect from q_current_cost.mean() over the batch
  multiplier: linear         # Lagrange: lambda itself, Adam, clamped to [0, 100]
  lambda_init: 0.01          # max(lagrangian_multiplier_init = 0.001, 0.01)
  lambda_max: 100.0          # update_lagrange_multiplier clamp
  alpha_init: 1.0e-5         # algo_cfgs.alpha
  fixed_alpha: true          # algo_cfgs.auto_alpha False
  exploration:
    beta_r: 3.0              # Q_reward_UB: mean + 3 std
    beta_c: 3.0              # Q_cost_LB: mean - 3 std
    bounds_std: sample       # torch .std(): sample std over the critics
    reward_ub_spread: per_slot  # the reward UB's std is taken per quantile slot
    cap_bound: mean          # cox_explore gets q_mean_explore (all slots, all critics)
    cap_limit: 1.0           # rollout(cost_limit=1.)
    rectify: alm             # lam_in = lam - clamp(1 (1 - Q_c^CVaR), max=lam)
    rectify_coef: 1.0        #   = max(0, lam + 1 (Q_c^CVaR - 1))
    budget:
      enabled: true          # delta_fly, adapted by Lagrange.update_delta_fly
      parametrization: linear  # Adam on delta itself
      delta_init: 4.0        # delta_fly init
      lr: 5.0e-4             # delta_optimizer lr
      delta_min: 0.05        # delta_fly clamp [0.05, 6]
      delta_max: 6.0
      target: 2.5            # compute_delta_loss: delta (train_cost - 2.5)
      window: 1280           # onpolicy_cost: the last 1280 costs; train_cost = 40 x their mean
      step_every: 2          # one delta step per actor update (policy_delay 2, UTD 1)
optim:
  lr_lambda: 5.0e-4          # lagrange_cfgs.lambda_lr
  policy_delay: 2            # algo_cfgs.policy_delay: actor, lambda, delta every 2nd update
