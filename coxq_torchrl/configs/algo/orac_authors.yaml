# ORAC as the authors' velocity ablation defines it (SafeVelocity/sac/networks.py,
# compute_Q_UB_orac; delta = 4 in saferl.py): optimistic exploration whose cost lower bound and
# penalty weight use the 13 *lowest* cost quantile slots (algo=orac uses the CVaR tail, the upper
# 13), full KL step with a fixed delta, no cap. Their ORAC network has 2 point reward critics, so
# "TQC + their ORAC" is not runnable from their code; ours keeps the TQC critics of algo=coxq.
defaults:
  - orac
  - _self_

name: orac_authors
exploration:
  delta: 4.0                 # saferl.py: delta = 4.
  cost_lb_tail: lower        # qs_cost = -qs[:, -topk-1:-1]: the lowest cost slots
  cost_lb_fraction: 0.52     # topk = 13 of 25
