# Safe Velocity family (docs/ALGORITHM.md): 1000-step episodes, cost 1 above the speed threshold.
name: ???
cost_limit: null     # D, episodic cost limit; null = the task registry's (a number overrides it)
horizon: null        # T, the env's truncation limit; null = the task registry's
gamma: 0.99          # discount
normalize_observations: true   # running mean/std of observations (the authors' velocity runs)
kwargs: {}           # extra keyword arguments for the task constructor
