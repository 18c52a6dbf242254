# @package _global_
# preset=speed_limit for the on-policy loop (algo=cppo_pid): loaded after
# preset/speed_limit.yaml, the command line still wins. The preset's collector and optimiser
# values are the off-policy loop's (one step of each env per iteration, a random warm-up,
# replay batches of 128); CPPO-PID collects rollouts from its current policy instead. Sized so
# that the preset's 20000 frames are 10 PPO iterations; not measured to learn these tasks (on
# the toy CPPO-PID needed 40000-80000 frames, tests/test_learning_baselines.py).
collector:
  frames_per_batch: 2000     # the rollout: 500 steps of each of the 4 envs (2.5 episodes)
  warmup_frames: 0           # on-policy: every rollout comes from the current policy
optim:
  batch_size: 64             # the PPO minibatch (algo_run/cppo_pid.yaml)
