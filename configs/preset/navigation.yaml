# @package _global_
# The authors' Safe Navigation settings (DESIGN.md §4 "Variants"), e.g.
# `env=SafetyPointGoal1-v0 preset=navigation`. The env side of COX-Q's setting (D = 10, fixed
# layout, timesteps) is in the navigation env configs; the preset applies to any env.
env:
  cost_limit: 10.0
  gamma: 0.975
algo:
  num_quantiles: 32
  top_quantiles_to_drop_per_net: 0
  bottom_cost_quantiles_to_drop_per_net: 0
  cvar_fraction: 0.5
  cost_target_action: mean
  multiplier: linear
  lambda_init: 0.01
  lambda_max: 100.0
  alpha_init: 1.0e-5
  fixed_alpha: true
  exploration:
    beta_r: 3.0
    beta_c: 3.0
optim:
  lr_lambda: 5.0e-4
