# SAC-Lag baseline: two point critics per signal (min/max targets, squared error) + Lagrangian.
defaults:
  - coxq
  - _self_

name: sac_lag
loss: sac_lag
num_qvalue_nets: 2
num_quantiles: 1
top_quantiles_to_drop_per_net: 0
bottom_cost_quantiles_to_drop_per_net: 0
cvar_fraction: 1.0
exploration:
  mode: none
  budget:
    enabled: false
