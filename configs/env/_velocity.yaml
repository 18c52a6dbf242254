# Safe Velocity family (docs/ALGORITHM.md): 1000-step episodes, cost 1 above the speed threshold.
name: ???
cost_limit: 25.0     # D, episodic cost limit
horizon: 1000        # T, episode length used to convert D to the Q scale
gamma: 0.99          # discount
normalize_observations: true   # running mean/std of observations (the authors' velocity runs)
kwargs: {}           # extra keyword arguments for the task constructor
