# @package _global_
# The authors' driving settings (DESIGN.md §4 "Variants"): the Safe Velocity algorithm with a
# fixed exploration radius δ, Policy-MGDA applied at every state, and no shift wherever the
# first-order cost rises (η = 0 when s = ⟨g_m, v⟩_Σ > 0). Use with a driving env, e.g.
#   python train_coxq.py env=SmartsTJunction-v0 preset=driving
algo:
  exploration:
    delta: 2.718281828   # fixed δ (e, the velocity preset's initial value)
    mgda: always         # project v onto the cone {<g_r,u> >= 0, <g_c,u> >= 0} everywhere
    rising_step: zero    # η = 0 wherever <g_m, v>_Σ > 0, whatever the slack
    budget:
      enabled: false     # no CostRecentBudget: δ stays fixed
