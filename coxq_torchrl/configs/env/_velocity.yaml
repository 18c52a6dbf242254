# Safe Velocity family (docs/ALGORITHM.md): 1000-step episodes, cost 1 above the speed threshold.
name: ???
episode_cost_limit: null  # D, on an episode's undiscounted cost; null = the task registry's
horizon: null             # T, the env's truncation limit; null = the task registry's
gamma: null               # γ; null = the task registry's (0.99)
normalize_observations: true   # running mean/std of observations (the authors' velocity runs)
kwargs: {}           # extra keyword arguments for the task constructor
