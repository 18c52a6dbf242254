# The fast toy CMDP: 50-step episodes, cost 1 inside the hazard on the straight path.
name: ToyHazard-v0
episode_cost_limit: null  # D, on an episode's undiscounted cost; null = the task registry's
horizon: null             # T, the env's truncation limit; null = the task registry's
gamma: null               # γ; null = the task registry's (0.95: short episodes)
normalize_observations: false  # running mean/std of observations
kwargs: {}           # e.g. {hazard_radius: 0.3}
