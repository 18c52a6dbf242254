# COX-Q, the paper's Safe Velocity setting, as the authors' velocity code runs it
# (docs/ALGORITHM.md; presets for the other families in preset/).
name: coxq
loss: tqc_cost             # tqc_cost (quantile critics) | sac_lag (two point critics)
hidden: [256, 256]         # MLP widths of the actor and every critic
num_qvalue_nets: 5         # N critics per signal
num_quantiles: 25          # M quantiles per critic
top_quantiles_to_drop_per_net: 2          # k_r: reward target drops the top k_r*N pooled atoms
bottom_cost_quantiles_to_drop_per_net: 5  # k_c: cost target drops the lowest k_c*N atoms
cvar_fraction: 0.52        # upper fraction of cost quantile slots in Q_c^CVaR (13/25)
cost_target_action: sample # next action of the cost target: sample | mean
penalty_coef: 10.0         # c, CAL's convexity coefficient
penalty_weight: per_sample # per_sample | batch_mean
multiplier: log            # log (lambda = exp(m)) | linear (clamped to [0, lambda_max])
lambda_init: 1.0           # initial lambda
lambda_max: 100.0          # clamp of the linear multiplier
q_cost_limit: null         # d on the Q scale; null = (D / T) / (1 - gamma) of the env config
log_lambda_min: null       # lower clamp of log lambda (multiplier=log); null = none
cost_target_clamp: null    # [lo, hi]: clamp the bootstrapped cost atoms; null = no clamp
alpha_init: 1.0            # initial entropy temperature
fixed_alpha: false         # keep alpha at alpha_init
cost_floor:                # beyond the paper (algo=coxq_pid turns it on): a floor on lambda from
  enabled: false           # a PI controller on the realised recent cost per episode over D
  kp: 1.0                  # proportional gain on e = J_recent / D - 1
  ki: 1.0e-3               # integral gain per collected transition
  window: 1000             # W recent collected transitions (all envs) in J_recent
  length_window: 10        # ended training episodes in the mean episode length
  release: 0.0             # tau: transitions over which an unneeded floor decays by a factor e (0: at once)
  lambda_max: 100.0        # cap of the integral and of the floor
shield:                    # beyond the paper (on in algo=coxq_shield, coxq_ledger, coxq_guard): where the
  enabled: false           # trigger holds, a fallback action replaces the collection policy's
  threshold: 0.8           # rho: the fraction of D (this episode's cost, or the ledger's recent cost per episode)
  fallback: uniform        # uniform: the warm-up's actions | min_cost: the cheapest of num_candidates
  num_candidates: 32       # uniform draws ranked by the cost critics' Q_c^CVaR (min_cost only)
  trigger: episode         # episode: this episode's cost >= rho D | ledger: the run's line spent or its
                           # recent cost per episode >= rho D (CollectionBudgetLedger)
  window: 1000             # W: transitions (all envs) in the ledger's recent cost (ledger only)
  rate_after_warmup: false # true: the warm-up's transitions stay out of that recent cost (ledger only)
  episode_threshold: null  # the ledger's per-episode cap: also falls back once the episode's cost >= this x D
exploration:
  mode: cox                # none | optimistic | cox
  beta_r: 4.0              # optimism of Q_r^UB (ensemble std multiplier)
  beta_c: 3.0              # pessimism of Q_c^LB
  delta: 2.718281828       # fixed Mahalanobis radius when the budget is off
  mgda: violated           # Policy-MGDA where the cap is violated | always (driving preset)
  rising_step: lemma2      # Lemma 2's step | zero: no shift where the cost rises (driving)
  rectify: cap             # lambda_in: cap = lambda + c max(0, Q_c^CVaR - d) | alm = the actor's
                           # form max(0, lambda + c (Q_c^CVaR - d))
  rectify_coef: null       # c in lambda_in; null = algo.penalty_coef
  cap_bound: cvar          # cost value of the cap and Lemma 2's slack: cvar | mean (Q_c^mean)
  cap_limit: null          # threshold of the cap and slack; null = d (the Q-scale cost limit)
  bounds_std: population   # ensemble std in Q_r^UB and Q_c^LB: population | sample
  reward_ub_spread: critic_means  # std of the critic means | per_slot: per quantile slot, then mean
  reward_ub_fraction: 1.0  # upper fraction of reward quantile slots in Q_r^UB (1.0 = all)
  cost_lb_tail: upper      # quantile slots of Q_c^LB (and ORAC's penalty weight): upper | lower
  cost_lb_fraction: null   # fraction of cost slots in Q_c^LB; null = algo.cvar_fraction
  budget:
    enabled: true          # adapt delta with CostRecentBudget on the training env
    window: 2560           # W recent collected transitions (all envs)
    lr: 1.0e-4             # Adam learning rate of log delta (one step per transition)
    delta_init: 2.718281828  # initial delta (e)
    delta_max: 6.0         # cap on delta
    delta_min: 0.0         # lower clamp on delta (0: none for the log form; > 0 for linear)
    parametrization: log   # Adam on log delta | linear: Adam on delta itself
    target: null           # what the recent cost / (1 - gamma) is compared with; null = d
    step_every: 1          # one delta step per this many collected transitions
