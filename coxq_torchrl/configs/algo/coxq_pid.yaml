# COX-Q with a floor on its multiplier from the cost actually paid while collecting (beyond the
# paper; README "Keeping every run within its budget"). Early on the cost critic estimates less
# than the policy pays, so the paper's lambda falls while the realised cost per episode is over D;
# CollectionCostFloor holds lambda at max(lambda, Kp e + I), e = J_recent / D - 1, in the actor's
# penalty and in the exploration's rectified lambda_in. Everything else is COX-Q's.
defaults:
  - coxq
  - _self_

name: coxq_pid
cost_floor:
  enabled: true
