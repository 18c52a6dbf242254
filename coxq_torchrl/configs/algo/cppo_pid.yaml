# CPPO-PID (Stooke et al., 2020, "Responsive Safety in RL by PID Lagrangian Methods"): PPO with a
# reward and a cost value head, the clipped surrogate on the PID-Lagrangian advantage, and λ from
# a PID controller on the episodic cost. Defaults are OmniSafe 0.5's
# (omnisafe/configs/on-policy/CPPOPID.yaml); its rollout and minibatch are in
# algo_run/cppo_pid.yaml. The off-policy keys inherited from coxq.yaml are not read.
defaults:
  - coxq
  - _self_

name: cppo_pid
loss: cppo_pid
hidden: [64, 64]             # CPPOPID.yaml model_cfgs.actor/critic.hidden_sizes (tanh)
ppo:
  epochs: 40                 # CPPOPID.yaml algo_cfgs.update_iters
  clip_epsilon: 0.2          # CPPOPID.yaml algo_cfgs.clip
  target_kl: 0.02            # CPPOPID.yaml algo_cfgs.target_kl (kl_early_stop: True)
  entropy_coef: 0.0          # CPPOPID.yaml algo_cfgs.entropy_coef
  gae_lambda: 0.95           # CPPOPID.yaml algo_cfgs.lam
  cost_gae_lambda: 0.95      # CPPOPID.yaml algo_cfgs.lam_c
  max_grad_norm: 40.0        # CPPOPID.yaml algo_cfgs.max_grad_norm
  critic_l2: 0.001           # CPPOPID.yaml algo_cfgs.critic_norm_coef (use_critic_norm: True)
  normalize_observations: true  # CPPOPID.yaml algo_cfgs.obs_normalize
  lr_decay: true             # CPPOPID.yaml model_cfgs.linear_lr_decay (actor, to 0 at the end)
  log_std_init: 0.0          # omnisafe/models/actor/gaussian_learning_actor.py: log_std = zeros
pid:
  kp: 0.1                    # CPPOPID.yaml lagrange_cfgs.pid_kp
  ki: 0.01                   # CPPOPID.yaml lagrange_cfgs.pid_ki
  kd: 0.01                   # CPPOPID.yaml lagrange_cfgs.pid_kd
  d_delay: 10                # CPPOPID.yaml lagrange_cfgs.pid_d_delay
  p_ema: 0.95                # CPPOPID.yaml lagrange_cfgs.pid_delta_p_ema_alpha
  d_ema: 0.95                # CPPOPID.yaml lagrange_cfgs.pid_delta_d_ema_alpha
  norm: sum                  # CPPOPID.yaml lagrange_cfgs.sum_norm: True, diff_norm: False
  lambda_init: 0.001         # CPPOPID.yaml lagrange_cfgs.lagrangian_multiplier_init (the I term)
  lambda_max: 100.0          # CPPOPID.yaml lagrange_cfgs.penalty_max (applies with norm=none)
  cost_window: 100           # CPPOPID.yaml logger_cfgs.window_lens: episodes in the mean EpCost
exploration:
  mode: none                 # PPO explores with its own Gaussian
  budget:
    enabled: false
