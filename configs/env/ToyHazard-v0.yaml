# The fast toy CMDP: 50-step episodes, cost 1 inside the hazard on the straight path.
name: ToyHazard-v0
cost_limit: 2.0      # D, episodic cost limit (the straight path costs about 8)
horizon: 50          # T
gamma: 0.95          # discount (short episodes)
normalize_observations: false  # running mean/std of observations
kwargs: {}           # e.g. {hazard_radius: 0.3}
