# @package _global_
# A short run on the toy CMDP: `python train_coxq.py env=ToyHazard-v0 preset=toy`.
# Sized for one CPU core (threads=1): COX-Q reaches the goal around 2000-3000 frames and a full
# run takes ~35 s. The values were measured with tests/test_learning.py (its docstring has the
# numbers); the learning tests use exactly this preset. The paper's Safe Velocity values
# (configs/algo/coxq.yaml, configs/config.yaml) are for 1M-frame MuJoCo runs; what changes here
# is scale, not the algorithm.
frames: 4000                 # eval return ~50 (goal reached) by 3000 frames in every seed tried
collector:
  num_envs: 4                # 4 toy copies per step: 4x fewer policy calls per frame, same UTD
  frames_per_batch: 4        # one step of every env per collector iteration
  warmup_frames: 1000        # 20 random episodes fill the buffer (default 10k = 2.5 toy runs)
optim:
  batch_size: 128            # small nets, small buffer; halves the update cost against 256
  lr_actor: 1.0e-3           # 3e-4 needs ~10k frames to reach the goal, 1e-3 ~3k
  lr_critic: 1.0e-3          # as above (both tried; TorchRL's SAC toy test uses 1e-3 too)
  lr_lambda: 1.0e-3          # the velocity 1e-5 would leave λ at its initial value for the
                             # whole 3000 updates; 1e-3 lets exp(m) move by ~e^-1.6 in a run
algo:
  hidden: [64, 64]           # a 6-d observation, 2-d action: 256x256 nets are 10x the compute
  num_qvalue_nets: 2         # N=2 per signal: half the update cost of N=5; N=5 measured no
                             # better on the toy (COX-Q collection cost 113 vs 124, 3 seeds)
  alpha_init: 0.2            # per-step rewards are <= ~1.4: an initial α of 1 lets the entropy
                             # term dominate and delays learning by several thousand frames
  exploration:
    budget:
      lr: 3.0e-3             # δ's Adam step: the velocity 1e-4 moves log δ by ~0.3 in a whole
                             # toy run (δ stayed 2.7-3 while collection cost 10x the budget);
                             # 3e-3 halves δ in ~250 over-budget transitions
      window: 500            # W: ~2.5 recent episodes of each of the 4 envs; 2560 would still
                             # average in the warm-up when the first costly episodes arrive
eval:
  every_frames: 1000         # four evaluations per run
  episodes: 10               # deterministic episodes per evaluation
logger:
  log_every_frames: 500      # eight training-metric rows per run
