# dm-control velocity family: 1000-step episodes, speed cost from the reward's own sensor.
name: ???
cost_limit: null     # D, episodic cost limit; null = the task registry's (a number overrides it)
horizon: null        # T, the env's truncation limit; null = the task registry's
gamma: 0.99          # discount
normalize_observations: false  # running mean/std of observations (on for the velocity family)
kwargs: {}           # extra keyword arguments for the task constructor (none accepted)
