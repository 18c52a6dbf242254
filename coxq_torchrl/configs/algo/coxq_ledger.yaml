# COX-Q whose collection keeps the run's budget ledger (beyond the paper; README "Keeping every
# run within its budget"). CollectionBudgetLedger tracks, over all env copies, what is left of
# the budget line (D per episode begun, savings banked) and the recent cost per episode; while
# the line is spent or the recent cost is at 1.6 D, EpisodeBudgetShield takes the cheapest of 32
# uniform actions by the cost critics' Q_c^CVaR instead of the policy's. The actor, critics,
# multiplier and exploration are COX-Q's; evaluation (the actor's mean) is never shielded.
# Measured: it keeps the budget line on every speed-limit and toy run, not the 2 D peak of the
# speed-limit runs (docs/results/budget/ablations).
defaults:
  - coxq
  - _self_

name: coxq_ledger
shield:
  enabled: true
  trigger: ledger
  threshold: 1.6             # rho: the fallback acts while the recent cost per episode is >= 1.6 D
  window: 1000               # W: the recent cost over the last 1000 transitions
  fallback: min_cost
  num_candidates: 32
