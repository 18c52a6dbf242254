# Safe Velocity family (ENVS.md): 1000-step episodes, cost 1 above the speed threshold.
name: ???
cost_limit: null     # D, episodic cost limit; null = the task registry's (a number overrides it)
horizon: null        # T, the env's truncation limit; null = the task registry's
gamma: 0.99          # discount
kwargs: {}           # extra keyword arguments for the task constructor
