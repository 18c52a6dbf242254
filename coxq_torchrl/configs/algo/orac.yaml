# ORAC-style optimistic exploration: full KL step on Q_r^UB - w Q_c^LB, fixed delta, no cap;
# Q_c^LB and w over the CVaR tail (algo=orac_authors: over the lowest slots, as the authors).
defaults:
  - coxq
  - _self_

name: orac
exploration:
  mode: optimistic
  budget:
    enabled: false
