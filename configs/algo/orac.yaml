# ORAC-style optimistic exploration: full KL step on Q_r^UB - w Q_c^LB, fixed delta, no cap.
defaults:
  - coxq
  - _self_

name: orac
exploration:
  mode: optimistic
  budget:
    enabled: false
