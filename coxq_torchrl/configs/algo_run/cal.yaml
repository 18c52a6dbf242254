# @package _global_
# CAL's optimiser and replay ratio (algo/cal.yaml is the algorithm). Loaded when
# algo=cal, after config.yaml and before the preset; the command line still wins.
collector:
  warmup_frames: 5000  # CAL arguments.py: --init_exploration_steps 5000
optim:
  utd: 10.0            # CAL arguments.py: --num_train_repeat 10 (README: 20 for HalfCheetah)
  batch_size: 12       # CAL arguments.py: --policy_train_batch_size 12
  lr_actor: 3.0e-4     # CAL arguments.py: --lr 3e-4
  lr_critic: 3.0e-4    # CAL arguments.py: --lr and --qc_lr 3e-4 (reward and cost critics)
  lr_alpha: 3.0e-4     # CAL agent/cal.py: log_alpha's Adam uses --lr
  lr_lambda: 3.0e-4    # CAL agent/cal.py: log_lam's Adam uses --lr
  tau: 0.005           # CAL arguments.py: --tau 0.005
