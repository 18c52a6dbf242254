# The fast toy CMDP: 50-step episodes, cost 1 inside the hazard on the straight path.
name: ToyHazard-v0
cost_limit: null     # D, episodic cost limit; null = the task registry's (a number overrides it)
horizon: null        # T, the env's truncation limit; null = the task registry's
gamma: 0.95          # discount (short episodes)
normalize_observations: false  # running mean/std of observations
kwargs: {}           # e.g. {hazard_radius: 0.3}
