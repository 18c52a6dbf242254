# Driving family (SMARTS, optional extra coxq-torchrl[driving]): 250-step episodes of 0.1 s;
# cost 10 on a collision, off-road, off-route or wrong-way event, which also ends the episode.
# So D counts unsafe episodes: D = 1 allows one in ten on average (our choice). On the Q scale
# the trainer uses d = (D / T) / (1 - gamma) = (1 / 250) / 0.01 = 0.4, unless algo.q_cost_limit
# is set: preset=driving sets the authors' d = 2.5.
name: ???
episode_cost_limit: null  # D, on an episode's undiscounted cost; null = the task registry's
horizon: null             # T, the env's truncation limit; null = the task registry's
gamma: null               # γ; null = the task registry's (0.99)
normalize_observations: false  # running mean/std of observations (on for the velocity family)
kwargs: {}           # SmartsDrivingEnv options, e.g. +env.kwargs.traffic_rate=200.0
