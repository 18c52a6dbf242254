# @package _global_
# preset=toy for the on-policy loop (algo=cppo_pid): loaded after preset/toy.yaml, the command
# line still wins. The toy preset's collector and optimiser values are the off-policy loop's
# (one step of each env per iteration, a random warm-up, replay batches of 128, 4000 frames);
# CPPO-PID collects rollouts and needs an order of magnitude more transitions. These are the
# settings tests/test_learning_baselines.py measured CPPO-PID to reach the toy's goal within
# its cost limit with (3 seeds; that docstring has the numbers); a run takes minutes, not the
# off-policy toy's 20-40 s. The toy preset's keys that CPPO-PID does not read (the warm-up,
# optim.lr_lambda, algo.num_qvalue_nets, algo.alpha_init, the δ budget) are reported as
# unused when a run starts.
frames: 80000                # seed 0: eval return 17-18 up to 32000 frames, 42.4 at 40000
collector:
  num_envs: 8
  frames_per_batch: 2000     # the rollout (OmniSafe's 20000 is longer than most toy runs)
  warmup_frames: 0           # on-policy: every rollout comes from the current policy
optim:
  batch_size: 64             # the PPO minibatch (algo_run/cppo_pid.yaml)
  lr_actor: 3.0e-4           # OmniSafe's rates (algo_run/cppo_pid.yaml), not the toy preset's
  lr_critic: 3.0e-4          # 1e-3 for the off-policy critics
algo:
  ppo:
    lr_decay: false          # a constant actor learning rate
    log_std_init: -1.0       # with OmniSafe's std of 1 the noise of a 0.1-per-step velocity
                             # command swamps the toy's 0.1 goal radius
eval:
  every_frames: 20000        # four evaluations per run
logger:
  log_every_frames: 2000     # one training-metric row per rollout
