# dm-control velocity family: 1000-step episodes, speed cost from the reward's own sensor.
name: ???
episode_cost_limit: null  # D, on an episode's undiscounted cost; null = the task registry's
horizon: null             # T, the env's truncation limit; null = the task registry's
gamma: null               # γ; null = the task registry's (0.99)
normalize_observations: false  # running mean/std of observations (on for the velocity family)
kwargs: {}           # extra keyword arguments for the task constructor (none accepted)
