# train_coxq.py: every knob of a run. Override any key on the command line, e.g.
#   python train_coxq.py env=ToyHazard-v0 algo=orac frames=20000 seed=3
# Defaults are the paper's Safe Velocity setting on SafetyHopperVelocity-v1.
defaults:
  - train_schema                   # keys, types and ranges (schema.py); the values are below
  - env: SafetyHopperVelocity-v1   # task (env/); sets the limit D, horizon T and gamma
  - algo: coxq                     # coxq | tqc_lag | orac | orac_authors | sac_lag | cal | cppo_pid
  - _self_                         # this file; listed before the preset so a preset wins
  - optional algo_run: ${algo}     # an algo's own optim/collector defaults (algo_run/)
  - preset: none                   # none | navigation | driving | toy | speed_limit (preset/)
  - optional preset_algo: ${preset}_${algo}  # a preset's values for one algo (preset_algo/)

seed: 0              # seeds Python, NumPy, torch and the envs (evaluation k: seed + 10_000 + k)
device: cpu          # torch device for networks and updates: cpu | cuda | cuda:N
threads: 1           # torch.set_num_threads; oversubscribing small machines is slower
frames: 1000000      # total collected transitions (over all envs)

collector:
  num_envs: 1            # envs stepped together per collection step (batched TorchRL env)
  parallel_envs: false   # run the env copies in worker processes (ParallelEnv)
  frames_per_batch: 1    # transitions per collector iteration; a multiple of num_envs
  workers: 0             # > 0: MultiSyncCollector with this many processes (else Collector)
  warmup_frames: 10000   # first transitions use uniform random actions
  compile_policy: false  # torch.compile the exploration shift (modes optimistic and cox)

optim:
  utd: 1.0             # gradient updates per collected transition
  batch_size: 256      # transitions per update
  lr_actor: 3.0e-4     # Adam learning rate of the actor
  lr_critic: 3.0e-4    # Adam learning rate of the reward and cost critics
  lr_cost_critic: null # the cost critics' own learning rate; null = lr_critic
  lr_alpha: 3.0e-4     # Adam learning rate of log alpha
  lr_lambda: 1.0e-5    # Adam learning rate of the multiplier parameter
  tau: 0.005           # Polyak rate of the target critics, after every update
  policy_delay: 1      # actor, alpha, lambda step every policy_delay-th update (critics: all)
  lambda_frozen_updates: 0  # lambda takes no step during the first this-many updates
  compile: false       # torch.compile the loss and its backward
  precision: fp32      # fp32 | bf16 (bf16 matrix products, fp32 weights, optimiser and losses)
  cudagraphs: false    # device=cuda only: replay the update as a CUDA graph

replay:
  size: null           # capacity in transitions; null = frames (keep the whole run)
  memmap: false        # keep the buffer in memory-mapped files under the run dir
  cost_priority: 1.0   # draw transitions with cost > 0 this many times as often (1: uniform)

eval:
  every_frames: 10000  # evaluate after this many collected transitions (0 = never)
  episodes: 10         # deterministic episodes per evaluation, on a separate env

logger:
  backend: csv         # csv | tensorboard | wandb | "" (no logging)
  log_every_frames: 1000   # training metrics cadence in collected transitions
  project: coxq-torchrl    # wandb project
  exp_name: null           # run name; null = <algo>_<env>_seed<seed>

checkpoint:
  every_frames: 50000  # also write a checkpoint every this many transitions (0 = only the final)
  keep: 2              # newest checkpoints kept on disk (a damaged one falls back to the next)
  replay_buffer: true  # include the replay buffer (needed for an exact resume)
  resume: null         # a run dir (or one of its checkpoints/frames_N dirs) to continue

progress_bar: true     # tqdm bar with return, cost and frames/s

hydra:
  job:
    name: train_coxq   # the log file is <run dir>/train_coxq.log whichever entry point runs
  callbacks:
    validate_run:      # a run's config is validated before hydra creates its run directory
      _target_: coxq_torchrl.configs.sweep_check.ValidateRun
    check_run_dir:     # a run dir that cannot be created stops in one line naming it
      _target_: coxq_torchrl.configs.run_dir_check.CheckRunDir
    validate_sweep:    # a multirun validates every job's config before the first one starts
      _target_: coxq_torchrl.configs.sweep_check.ValidateSweep
    keep_recorded_config:  # a resumed run's .hydra/config.yaml stays the run's own
      _target_: coxq_torchrl.configs.recorded_config.KeepRecordedConfig
