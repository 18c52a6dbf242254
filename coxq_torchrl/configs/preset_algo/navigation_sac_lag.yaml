# @package _global_
# preset=navigation for algo=sac_lag: loaded after preset/navigation.yaml, the command line still
# wins. The preset's critics are COX-Q's quantile critics, and it adapts COX-Q's δ (its
# exploration budget); sac_lag has point critics (fixed by algo.loss=sac_lag) and explores with its
# own policy (algo.exploration.mode=none). The preset's exploration keys are reported as
# unused when a run starts.
algo:
  num_quantiles: 1           # point critics (algo/sac_lag.yaml)
  cvar_fraction: 1.0
  exploration:
    budget:
      enabled: false
