# COX-Q whose collection, once an episode's running cost reaches D, takes a recovery action for
# the rest of that episode (beyond the paper; README "Keeping every run within its budget"): of
# 32 uniform actions, those whose cost value Q_c^CVaR is within 0.3 d of the cheapest, and of
# these the one with the highest reward value Q_r. algo=coxq_shield takes the uniform action
# itself, which leaves the costly region only where drag or friction does it for the agent. The
# actor, critics, multiplier and exploration are COX-Q's; evaluation (the actor's mean) is never
# shielded.
defaults:
  - coxq
  - _self_

name: coxq_recovery
shield:
  enabled: true
  threshold: 1.0             # rho: the whole allowance; the recovery action stops paying within a step or two
  fallback: min_cost
  num_candidates: 32
  tolerance: 0.3             # kappa: 0 (the plain arg-min of the cost) brakes for the rest of the episode
