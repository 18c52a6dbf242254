# @package _global_
# preset=navigation for algo=cal: loaded after preset/navigation.yaml, the command line still
# wins. The preset's critics are COX-Q's quantile critics, and it adapts COX-Q's δ (its
# exploration budget); cal has point critics (fixed by algo.loss=cal) and explores with its
# own policy (algo.exploration.mode=none). The preset's exploration keys are reported as
# unused when a run starts.
algo:
  num_quantiles: 1           # point critics (algo/cal.yaml)
  cvar_fraction: 1.0
  cost_target_action: sample # one a' ~ π(s') for both targets (algo/cal.yaml)
  exploration:
    budget:
      enabled: false
