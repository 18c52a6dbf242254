# Speed-limit CMDP family (coxq_torchrl/envs/speed_limit.py): pure torch, natively batched,
# 200-step episodes, cost 1 above the speed limit (full throttle pays 187 per episode).
name: ???
cost_limit: 5.0      # D, episodic cost limit (2.5 % of the steps, as Safe Velocity's 25 / 1000)
horizon: 200         # T
gamma: 0.99          # discount
kwargs: {}           # e.g. {speed_limit: 0.8}; SpeedLimit2D-v0 also {wind_scale: 0.1}
