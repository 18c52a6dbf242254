# "TQC only" ablation: COX-Q's critics and Lagrangian actor, no exploration shift.
defaults:
  - coxq
  - _self_

name: tqc_lag
exploration:
  mode: none
  budget:
    enabled: false
