# @package _global_
# A short run on the toy CMDP: `python train_coxq.py env=ToyHazard-v0 preset=toy`.
# Sized for one CPU core (threads=1): by 4000 frames 39 of the 40 runs in docs/RESULTS.md
# (4 variants x 10 seeds) reach the goal (TQC-Lag seed 5 does not), and a run takes 20-40 s.
# tests/test_learning.py trains with exactly this preset; its docstring has the measured
# numbers (the per-key numbers below were measured while tuning, on an earlier build;
# docs/RESULTS.md has the current ones). The paper's Safe Velocity values (algo/coxq.yaml,
# config.yaml) are for 1M-frame MuJoCo runs; what changes here is scale, not the algorithm.
frames: 4000                 # COX-Q's eval return is >= 48.9 at 3000 frames (seeds 0-2), the
                             # baselines' 40-49; at 4000 all are 49.2-50.4
collector:
  num_envs: 4                # 4 toy copies per step: 4x fewer policy calls per frame
  frames_per_batch: 4        # one step of every env per collector iteration
  warmup_frames: 1000        # 20 random episodes in the buffer (the default 10k > the whole run)
optim:
  batch_size: 128            # small nets and a buffer of at most 4000 transitions
  lr_actor: 1.0e-3           # with the velocity lr 3e-4 and alpha_init 1, COX-Q needed ~10k
  lr_critic: 1.0e-3          # frames to reach the goal; with these and 0.2, ~3k
  lr_lambda: 1.0e-3          # the velocity 1e-5 leaves λ at its initial value for a whole toy
                             # run; with 1e-3, λ went from 1 to ~0.2 over the 4000 frames
algo:
  hidden: [64, 64]           # 6-d observation, 2-d action; 256x256 is 16x the hidden layer's work
  num_qvalue_nets: 2         # N per signal: N=5 (the paper's) cost 1.8x per update and gave the
                             # same picture (3 seeds at 3000 frames, mean collection cost
                             # COX-Q 113 vs ORAC 139 with N=5, 124 vs 160 with N=2)
  alpha_init: 0.2            # per-step rewards are <= ~1.4: with α = 1 the entropy bonus
                             # dominates and delays learning (see lr_actor)
  exploration:
    budget:
      lr: 3.0e-3             # δ's Adam lr: with the velocity 1e-4, δ stayed in [2.2, 3] while
                             # training episodes cost 5-8x D; 3e-3 halves δ in ~230
                             # over-budget transitions (measured: 6 -> 1.5 in 500)
      window: 500            # W: ~2.5 recent episodes of each of the 4 envs; 2560 would still
                             # average in the warm-up when the first costly episodes arrive
eval:
  every_frames: 1000         # four evaluations per run
  episodes: 10               # deterministic episodes per evaluation
logger:
  log_every_frames: 500      # eight training-metric rows per run
