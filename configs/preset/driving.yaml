# @package _global_
# The authors' driving settings (DESIGN.md §4 "Variants"): the Safe Velocity algorithm with a
# fixed exploration radius δ. Use with a driving env, e.g.
#   python train_coxq.py env=SmartsTJunction-v0 preset=driving
# Not expressible yet (no such option in COXExplorationModule; not emulated here): "MGDA always
# applied" (ours projects only when the cost cap is violated) and "η = 0 whenever s > 0" (ours
# takes min(η_KL, r/s) while r > 0, Lemma 2).
algo:
  exploration:
    delta: 2.718281828   # fixed δ (e, the velocity preset's initial value)
    budget:
      enabled: false     # no CostRecentBudget: δ stays fixed
