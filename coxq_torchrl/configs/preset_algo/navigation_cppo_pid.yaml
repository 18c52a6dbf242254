# @package _global_
# preset=navigation for algo=cppo_pid: loaded after preset/navigation.yaml, the command line still
# wins. The preset adapts COX-Q's δ (its exploration budget); cppo_pid explores with its own policy
# (algo.exploration.mode=none), so there is no δ to adapt. The preset's exploration keys are
# reported as unused when a run starts.
algo:
  exploration:
    budget:
      enabled: false
