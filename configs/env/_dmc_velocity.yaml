# dm-control velocity family: 1000-step episodes, speed cost from the reward's own sensor.
name: ???
cost_limit: 25.0     # D, episodic cost limit (as Safe Velocity)
horizon: 1000        # T
gamma: 0.99          # discount
normalize_observations: false  # running mean/std of observations (on for the velocity family)
kwargs: {}           # extra keyword arguments for the task constructor (none accepted)
