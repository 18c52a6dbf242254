# @package _global_
# CPPO-PID's rollout and optimiser (algo/cppo_pid.yaml is the algorithm). Loaded when
# algo=cppo_pid, after config.yaml and before the preset; the command line still wins.
collector:
  frames_per_batch: 20000  # CPPOPID.yaml algo_cfgs.steps_per_epoch: one rollout per update
  warmup_frames: 0         # on-policy: no random warm-up
optim:
  batch_size: 64           # CPPOPID.yaml algo_cfgs.batch_size: the PPO minibatch
  lr_actor: 3.0e-4         # CPPOPID.yaml model_cfgs.actor.lr
  lr_critic: 3.0e-4        # CPPOPID.yaml model_cfgs.critic.lr (reward and cost critics)
env:
  normalize_observations: false  # PPO normalises inside its networks (algo.ppo.normalize_observations)
