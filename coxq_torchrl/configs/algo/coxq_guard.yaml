# COX-Q whose collection is guarded by the run's budget ledger at three scales (beyond the
# paper; README "Keeping every run within its budget"). EpisodeBudgetShield takes the cheapest of
# 32 uniform actions by the cost critics' Q_c^CVaR instead of the policy's wherever
#  - the run's budget line (D per episode begun, savings banked) is spent, or
#  - the recent cost per episode, over the last 1000 learned transitions (the warm-up's zero-cost
#    ones left out, so that the first learned episodes cannot spend the window's share at once),
#    is at 1.6 D, or
#  - the env copy's own episode has spent 1.2 D (until that episode ends).
# The actor, critics, multiplier and exploration are COX-Q's; evaluation (the actor's mean) is
# never shielded.
defaults:
  - coxq
  - _self_

name: coxq_guard
shield:
  enabled: true
  trigger: ledger
  threshold: 1.6             # rho: the recent cost per episode at which the fallback acts
  window: 1000               # W: the recent cost over the last 1000 learned transitions
  rate_after_warmup: true    # the warm-up's transitions count for the line, not for the rate
  episode_threshold: 1.2     # and for the rest of an episode once it has spent 1.2 D
  fallback: min_cost
  num_candidates: 32
