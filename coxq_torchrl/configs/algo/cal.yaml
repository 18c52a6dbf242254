# CAL (Wu et al., ICLR 2024, "Off-Policy Primal-Dual Safe Reinforcement Learning"): SAC with two
# reward critics, an ensemble of cost critics whose UCB mean + k·std is the cost value, and the
# augmented-Lagrangian actor. Defaults are the authors' (github ZifanWu/CAL) for their MuJoCo
# tasks; its optimiser and replay ratio are in algo_run/cal.yaml.
defaults:
  - coxq
  - _self_

name: cal
loss: cal
hidden: [256, 256]         # CAL arguments.py: --hidden_size 256
num_qvalue_nets: 2         # CAL agent/model.py: QNetwork holds two reward critics (Q1, Q2)
num_quantiles: 1           # point critics (fixed by algo.loss=cal)
top_quantiles_to_drop_per_net: 0
bottom_cost_quantiles_to_drop_per_net: 0
cvar_fraction: 1.0
cost_target_action: sample # CAL agent/cal.py update_critic: one a' ~ π(s') for both targets
penalty_coef: 10.0         # c: CAL arguments.py --c 10 (README: Ant 100, HalfCheetah/Humanoid 1000)
penalty_weight: batch_mean # CAL agent/cal.py update_actor: rect = c·mean_B(d − Q_c^UCB(s, a))
multiplier: log            # CAL agent/cal.py: lambda = exp(log_lam)
lambda_init: 0.6931        # CAL agent/cal.py: log_lam = log(0.6931)
alpha_init: 1.0            # CAL agent/cal.py: log_alpha = 0 (arguments.py --alpha 0.2 is unused)
fixed_alpha: false         # CAL agent/cal.py: alpha is learned against -|A|
cal:
  num_cost_qvalue_nets: 8  # E: CAL README, 8 for MuJoCo (arguments.py --qc_ens_size 4: Safety-Gym)
  ucb_k: 0.5               # k: CAL arguments.py --k 0.5 (README: 0 for Humanoid)
exploration:
  mode: none               # CAL acts with its own policy
  budget:
    enabled: false
