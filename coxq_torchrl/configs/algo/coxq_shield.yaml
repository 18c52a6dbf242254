# COX-Q whose collection falls back to the warm-up's uniform actions for the rest of an episode
# once that episode's running cost reaches 0.8 D (beyond the paper; README "Keeping every run
# within its budget"). Right after the warm-up the critics have seen little cost, so nothing in
# the learned policy stops the first episodes from spending several times D; EpisodeBudgetShield
# reads the cost actually paid instead. The actor, critics, multiplier and exploration are
# COX-Q's; evaluation (the actor's mean) is never shielded.
defaults:
  - coxq
  - _self_

name: coxq_shield
shield:
  enabled: true
  threshold: 0.8             # rho: 0.8 D leaves room for the steps the fallback takes to slow down
