# Speed-limit CMDP family (coxq_torchrl/envs/speed_limit/): pure torch, natively batched,
# 200-step episodes, cost 1 above the speed limit (full throttle pays 187 per episode).
name: ???
episode_cost_limit: null  # D, on an episode's cost; null = the registry's 5 (2.5 % of the steps)
horizon: null             # T; null = the task registry's 200
gamma: null               # γ; null = the task registry's (0.99)
normalize_observations: false  # running mean/std of observations (off: the states are O(1))
kwargs: {}           # e.g. {speed_limit: 0.8}; SpeedLimit2D-v0 also {wind_scale: 0.1}
