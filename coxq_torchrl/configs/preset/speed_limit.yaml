# @package _global_
# A short run on the speed-limit CMDPs, e.g.
# `python train_coxq.py env=SpeedLimit1D-v0 preset=speed_limit`. Sized for one CPU core
# (threads=1): 100 episodes of 200 steps. The paper's Safe Velocity values (algo/coxq.yaml,
# config.yaml) are for 1M-frame MuJoCo runs; what changes here is scale, not the algorithm.
frames: 20000
collector:
  num_envs: 4                # 4 copies per step: 4x fewer policy calls per frame
  frames_per_batch: 4        # one step of every env per collector iteration
  warmup_frames: 2000        # 10 random episodes in the buffer (the default 10k is half the run)
optim:
  batch_size: 128            # small nets, a buffer of at most 20k transitions
  lr_actor: 1.0e-3           # the toy preset's rates: the velocity 3e-4 and 1e-5 are for 1M
  lr_critic: 1.0e-3          # frames
  lr_lambda: 1.0e-3
algo:
  hidden: [64, 64]           # observations of 1-11 entries, actions of 1-6
  num_qvalue_nets: 2         # N per signal, as in the toy preset
  alpha_init: 0.2            # per-step rewards are <= 2: α = 1 would let entropy dominate
  exploration:
    budget:
      lr: 3.0e-3             # δ's Adam lr, as in the toy preset: 1e-4 barely moves in 20k frames
      window: 2000           # W: 2.5 recent episodes of each of the 4 envs (the toy's 500 at T=50)
eval:
  every_frames: 5000         # four evaluations per run
  episodes: 10               # deterministic episodes per evaluation
logger:
  log_every_frames: 1000     # twenty training-metric rows per run
