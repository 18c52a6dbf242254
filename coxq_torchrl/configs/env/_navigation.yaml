# Safe Navigation family (docs/ALGORITHM.md; coxq_torchrl.envs.navigation): 1000-step episodes, binary
# per-step cost. Defaults are COX-Q's navigation setting: D = 10 (OmniSafe's tables use 25) and
# one fixed layout per run, drawn from the run's seed so that training, evaluation and every
# env copy share it. Safety-Gymnasium's own setting (a new layout at every reset, its physics
# step) is `env.kwargs.fixed_layout=false env.kwargs.layout_seed=null env.kwargs.timestep=null`.
# COX-Q's other navigation hyper-parameters are `preset=navigation`.
name: ???
episode_cost_limit: null  # D, on an episode's undiscounted cost; null = the task registry's
horizon: null             # T, the env's truncation limit; null = the task registry's
gamma: null               # γ; null = the task registry's (0.99; preset=navigation sets COX-Q's 0.975)
normalize_observations: false  # the authors' navigation runs do not normalise (BAE.yaml)
kwargs:
  fixed_layout: true     # one layout (objects, start pose, first goal) reused at every reset
  layout_seed: ${seed}   # the layout's seed (null: the env's first reset seed)
